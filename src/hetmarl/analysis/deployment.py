"""Real-world-like deployment of give_way policies (paper Fig. 8).

A real robot brings what the simulator of training did not: a control delay, noisy velocity
estimates, and a velocity controller between the policy and the motors. give_way already runs
its policies through VMAS's velocity controller (as the paper's robots ran theirs); this module
adds the delay (``dt_delay`` steps, a VMAS give_way kwarg) and velocity-estimate noise
(``env.vel_noise``), runs N episodes of up to 60 s, and records task completion over time:

    completion(t) = 1 - sum_i d_i(t) / sum_i d_i(0)

(the paper's scaled sum of negative goal distances: 0 at the start, 1 with both robots on their
goals). A run is completed when both robots are on their goals (give_way's ``goal_reached``).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

import torch

from hetmarl.envs import TeamEnv
from hetmarl.errors import HetmarlError
from hetmarl.evaluate import EVAL_SEED, load_run, policy_for

STEP_SECONDS = 0.05  # give_way's world dt


@dataclass(frozen=True)
class Conditions:
    name: str
    delay_steps: int = 0
    vel_noise: float = 0.0
    obs_noise: float = 0.0


IDEAL = Conditions("ideal")
REAL_LIKE = Conditions("real-like", delay_steps=2, vel_noise=0.15)


@dataclass
class Deployment:
    run: str
    model: str
    conditions: Conditions
    times: torch.Tensor
    """``[T]`` seconds."""
    completion: torch.Tensor
    """``[runs, T]`` task completion in [.., 1]."""
    completed_at: list[float | None]
    """Per run: seconds until both robots were on their goals, or None."""

    def completed_within(self, seconds: float) -> int:
        return sum(t is not None and t <= seconds for t in self.completed_at)


def deploy(
    run_dir: str | Path,
    conditions: Conditions = REAL_LIKE,
    runs: int = 10,
    seconds: float = 60.0,
    checkpoint: str = "last",
    seed: int = EVAL_SEED,
) -> Deployment:
    if runs < 1 or seconds <= 0:
        raise HetmarlError(f"--runs {runs} / --seconds {seconds}: both must be positive")
    cfg, state, _ = load_run(run_dir, checkpoint)
    if cfg.env.scenario != "give_way":
        raise HetmarlError(f"deployment needs a give_way run; {str(run_dir)!r} is {cfg.env.scenario}")
    kwargs = {**cfg.env.kwargs, "dt_delay": conditions.delay_steps}
    env_cfg = dataclasses.replace(cfg.env, kwargs=kwargs, obs_noise=conditions.obs_noise, vel_noise=conditions.vel_noise)
    env = TeamEnv(env_cfg, num_envs=runs, seed=seed)
    model = policy_for(cfg, state, env)
    steps = int(round(seconds / STEP_SECONDS))

    def distances() -> torch.Tensor:
        return torch.stack([torch.linalg.vector_norm(a.state.pos - a.goal.state.pos, dim=-1) for a in env.agents]).sum(0)

    env.seed(seed)
    obs = env.reset()
    start = distances()
    completion = [torch.zeros(runs)]
    done_at = torch.full((runs,), -1, dtype=torch.long)
    with torch.no_grad():
        for t in range(1, steps + 1):
            obs, _, _, success, _ = env.step(model(obs)[0])
            completion.append(1 - distances() / start)
            newly = success & (done_at < 0)
            done_at[newly] = t
    times = torch.arange(steps + 1) * STEP_SECONDS
    completed_at = [float(t * STEP_SECONDS) if t >= 0 else None for t in done_at.tolist()]
    return Deployment(str(run_dir), cfg.model.name, conditions, times, torch.stack(completion, dim=1), completed_at)


def plot_deployments(deployments: list[Deployment], out: str | Path, seconds: float = 60.0) -> Path:
    """One panel per (model, conditions): completion over time of every run."""
    from hetmarl.plots import model_color, new_figure, save_figure

    models = sorted({d.model for d in deployments})
    conds = list(dict.fromkeys(d.conditions.name for d in deployments))
    fig, axes = new_figure(len(conds), len(models), (4.2 * len(models), 3.0 * len(conds)))
    for d in deployments:
        ax = axes[conds.index(d.conditions.name)][models.index(d.model)]
        for row in d.completion:
            ax.plot(d.times, row, lw=0.9, alpha=0.6, color=model_color(d.model))
        ax.set_title(
            f"{d.model}, {d.conditions.name}: {d.completed_within(seconds)}/{len(d.completed_at)} within {seconds:.0f} s", fontsize=9
        )
        ax.set_xlabel("time [s]")
        ax.set_ylim(-0.5, 1.05)
    for row in axes:
        row[0].set_ylabel("task completion")
    return save_figure(fig, out)
