"""The simulated world a sim-plant runs: one VMAS world, and real-like conditions on it.

``SimWorld`` is the plant minus the transport, so that the in-process reference of the tests and
the benchmark steps exactly what ``hetmarl sim-plant`` steps. Its conditions are those of
``hetmarl deploy`` (``analysis.deployment``, Fig. 8) plus message drop, but its delay is a
mechanism of its own: ``analysis.deployment`` delays with give_way's ``dt_delay`` kwarg, a queue
inside the scenario, where this world keeps the queue itself:

* ``delay`` STEPS: the action computed for tick t is applied at tick t + STEPS; before that the
  robot gets zero. The plant's queue (``SimWorld.queue``) holds the actions as the robots sent
  them, before TeamEnv and VMAS process them, so that it works for every scenario;
* ``vel_noise`` S: U(-S, S) on the velocity in each observation (``env.vel_noise``, TeamEnv's own,
  seeded with the world);
* ``drop`` P: each robot loses each other robot's message of a tick with probability P,
  independently (the plant draws who loses what, seeded, and tells each robot in its observation:
  a lost message is out of range for that tick, the same as one that came too late);
* a missing action (not in by the tick's end) is applied as zero.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import torch

from hetmarl.config import Config
from hetmarl.config_text import parse_overrides, set_key
from hetmarl.envs import TeamEnv, check_scenario
from hetmarl.envs.completion import completion
from hetmarl.errors import HetmarlError
from hetmarl.presets import check_config, resolve_config
from hetmarl.rundir import RunDir


def world_config(subject: str, overrides: list[str] | None = None) -> tuple[Config, str]:
    """The config of a run directory, or of a scenario as ``hetmarl train`` sets it up; ``--set`` on top."""
    path = Path(subject)
    if path.is_dir() or len(path.parts) > 1:
        cfg = RunDir(path).config
        for key, value in parse_overrides(overrides or []).items():
            set_key(cfg, key, value)
        return check_config(cfg), f"run {path.name}"
    try:
        check_scenario(subject, {})
    except HetmarlError as err:
        raise HetmarlError(f"{err} (and {subject!r} is no run directory)") from None
    return resolve_config(subject, "fast", overrides=overrides), f"scenario {subject}"


def check_conditions(delay: int, vel_noise: float, obs_noise: float, drop: float) -> None:
    if delay < 0:
        raise HetmarlError(f"--delay {delay} is out of range; it must be >= 0 (ticks)")
    for flag, value in (("--vel-noise", vel_noise), ("--obs-noise", obs_noise)):
        if not (value >= 0 and math.isfinite(value)):
            raise HetmarlError(f"{flag} {value} is out of range; it must be a number >= 0")
    if not 0 <= drop <= 1:
        raise HetmarlError(f"--drop {drop} is out of range; it must be a probability in [0, 1]")


class SimWorld:
    """One world of ``cfg``'s scenario, seeded, with the conditions above."""

    def __init__(self, cfg: Config, seed: int, delay: int = 0, vel_noise: float = 0.0, obs_noise: float = 0.0, drop: float = 0.0):
        check_conditions(delay, vel_noise, obs_noise, drop)
        self.cfg = dataclasses.replace(cfg, env=dataclasses.replace(cfg.env, obs_noise=obs_noise, vel_noise=vel_noise))
        self.delay, self.drop = delay, drop
        self.env = TeamEnv(self.cfg.env, num_envs=1, device="cpu", seed=seed)
        self.n = self.env.n_agents
        self.act_sizes = list(self.env.act_sizes)
        self.u_range = self.env.u_range.numpy()  # [n, act_dim]
        self.drops = np.random.default_rng(seed)
        self.env.seed(seed)  # VMAS keeps one RNG for the process: seed right before the reset
        self._obs = self.env.reset()
        self.queue: list[np.ndarray] = [np.zeros((self.n, self.env.act_dim), np.float32) for _ in range(delay)]
        self.give_way = cfg.env.scenario == "give_way" and self.n == 2

    def observation(self) -> np.ndarray:
        """``[n, obs_dim]`` float32: what each robot observes now."""
        return self._obs[0].numpy().astype(np.float32, copy=True)

    def draw_lost(self) -> list[list[int]]:
        """For each robot, the robots whose message of this tick it loses (one draw per ordered pair)."""
        if self.drop <= 0:
            return [[] for _ in range(self.n)]
        lost = self.drops.random((self.n, self.n)) < self.drop
        return [[j for j in range(self.n) if j != i and lost[i, j]] for i in range(self.n)]

    def apply(self, actions: list[np.ndarray | None]) -> dict:
        """Step the world with each robot's action in the env's units (None: it did not arrive, zero)."""
        now = np.zeros((self.n, self.env.act_dim), np.float32)
        for i, a in enumerate(actions):
            if a is not None:
                size = self.act_sizes[i]
                if a.shape != (size,):
                    raise HetmarlError(f"robot {i} sent an action of {a.size} values; the scenario takes {size}")
                now[i, :size] = a
        self.queue.append(now)
        applied = self.queue.pop(0)
        # TeamEnv takes the policy's normalised units and multiplies by u_range again
        scale = np.where(self.u_range > 0, self.u_range, 1.0).astype(np.float32)
        obs, reward, _, success, _ = self.env.step(torch.from_numpy(applied / scale).unsqueeze(0))
        self._obs = obs
        return {
            "applied": applied,
            "reward": reward[0].tolist(),
            "success": None if success is None else bool(success[0]),
            "completion": self.completion(),
        }

    def completion(self) -> float | None:
        """give_way: the authors' task completion (``envs.completion``); other scenarios: none."""
        if not self.give_way:
            return None
        x = self.env.true_positions()[0, :, 0]
        return float(completion(x[0], x[1]))
