"""How hard each het_mass robot pushes, and what a push of each strength is worth.

    python benchmarks/diagnose_het_mass.py [RUN_DIR ...] [--checkpoint last|best|FILE] [--episodes 100]

het_mass rewards the team's top speed minus each robot's force (VMAS: ``max_speed`` minus
0.17 |u| / (sqrt(2) f_range) per robot), so the best team has the light robot push at full force
and the heavy one stand still. This prints:

- the per-agent return of scripted teams in which one robot pushes with a constant x-force of
  0.5, 0.8, 0.9 or 1.0 of its range and the other stands still: how much return a push short
  of the bound gives away;
- for each run, per robot, the mean |x-force| of its mean action as executed, and the fraction
  of steps at which it is at least 0.95 (a TanhNormal policy reaches the bound only as its
  pre-squash mean grows; a squashed_mean one clamps a sample onto it at once).

Every line plays the same ``--episodes`` seeded episodes as ``hetmarl eval`` (``evaluate.play``,
spread over het_mass's 100 resets, since it draws its masses once per reset).
"""

from __future__ import annotations

import argparse

import torch

from hetmarl.evaluate import load_run, play, policy_for
from hetmarl.machine import describe
from hetmarl.ppo import distributions as D
from hetmarl.presets import resolve_config

PUSHES = (0.5, 0.8, 0.9, 1.0)


class ConstantPush(torch.nn.Module):
    """One robot pushes with a constant x-force, the other rests (``LightAgentOnly`` at any force)."""

    def __init__(self, agent: int, force: float):
        super().__init__()
        self.agent, self.force = agent, force

    def forward(self, obs: torch.Tensor):
        mean = torch.zeros(*obs.shape[:-1], 2, device=obs.device)
        mean[..., self.agent, 0] = self.force
        return mean, torch.zeros_like(mean), torch.zeros(obs.shape[:-1], device=obs.device)


class ForceRecorder(torch.nn.Module):
    """``policy`` as it is, recording the executed x-force of its mean action at every step."""

    def __init__(self, policy: torch.nn.Module):
        super().__init__()
        self.policy, self.forces = policy, list[torch.Tensor]()

    def forward(self, obs: torch.Tensor):
        mean, log_std, value = self.policy(obs)
        self.forces.append(D.executed(self.policy, mean)[..., 0].clamp(-1, 1))
        return mean, log_std, value

    def executed(self, action: torch.Tensor) -> torch.Tensor:
        return D.executed(self.policy, action)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("runs", nargs="*")
    ap.add_argument("--checkpoint", default="last")
    ap.add_argument("--episodes", type=int, default=100)
    args = ap.parse_args()
    print(f"machine: {describe()}")
    torch.set_num_threads(1)
    env_cfg = resolve_config("het_mass", "fast", overrides=[]).env
    print(f"scripted: one robot pushes with a constant x-force, the other rests ({args.episodes} episodes, as hetmarl eval plays them)")
    for agent in (0, 1):
        returns = [play(env_cfg, lambda env, a=agent, f=f: ConstantPush(a, f), args.episodes).summary().reward_mean for f in PUSHES]
        print(f"  agent_{agent} pushes: " + ", ".join(f"{f:.1f} -> {r:.2f}" for f, r in zip(PUSHES, returns, strict=True)))
    for run in args.runs:
        cfg, state, path = load_run(run, args.checkpoint)
        recorders: list[ForceRecorder] = []

        def recorded(env, cfg=cfg, state=state, recorders=recorders):
            recorders.append(ForceRecorder(policy_for(cfg, state, env)))
            return recorders[-1]

        ret = play(cfg.env, recorded, args.episodes).summary().reward_mean
        forces = torch.cat([torch.stack(r.forces).flatten(0, 1) for r in recorders]).abs()  # [steps x envs, A]
        print(f"{run} {path.name} (iteration {state['iteration']}, {cfg.model.distribution}): per-agent return {ret:.2f}")
        for i in range(forces.shape[-1]):
            f = forces[:, i]
            print(f"  agent_{i}: mean |x-force| {float(f.mean()):.3f}, at least 0.95 in {float((f >= 0.95).float().mean()):.2f} of steps")


if __name__ == "__main__":
    main()
