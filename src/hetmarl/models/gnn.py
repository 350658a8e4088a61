"""Translation-invariant message passing over the communication graph (paper §5).

    h_i = act( psi_i(z_i) + AGG_{j in N_i} phi_i(z_j || eps_i(e_ij)) )
    e_ij = (p_i - p_j) || |p_i - p_j| || (v_i - v_j)            (the authors' five edge features)

phi, psi and the edge encoder eps belong to the receiver i (with a shared model there is one of
each). Edges are relative, so shifting every agent by the same vector changes nothing. eps is a
small nonlinear MLP (``model.edge_layers``, 0 = the raw five features), as in the authors'
model: a linear message alone cannot form a function of the distance such as "close enough to
collide". The dense form works on ``[..., A, A, F]`` tensors, right for teams up to a few dozen.

With ``message_layers=1`` phi is linear, so for the node part aggregating first and
transforming after is exact:
sum_j m_ij (W_z z_j + W_e eps_ij + b) = W_z sum_j m_ij z_j + W_e sum_j m_ij eps_ij + (sum_j m_ij) b.
That path never builds the ``[A, A, hidden]`` tensor of node messages (only the narrow edge
tensor, which the edge encoder needs anyway); a deeper phi (``message_layers >= 2``) runs the
dense pair form.
"""

from __future__ import annotations

from typing import cast

import torch
from torch import nn

from hetmarl.models.layers import ACTIVATIONS, AgentLinear, AgentMLP

AGGREGATIONS = ("sum", "mean")
"""How a receiver combines its neighbours' messages (``model.aggregation``)."""

EDGE_FEATURES = 5  # relative position (2), distance (1), relative velocity (2)


def edge_features(pos: torch.Tensor, vel: torch.Tensor, senders: torch.Tensor | None = None) -> torch.Tensor:
    """``[..., A, 2]`` positions and velocities -> ``[..., A_i, K, 5]``: p_i - p_j, |p_i - p_j|, v_i - v_j.

    ``senders[i, k]`` is the k-th candidate sender j of receiver i; None means every agent (K = A).
    """
    x = torch.cat([pos, vel], dim=-1)
    x_j = x.unsqueeze(-3) if senders is None else x[..., senders, :]  # [..., (1 or A), K, 4]
    rel = x.unsqueeze(-2) - x_j
    dist = torch.linalg.vector_norm(rel[..., :2], dim=-1, keepdim=True)
    return torch.cat([rel[..., :2], dist, rel[..., 2:]], dim=-1)


def other_agents(n: int, device=None) -> torch.Tensor:
    """``[A, A-1]``: for each receiver i the indices j != i (the full graph without self-loops)."""
    idx = torch.arange(n, device=device)
    return torch.stack([torch.cat([idx[:i], idx[i + 1 :]]) for i in range(n)]) if n > 1 else idx.new_zeros(n, 0)


def neighbourhood(pos: torch.Tensor, comm_range: float | None) -> torch.Tensor:
    """``[..., A_i, A_j]`` bool: j is in N_i (j != i, within range; range None = everyone)."""
    n = pos.shape[-2]
    not_self = ~torch.eye(n, dtype=torch.bool, device=pos.device)
    if comm_range is None:
        return not_self.expand(*pos.shape[:-2], n, n)
    if comm_range <= 0:
        return torch.zeros(*pos.shape[:-2], n, n, dtype=torch.bool, device=pos.device)
    dist = torch.linalg.vector_norm(pos.unsqueeze(-2) - pos.unsqueeze(-3), dim=-1)
    return (dist <= comm_range) & not_self


def receiver_first(layer: nn.Module, pairs: torch.Tensor) -> torch.Tensor:
    """Apply a per-receiver layer to ``[..., i, k, F]`` pair features.

    AgentLinear maps over the agent axis -2; put the receiver i there and back.
    """
    return layer(pairs.transpose(-3, -2)).transpose(-3, -2)


class MessagePassing(nn.Module):
    senders: torch.Tensor  # a buffer, declared for the type checker

    def __init__(
        self,
        groups: int,
        n_agents: int,
        hidden: int,
        message_layers: int,
        activation: str,
        aggregation: str,
        comm_range: float | None,
        edge_layers: int = 1,
        edge_hidden: int = 32,
    ):
        super().__init__()
        self.comm_range, self.aggregation = comm_range, aggregation
        # Candidate senders of each receiver, built once: the other agents on a full graph (only
        # the A(A-1) real edges are encoded), everyone (masked by range) otherwise.
        senders = other_agents(n_agents) if comm_range is None else torch.arange(n_agents).expand(n_agents, n_agents).clone()
        self.register_buffer("senders", senders, persistent=False)
        self.psi = AgentLinear(groups, n_agents, hidden, hidden)
        self.edge_encoder: nn.Module | None = None
        edge_out = EDGE_FEATURES
        if edge_layers > 0:
            self.edge_encoder = AgentMLP(groups, n_agents, EDGE_FEATURES, edge_hidden, edge_hidden, edge_layers, activation)
            edge_out = edge_hidden
        self.phi = AgentMLP(groups, n_agents, hidden + edge_out, hidden, hidden, message_layers, activation, activate_last=False)
        self.act = ACTIVATIONS[activation]()

    def forward(self, z: torch.Tensor, pos: torch.Tensor, vel: torch.Tensor) -> torch.Tensor:
        n, senders = z.shape[-2], self.senders
        if self.comm_range is None:
            mask = torch.ones(*z.shape[:-2], n, max(n - 1, 0), dtype=z.dtype, device=z.device)
        else:
            mask = neighbourhood(pos, self.comm_range).to(z.dtype)  # [..., i, j]
        count = mask.sum(dim=-1, keepdim=True)  # [..., i, 1] neighbours of i
        edges = self.encode_edges(pos, vel, senders)
        if len(self.phi) == 1:
            agg = self.linear_messages(z, edges, mask, count)
        else:
            agg = self.dense_messages(z, edges, mask, senders)
        if self.aggregation == "mean":
            agg = agg / count.clamp(min=1)
        return self.act(self.psi(z) + agg)

    def encode_edges(self, pos: torch.Tensor, vel: torch.Tensor, senders: torch.Tensor | None = None) -> torch.Tensor:
        """``[..., i, k, E]``: the receiver's encoding of each candidate edge (or the raw five features)."""
        edges = edge_features(pos, vel, senders)
        return edges if self.edge_encoder is None else receiver_first(self.edge_encoder, edges)

    def linear_messages(self, z, edges, mask, count) -> torch.Tensor:
        """sum_j m_ij phi_i(z_j || eps_ij) for a linear phi, without the [A, A, hidden] node pairs."""
        m = mask.unsqueeze(-1)
        if self.comm_range is None:  # full graph: the sum over j != i is the total minus i
            sum_z = z.sum(dim=-2, keepdim=True) - z
        else:  # (a batched matmul of tiny [A, A] matrices is slower than this broadcast)
            sum_z = (m * z.unsqueeze(-3)).sum(dim=-2)  # sum_j m_ij z_j
        sum_e = (m * edges).sum(dim=-2)  # sum_j m_ij eps_ij
        phi = cast(AgentLinear, self.phi[0])
        return phi(torch.cat([sum_z, sum_e], dim=-1)) + (count - 1) * phi.bias.transpose(0, 1).squeeze(0)

    def dense_messages(self, z, edges, mask, senders) -> torch.Tensor:
        z_j = z[..., senders, :]  # [..., i, k, H] holds z_j for the k-th sender of i
        messages = receiver_first(self.phi, torch.cat([z_j, edges], dim=-1))  # [..., i, k, H]
        return (messages * mask.unsqueeze(-1)).sum(dim=-2)
