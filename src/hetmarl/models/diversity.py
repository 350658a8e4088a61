"""System Neural Diversity (SND): how differently the agents' networks act on the same inputs.

This is the arithmetic only, on a model and a batch of team observations; it sits on the models
floor so that training can log it (``train.snd_every``) and a model family may use it.
``hetmarl.analysis.snd`` is the public face: it re-exports these and adds the rollouts.

    d(i, j) = mean over observations o and slots k of W2(pi_i(o)_k, pi_j(o)_k)
    SND     = mean of d(i, j) over the pairs i < j

``pi_i(o)`` is the **team of copies of agent i**: every slot of the team runs agent i's networks
on the stored team observation ``o`` (the authors' definition). With message passing the copies
of i also send and receive with i's networks, so ``pi_i(o)_k`` is what i would do in slot k if
its team-mates thought like it. Building that team is a gather on the agent dimension of every
per-agent ``AgentLinear`` (``weight[[i] * A]``), never a loop over agents; a shared layer (G = 1,
including the central critic of ``mappo``) is left as it is, so a model without per-agent layers
is its own team of copies and has SND exactly 0 (``gppo-index`` too: its agents differ only
through the index input, not their networks).

What is compared (``SND_BASES``, the ``on`` argument):

- ``policy``: the policy's Gaussians over every action dimension it outputs (the authors' SND);
- ``world``: the same Gaussians over the dimensions that reach the world only (a mask ``[A, act]``
  by slot: the slot's body executes it; het_mass discards its y action, which would otherwise
  count as diversity no robot shows);
- ``executed``: those dimensions as the environment executes them, clamped to [-1, 1]. In one
  dimension the optimal coupling pairs equal quantiles, and W2^2 of independent dimensions adds
  up, so ``W2^2 = sum over dims of E_z[(clamp(mu_a + sigma_a z) - clamp(mu_b + sigma_b z))^2]``,
  z ~ N(0, 1), which ``w2_executed`` takes in closed form, piece by piece.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import torch
from torch import nn
from torch.func import functional_call

from hetmarl.errors import HetmarlError
from hetmarl.models.layers import AgentLinear

SND_BASES = ("policy", "world", "executed")
"""What SND compares: the policy's Gaussians, those on the dimensions that reach the world, or
the actions executed there (clamped); see the module docstring."""


def w2_diag_gaussian(mean_a: torch.Tensor, std_a: torch.Tensor, mean_b: torch.Tensor, std_b: torch.Tensor) -> torch.Tensor:
    """Wasserstein-2 distance between diagonal Gaussians, over the last dim (broadcasting the rest).

    W2^2 = ||mu_a - mu_b||^2 + ||sigma_a - sigma_b||^2, exact for diagonal covariances: the
    general Gaussian formula's trace term reduces to the squared difference of the std's.
    """
    return torch.sqrt((mean_a - mean_b).square().sum(-1) + (std_a - std_b).square().sum(-1))


def _clamped_line(mean: torch.Tensor, std: torch.Tensor, z: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """clamp(mean + std z, -1, 1) near ``z`` as c + s z: (c, s), the bound and 0 where it binds."""
    x = mean + std * z
    inside = x.abs() <= 1.0
    return torch.where(inside, mean, x.sign()), torch.where(inside, std, torch.zeros_like(std))


def w2_executed(mean_a: torch.Tensor, std_a: torch.Tensor, mean_b: torch.Tensor, std_b: torch.Tensor) -> torch.Tensor:
    """W2 between the diagonal Gaussians clamped to [-1, 1] dimension by dimension, over the last
    dim (broadcasting the rest): the root of the summed per-dimension W2^2 (module docstring).

    The gap ``clamp(mu_a + sigma_a z) - clamp(mu_b + sigma_b z)`` is a line ``alpha + beta z`` between
    the (at most four) z where one of them reaches a bound, and on [l, h] the normal moments give
    ``E[(alpha + beta z)^2; l < z < h]`` exactly, so the sum over the pieces is exact too."""
    mean_a, std_a, mean_b, std_b = torch.broadcast_tensors(mean_a, std_a, mean_b, std_b)
    normal = torch.distributions.Normal(torch.zeros((), dtype=mean_a.dtype), torch.ones((), dtype=mean_a.dtype))
    cuts = torch.stack([(-1 - mean_a) / std_a, (1 - mean_a) / std_a, (-1 - mean_b) / std_b, (1 - mean_b) / std_b], -1).sort(-1).values
    inf = torch.full_like(cuts[..., :1], math.inf)
    lo, hi = torch.cat([-inf, cuts], -1), torch.cat([cuts, inf], -1)  # five pieces
    inner = torch.where(torch.isinf(lo), hi - 1, torch.where(torch.isinf(hi), lo + 1, (lo + hi) / 2))
    (ca, sa), (cb, sb) = (_clamped_line(m.unsqueeze(-1), s.unsqueeze(-1), inner) for m, s in ((mean_a, std_a), (mean_b, std_b)))
    alpha, beta = ca - cb, sa - sb

    def z_pdf(z: torch.Tensor) -> torch.Tensor:  # z * pdf(z), 0 at the infinite ends
        return torch.where(torch.isinf(z), torch.zeros_like(z), z * normal.log_prob(z).exp())

    mass = normal.cdf(hi) - normal.cdf(lo)
    first = normal.log_prob(lo).exp() - normal.log_prob(hi).exp()  # E[z; piece]
    second = mass + z_pdf(lo) - z_pdf(hi)  # E[z^2; piece]
    per_dim = (alpha.square() * mass + 2 * alpha * beta * first + beta.square() * second).sum(-1)
    return torch.sqrt(per_dim.clamp(min=0.0).sum(-1))


def check_basis(on: str, name: str = "on") -> str:
    if on not in SND_BASES:
        raise HetmarlError(f"{name}={on!r} is not a basis of SND; choose one of {', '.join(SND_BASES)}")
    return on


def per_agent_parameters(model: nn.Module) -> dict[str, torch.Tensor]:
    """The parameters of the model's per-agent ``AgentLinear`` layers, by ``named_parameters`` name.

    Only layers with one group per agent of the model count: a shared layer (G = 1) and the
    ``mappo`` central critic (an AgentLinear over one pseudo-agent) have nothing to gather.
    """
    n_agents = getattr(model, "n_agents", None)
    found: dict[str, torch.Tensor] = {}
    for prefix, module in model.named_modules():
        if isinstance(module, AgentLinear) and not module.shared and module.n_agents == n_agents:
            for name, p in module.named_parameters(recurse=False):
                found[f"{prefix}.{name}" if prefix else name] = p
    return found


def copies_call(module: nn.Module, per_agent: Mapping[str, torch.Tensor], agent: int, n_agents: int, *inputs: torch.Tensor) -> Any:
    """``module(*inputs)`` run as the team of copies of ``agent``: each per-agent parameter in
    ``per_agent`` (``[A, ...]``, by ``named_parameters`` name) replaced by its row ``agent``
    repeated ``n_agents`` times, one gather per parameter; the other parameters stay as they are."""
    idx = torch.full((n_agents,), agent, dtype=torch.long, device=inputs[0].device)
    return functional_call(module, {name: p.index_select(0, idx) for name, p in per_agent.items()}, inputs)


def copies_policy(model: nn.Module, agent: int, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """(mean, std) ``[..., A, act]`` of the team whose every slot runs agent ``agent``'s networks
    on the team observations ``obs [..., A, obs_dim]``."""
    n = obs.shape[-2]
    if not 0 <= agent < n:
        raise ValueError(f"agent {agent} is not in a team of {n}")
    per_agent = per_agent_parameters(model)
    if per_agent:
        mean, log_std, _ = copies_call(model, per_agent, agent, n, obs)
    else:
        mean, log_std, _ = model(obs)
    return mean, log_std.exp()


@torch.no_grad()
def pairwise_distances(model: nn.Module, obs: torch.Tensor, on: str = "policy", world: torch.Tensor | None = None) -> torch.Tensor:
    """``[A, A]``: d(i, j) = mean over observations and slots of W2 between copies of i and of j.

    Symmetric with a zero diagonal. ``obs`` is ``[..., A, obs_dim]``; the leading dims are flattened.
    ``on`` is one of ``SND_BASES``; ``world`` (``[A, act]`` bool, by slot) is the mask of the
    dimensions that reach the world, which ``world`` and ``executed`` need (None: every dimension).
    """
    check_basis(on)
    obs = obs.reshape(-1, *obs.shape[-2:])
    n = obs.shape[-2]
    if per_agent_parameters(model):
        teams = [copies_policy(model, i, obs) for i in range(n)]
        means, stds = torch.stack([m for m, _ in teams]), torch.stack([s for _, s in teams])  # [A_copies, N, A, act]
    else:  # every team of copies is the model itself: one forward pass serves them all
        mean, std = copies_policy(model, 0, obs)
        means, stds = mean.expand(n, *mean.shape), std.expand(n, *std.shape)
    if on != "policy" and world is not None:
        # A discarded dimension is the same zero for every copy: its mean and std set equal.
        keep = world.to(means.device)
        means, stds = means * keep, torch.where(keep, stds, torch.ones_like(stds))
    w2 = w2_executed if on == "executed" else w2_diag_gaussian
    # One row at a time keeps the memory at [A, N, A] instead of [A, A, N, A].
    # (W2 squares the differences, so d(i, j) and d(j, i) come out bit for bit the same.)
    return torch.stack([w2(means[i], stds[i], means, stds).mean(dim=(1, 2)) for i in range(n)])


def snd(model: nn.Module, obs: torch.Tensor, on: str = "policy", world: torch.Tensor | None = None) -> float:
    """System Neural Diversity: the mean of d(i, j) over the pairs i < j (0 for a single agent)."""
    return snd_of(pairwise_distances(model, obs, on, world))


def snd_of(distances: torch.Tensor) -> float:
    """The mean of a pairwise-distance matrix ``[A, A]`` over the pairs i < j (0 for a single agent)."""
    n = distances.shape[0]
    if n < 2:
        return 0.0
    i, j = torch.triu_indices(n, n, offset=1)
    return float(distances[i, j].mean())


def spread_sample(obs: torch.Tensor, limit: int) -> torch.Tensor:
    """At most ``limit`` team observations ``[N, A, obs_dim]`` of ``obs [..., A, obs_dim]``, evenly
    spaced over the flattened batch: no random draw, so measuring consumes no RNG stream."""
    flat = obs.reshape(-1, *obs.shape[-2:])
    if len(flat) <= limit:
        return flat
    idx = torch.linspace(0, len(flat) - 1, limit, device=flat.device).round().long()
    return flat.index_select(0, idx)
