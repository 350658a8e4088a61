"""Real-world-like deployment of give_way policies (paper Fig. 8).

The paper deployed on two RoboMaster S1 robots. hetmarl has no robots: its "real-like"
conditions are a **stand-in** — a control delay (``dt_delay`` steps of 50 ms, a VMAS give_way
kwarg) and U(-s, s) noise on the velocity estimates (``env.vel_noise``), on top of the VMAS
velocity controller the policies always run through — not a model of the paper's robots.

The delay is the simulator's: ``dt_delay`` is a queue of null actions in give_way's
``process_action``, holding each action after VMAS has clamped it. ``hetmarl sim-plant``
(``deploy.world.SimWorld``) delays by a mechanism of its own: a queue in the plant, on the actions
as the robots send them, for any scenario, and it adds message drop. Both hold each action
``delay_steps`` steps and start from zeros.

Task completion over time is the authors' measure (their plotting script), on x only with
thresholds at ±2:

    completion = 1 - (|min(x_1 - 2, 0)| + |max(x_2 + 2, 0)|) / 8

In VMAS 1.5.2's give_way, ``agent_0`` (robot 1 above) spawns at x = -2 and has its goal at
x = +2.29, and ``agent_1`` (robot 2) spawns at x = +2 with its goal at x = -2.29; so completion
is 0 at the spawn (up to the ±0.02 spawn noise) and 1 once robot 1 is at x >= 2 and robot 2 at
x <= -2 (``envs.completion``). A run is completed when completion first reaches 1.

Runs are separate resets. give_way draws its spawn noise once per reset for the whole batch, so
N environments of one reset played with mean actions would be N copies of one run; each run i
is therefore reset on its own (``env.reset_at(i)``) right after seeding with ``seed + i``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

import torch

from hetmarl.envs import TeamEnv
from hetmarl.envs.completion import completion
from hetmarl.errors import HetmarlError
from hetmarl.evaluate import EVAL_SEED, load_run, policy_for
from hetmarl.ppo import distributions as D

STEP_SECONDS = 0.05  # give_way's world dt
STAND_IN = "hetmarl's stand-in for a real robot (a control delay and velocity-estimate noise in VMAS), not the paper's RoboMaster S1 robots"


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
    """``[runs, T]`` task completion in [.., 1] (the authors' measure, see the module docstring)."""
    completed_at: list[float | None]
    """Per run: seconds until completion first reached 1, or None."""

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

    def now() -> torch.Tensor:
        x = env.true_positions()[..., 0]
        return completion(x[:, 0], x[:, 1])

    env.seed(seed)
    obs = env.reset()
    for i in range(runs):  # one reset per run: its own spawn noise (see the module docstring)
        env.seed(seed + i)
        obs = env.reset_at(i)
    curve = [now()]
    done_at = torch.full((runs,), -1, dtype=torch.long)
    with torch.no_grad():
        for t in range(1, steps + 1):
            obs = env.step(D.executed(model, model(obs)[0]))[0]
            curve.append(now())
            newly = (curve[-1] >= 1.0) & (done_at < 0)
            done_at[newly] = t
    times = torch.arange(steps + 1) * STEP_SECONDS
    completed_at = [float(t * STEP_SECONDS) if t >= 0 else None for t in done_at.tolist()]
    return Deployment(str(run_dir), cfg.model.name, conditions, times, torch.stack(curve, dim=1), completed_at)
