"""Where an iteration's batch comes from: the ``Collector`` interface and its default.

The trainer seeds the simulator and the sampler, then asks its collector for a ``Collection``
and, when it checkpoints, for the collector's state. ``trainer.build_collector`` picks the
implementation from the config:

- ``EpisodeCollector`` (the default): every iteration, one whole episode in every environment
  from a seeded reset. A batch needs nothing from the last one, so its state is empty and a
  resumed run replays the uninterrupted one without saving the simulator.
- ``segments.SegmentCollector`` (``ppo.rollout_steps``): shorter rollouts of episodes that go on
  across iterations.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol

import torch

from hetmarl.envs import TeamEnv
from hetmarl.ppo import EpisodeStats, Rollout, collect


@dataclass
class Collection:
    """One iteration's batch, and the episodes to log with it."""

    rollout: Rollout
    episodes: EpisodeStats | None
    """The episodes that ended, counted where a round of them ends (every environment has
    finished one); None inside a round, where ``rollout/*`` is logged as NaN."""


class Collector(Protocol):
    """What the trainer asks of a collection scheme."""

    def collect(self, model: torch.nn.Module, sampler: torch.Generator, seed: int) -> Collection:
        """This iteration's batch, acted by ``model`` (in eval mode) with actions drawn from
        ``sampler``; the trainer has seeded the env and ``sampler`` with ``seed``."""
        ...

    def state_dict(self) -> dict[str, Any]:
        """What a checkpoint must hold for a resume to collect exactly what this run would."""
        ...

    def load_state_dict(self, state: dict[str, Any], model: torch.nn.Module) -> None:
        """Bring the collector back to where ``state_dict`` was taken; ``model`` holds the
        checkpoint's weights."""
        ...


class EpisodeCollector:
    """One whole episode per environment each iteration, from the seeded reset."""

    def __init__(self, env: TeamEnv, episode_steps: int):
        self.env, self.episode_steps = env, episode_steps

    def collect(self, model: torch.nn.Module, sampler: torch.Generator, seed: int) -> Collection:
        rollout, episodes = collect(self.env, model, self.episode_steps, sampler)
        return Collection(rollout, episodes)

    def state_dict(self) -> dict[str, Any]:
        return {}

    def load_state_dict(self, state: dict[str, Any], model: torch.nn.Module) -> None:
        pass
