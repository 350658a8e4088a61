"""DiCo, Diversity Control (Bettini, Kortvelesy and Prorok, ICML 2024): a team whose behavioural
diversity is set by a target instead of being whatever training makes of it.

    mu_i(o) = mu_h(o) + r * Delta_i(o),    sigma_i(o) = sigma_h(o),    r = snd_target / SND_hat

``mu_h`` and ``sigma_h`` come from a parameter-shared network (the gppo model: encoder, message
passing, policy head), which also gives every agent's value. ``Delta_i`` comes from per-agent
networks of the same architecture that output only a mean deviation (``Deviations`` below).
Because sigma is shared and mu_h cancels in every pair, ``W2(pi_i, pi_j) = r |Delta_i - Delta_j|``:
the team's SND is r times the SND of the Delta networks, and equals the target while ``SND_hat``
is that SND. Targets: 0 gives r = 0 (a homogeneous team), a negative one r = 1 (unconstrained).

Where the deviation is added: to the shared Gaussian's mean, so the identity above is exact in
the units SND is measured in (those of ``hetmarl.models.diversity.snd``). With the default
``model.distribution=tanh_normal`` that mean is before the tanh which bounds the executed
action, as in the authors' DiCo (a TanhNormal in BenchMARL). With ``squashed_mean`` it is after
the shared mean's tanh: added inside it, ``tanh(pre_h + r Delta_i)`` would shrink every
difference by tanh' near the shared mean, and the team's SND would fall short of the target
wherever that mean approaches its bounds. The sum is not clamped either (a clamp shrinks the
distance where it binds, and stops its gradient there): the environment clamps the executed
action, as it clamps every sampled one.

The estimate ``SND_hat`` is a buffer, so checkpoints carry it. The trainer starts it from the SND
measured on its first reset's observations, before the first rollout acts on it; after every
gradient step it follows ``SND_hat <- (1 - tau) SND_hat + tau SND_batch`` (``model.snd_tau``,
0.01 as the authors), SND_batch measured on up to 512 observations of that minibatch. Once per
iteration would lag by about 1 / tau iterations; per step it lags by about 1 / tau steps, and the
deviations' own SND grows fast while the team learns (several-fold in 200 steps on het_mass,
since r, held constant in the gradient, does not stop it), so the team's SND overshoots the
target by roughly that growth over 1 / tau steps. Measured on het_mass (4 iterations of 48
steps, 3 seeds, SND on the last training batch, target 0.3): 0.44-0.55 with tau = 0.01,
0.31-0.33 with tau = 0.1; on the evaluation episodes (mean actions, other states) 0.31-0.35.
Measuring draws no random numbers: runs stay deterministic and resumable.

Which SND the target holds is ``model.snd_on`` (``models.diversity.SND_BASES``). On ``policy``
(the default) and ``world`` the estimate is the deviations' SND, over every action dimension or
over those that reach the world: the identity above holds on either. On ``executed`` the clamp
breaks it, so the estimate is the team's SND on its executed actions at the current r, divided by
that r: then ``r <- target / estimate = r * target / SND_executed(r)``, which settles where the
executed SND equals the target (it grows with r, and more slowly than r where the clamp binds).
"""

from __future__ import annotations

import math

import torch
from torch import nn

from hetmarl.config import ModelConfig
from hetmarl.models.diversity import copies_call, w2_executed
from hetmarl.models.gnn import MessagePassing
from hetmarl.models.layers import AgentMLP

ESTIMATE_OBSERVATIONS = 512
"""Team observations a measurement of the estimate uses at most: enough for a mean over states,
cheap beside the gradient step it follows (one forward pass of the deviations per agent)."""


def diversity_scale(target: float, estimate: torch.Tensor, n_agents: int) -> torch.Tensor:
    """r: ``target / estimate``; 0 for target 0; 1 for a negative target, one agent, or no usable
    estimate (NaN before the first measurement, or 0: identical deviations cannot be scaled apart)."""
    if target == 0:
        return torch.zeros_like(estimate)
    if target < 0 or n_agents < 2:
        return torch.ones_like(estimate)
    usable = torch.isfinite(estimate) & (estimate > 0)
    return torch.where(usable, target / estimate, torch.ones_like(estimate))


class Deviations(nn.Module):
    """The per-agent networks ``Delta_i`` (node features ``[..., A, in]`` -> ``[..., A, act]``)
    and the running SND estimate their scale is set from."""

    estimate: torch.Tensor  # a buffer, declared for the type checker

    world: torch.Tensor

    def __init__(
        self,
        cfg: ModelConfig,
        n_agents: int,
        in_features: int,
        act_dim: int,
        comm_range: float | None,
        world_actions: list[list[bool]] | None = None,
    ):
        super().__init__()
        self.n_agents, self.target, self.tau, self.on = n_agents, cfg.snd_target, cfg.snd_tau, cfg.snd_on
        h, act = cfg.hidden, cfg.activation
        self.encoder = AgentMLP(n_agents, n_agents, in_features, h, h, cfg.encoder_layers, act)
        # The same neighbour form as the shared network.
        graph = (comm_range, cfg.edge_layers, cfg.edge_hidden, cfg.neighbours, cfg.max_neighbours)
        self.gnn = MessagePassing(n_agents, n_agents, h, cfg.message_layers, act, cfg.aggregation, *graph)
        # Unconstrained (r = 1), near zero at first like the shared mean: the team starts almost
        # homogeneous. With a target, r sets the size anyway, and a near-zero Delta would need a
        # huge r that magnifies every gradient step of the deviations into the actions, faster
        # than the estimate follows (measured: the team's SND then ran further past the target).
        gain = 1.0 if self.target > 0 else 0.01
        self.head = AgentMLP(n_agents, n_agents, h, h, act_dim, cfg.head_layers + 1, act, activate_last=False, last_gain=gain)
        self.register_buffer("estimate", torch.tensor(math.nan))
        # Not in checkpoints: it is the scenario's, rebuilt with the model.
        every = [[True] * act_dim for _ in range(n_agents)]
        world = every if cfg.snd_on == "policy" or world_actions is None else world_actions
        self.register_buffer("world", torch.tensor(world, dtype=torch.bool), persistent=False)

    def forward(self, nodes: torch.Tensor, pos: torch.Tensor, vel: torch.Tensor) -> torch.Tensor:
        return self.head(self.gnn(self.encoder(nodes), pos, vel))

    def scale(self) -> torch.Tensor:
        return diversity_scale(self.target, self.estimate, self.n_agents)

    @torch.no_grad()
    def snd(self, nodes: torch.Tensor, pos: torch.Tensor, vel: torch.Tensor, shared=None) -> torch.Tensor:
        """SND of the deviations: the mean over pairs i < j, observations and slots of
        ``|Delta^(i) - Delta^(j)|`` on the dimensions of ``self.world``, where ``Delta^(i)`` is the
        team whose every slot runs agent i's networks, built by
        ``hetmarl.models.diversity.copies_call`` as the policy's SND builds it. On ``executed``,
        with ``shared`` = (the shared mean, the std): the team's executed SND at the current r,
        divided by r."""
        n = self.n_agents
        if n < 2:
            return torch.zeros((), device=nodes.device)
        params = dict(self.named_parameters())  # every one of them is per agent
        team = torch.stack([copies_call(self, params, i, n, nodes, pos, vel) for i in range(n)])  # [copies of i, N, A, act]
        team = team * self.world  # a dimension the world discards is the same zero for every copy
        i, j = torch.triu_indices(n, n, offset=1, device=nodes.device)
        if self.on == "executed" and shared is not None:
            mean, std = shared
            r = self.scale()
            means = mean * self.world + r * team  # the copies' means, [copies, N, A, act]
            return w2_executed(means[i], std, means[j], std).mean() / r
        return torch.linalg.vector_norm(team[i] - team[j], dim=-1).mean()

    @torch.no_grad()
    def track(self, nodes: torch.Tensor, pos: torch.Tensor, vel: torch.Tensor, shared=None) -> None:
        """Soft-update the estimate from a measurement on these observations (the first one is
        taken as it is). Without a positive target r does not depend on it: nothing to measure.
        ``shared``: the shared mean and std, which the ``executed`` basis needs."""
        if self.target <= 0 or self.n_agents < 2:
            return
        value = self.snd(nodes, pos, vel, shared)
        soft = (1 - self.tau) * self.estimate + self.tau * value
        self.estimate.copy_(torch.where(torch.isnan(self.estimate), value, soft))
