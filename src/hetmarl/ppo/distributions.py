"""Diagonal Gaussian helpers (summed over action dimensions, one value per agent), and how a
policy's actions reach the environment (``executed``)."""

from __future__ import annotations

import math

import torch

LOG_SQRT_2PI = 0.5 * math.log(2 * math.pi)


def log_prob(action: torch.Tensor, mean: torch.Tensor, log_std: torch.Tensor) -> torch.Tensor:
    z = (action - mean) * torch.exp(-log_std)
    return (-0.5 * z.pow(2) - log_std - LOG_SQRT_2PI).sum(-1)


def entropy(log_std: torch.Tensor) -> torch.Tensor:
    return (log_std + 0.5 + LOG_SQRT_2PI).sum(-1)


def kl_divergence(mean_p, log_std_p, mean_q, log_std_q) -> torch.Tensor:
    """KL(p || q) for diagonal Gaussians."""
    var_ratio = torch.exp(2 * (log_std_p - log_std_q))
    t = ((mean_p - mean_q) * torch.exp(-log_std_q)).pow(2)
    return (0.5 * (var_ratio + t - 1) - (log_std_p - log_std_q)).sum(-1)


def sample(mean: torch.Tensor, log_std: torch.Tensor, generator: torch.Generator | None) -> torch.Tensor:
    noise = torch.randn(mean.shape, generator=generator, device=mean.device, dtype=mean.dtype)
    return mean + torch.exp(log_std) * noise


def executed(policy: torch.nn.Module, action: torch.Tensor) -> torch.Tensor:
    """``action`` (a sample or the mean of ``policy``'s Gaussian) as the environment takes it.

    A policy that defines ``executed`` maps its own actions (``ActorCritic``: the tanh of a
    tanh_normal sample); any other (a scripted controller, a squashed mean) acts in [-1, 1]
    already, and the environment clamps it.
    """
    execute = getattr(policy, "executed", None)
    return action if execute is None else execute(action)
