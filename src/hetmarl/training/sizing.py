"""How big an iteration is and how it runs: steps per environment, environments, the update's
threads and its precision."""

from __future__ import annotations

import math

import torch

from hetmarl.config import Config
from hetmarl.machine import bf16_native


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


def precision_for(cfg: Config, device: torch.device) -> str:
    """``train.precision`` as the update runs it on ``device``: fp32 or bf16 (auto: bf16 where
    the device computes it natively; emulated bf16 is slower than float32)."""
    if cfg.train.precision != "auto":
        return cfg.train.precision
    return "bf16" if bf16_native(device) else "fp32"
