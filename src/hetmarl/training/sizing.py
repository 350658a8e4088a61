"""How big an iteration is: steps per environment, environments, and the update's threads."""

from __future__ import annotations

import math

from hetmarl.config import Config


def steps_per_iteration(cfg: Config) -> int:
    """Steps per environment per iteration: ``ppo.rollout_steps``, or one whole episode."""
    return cfg.ppo.rollout_steps or cfg.env.episode_steps


def num_envs_for(cfg: Config) -> int:
    """Environments that fill a batch: ceil(batch_size / steps per iteration)."""
    return max(1, math.ceil(cfg.ppo.batch_size / steps_per_iteration(cfg)))


def update_threads_for(cfg: Config, cores: int) -> int:
    """``train.update_threads``, or every one of the ``cores``: the update's large matrix products
    use them all well."""
    return cfg.train.update_threads or cores
