"""How hard each het_mass robot pushes, and what a push of each strength is worth.

    python benchmarks/diagnose_het_mass.py [RUN_DIR ...] [--checkpoint last|best|FILE] [--resets 20]

het_mass rewards the team's top speed minus each robot's force (VMAS: ``max_speed`` minus
0.17 |u| / (sqrt(2) f_range) per robot), so the best team has the light robot push at full force
and the heavy one stand still. This prints:

- the per-agent return of scripted teams in which one robot pushes with a constant x-force of
  0.5, 0.8, 0.9 or 1.0 of its range and the other stands still: how much return a push short
  of the bound gives away;
- for each run, per robot, the mean |x-force| of its mean action as executed, and the fraction
  of steps at which it is at least 0.95 (a TanhNormal policy reaches the bound only as its
  pre-squash mean grows; a squashed_mean one clamps a sample onto it at once).

Each line is the mean over ``--resets`` resets of 10 envs (het_mass draws its masses once per
reset for the whole batch), with the same resets for every line.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable

import torch

from hetmarl.envs import TeamEnv
from hetmarl.evaluate import EVAL_SEED, load_run, policy_for
from hetmarl.machine import describe
from hetmarl.ppo import distributions as D
from hetmarl.presets import resolve_config

ENVS = 10
PUSHES = (0.5, 0.8, 0.9, 1.0)

Actor = Callable[[torch.Tensor], torch.Tensor]
"""obs ``[E, A, obs_dim]`` -> executed action ``[E, A, 2]`` in [-1, 1]."""


@torch.no_grad()
def play(env: TeamEnv, act: Actor, resets: int, max_steps: int) -> tuple[float, torch.Tensor]:
    """Per-agent return, and the executed x-forces ``[resets * T, E, A]``, over ``resets`` resets."""
    total, forces = 0.0, []
    for r in range(resets):
        env.seed(EVAL_SEED + r)
        obs = env.reset()
        ret = torch.zeros(ENVS)
        for _ in range(max_steps):
            action = act(obs)
            forces.append(action[..., 0])
            obs, reward, _, _, _ = env.step(action)
            ret += reward.mean(-1)
        total += float(ret.mean())
    return total / resets, torch.stack(forces)


def constant_push(agent: int, force: float) -> Actor:
    def act(obs: torch.Tensor) -> torch.Tensor:
        action = torch.zeros(obs.shape[0], obs.shape[1], 2)
        action[:, agent, 0] = force
        return action

    return act


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("runs", nargs="*")
    ap.add_argument("--checkpoint", default="last")
    ap.add_argument("--resets", type=int, default=20)
    args = ap.parse_args()
    print(f"machine: {describe()}")
    torch.set_num_threads(1)
    cfg = resolve_config("het_mass", "fast", overrides=[])
    env = TeamEnv(cfg.env, num_envs=ENVS, seed=EVAL_SEED)
    print(f"scripted: one robot pushes with a constant x-force, the other stands still ({args.resets} resets of {ENVS} envs)")
    for agent, name in enumerate(a.name for a in env.agents):
        returns = [play(env, constant_push(agent, f), args.resets, cfg.env.max_steps)[0] for f in PUSHES]
        print(f"  {name} pushes: " + ", ".join(f"{f:.1f} -> {r:.2f}" for f, r in zip(PUSHES, returns, strict=True)))
    for run in args.runs:
        run_cfg, state, path = load_run(run, args.checkpoint)
        run_env = TeamEnv(run_cfg.env, num_envs=ENVS, seed=EVAL_SEED)
        model = policy_for(run_cfg, state, run_env)

        def act(obs: torch.Tensor, model: torch.nn.Module = model) -> torch.Tensor:
            mean, _, _ = model(obs)
            return D.executed(model, mean).clamp(-1, 1)

        ret, forces = play(run_env, act, args.resets, run_cfg.env.max_steps)
        print(f"{run} {path.name} (iteration {state['iteration']}, {run_cfg.model.distribution}): per-agent return {ret:.2f}")
        for i, a in enumerate(run_env.agents):
            f = forces[..., i].abs()
            print(f"  {a.name}: mean |x-force| {float(f.mean()):.3f}, at least 0.95 in {float((f >= 0.95).float().mean()):.2f} of steps")


if __name__ == "__main__":
    main()
