"""Translation-invariant message passing over the communication graph (paper §5).

    h_i = act( psi_i(z_i) + AGG_{j in N_i} phi_i(z_j || eps_i(e_ij)) )
    e_ij = (p_i - p_j) || |p_i - p_j| || (v_i - v_j)            (the authors' five edge features)

phi, psi and the edge encoder eps belong to the receiver i (with a shared model there is one of
each). Edges are relative, so shifting every agent by the same vector changes nothing. eps is a
small nonlinear MLP (``model.edge_layers``, 0 = the raw five features), as in the authors'
model: a linear message alone cannot form a function of the distance such as "close enough to
collide".

Two representations of N_i (``model.neighbours``), both ``[..., A_i, K, F]`` tensors of candidate
senders masked by range:

- dense: every agent is a candidate (K = A, or A - 1 on a full graph), so the cost grows as A².
  Right for the paper's teams of 2 to 4.
- sparse: each receiver's ``model.max_neighbours`` nearest other agents, picked per sample, masked
  where fewer are in range, so the pair tensors grow as A K. It is the dense result exactly
  whenever no receiver has more than K agents in range, and otherwise keeps the K nearest.

With ``message_layers=1`` phi is linear, so for the node part aggregating first and
transforming after is exact:
sum_j m_ij (W_z z_j + W_e eps_ij + b) = W_z sum_j m_ij z_j + W_e sum_j m_ij eps_ij + (sum_j m_ij) b.
That path never applies phi to the ``[A, K, hidden]`` node pairs (only the narrow edge tensor
goes through the edge encoder, which needs it anyway); a deeper phi (``message_layers >= 2``) runs
the pair form.
"""

from __future__ import annotations

import math
from typing import cast

import torch
from torch import nn

from hetmarl.models.layers import ACTIVATIONS, AgentLinear, AgentMLP

AGGREGATIONS = ("sum", "mean")
"""How a receiver combines its neighbours' messages (``model.aggregation``)."""

NEIGHBOURS = ("dense", "sparse", "auto")
"""How each receiver's neighbours are represented (``model.neighbours``); see ``neighbour_form``."""

AUTO_SPARSE_AGENTS = 16
"""``auto`` is sparse from this team size up (with a communication range). Measured with
benchmarks/bench_teams.py (docs/performance.md; K = 8, navigation, 2-core CPU): the sparse update
took 0.61 x the dense one's time at 16 agents, 0.38 x at 32 and 0.18 x at 64, but 1.1 to 1.3 x at
8, where K holds every other agent and the neighbour search is pure overhead."""

EDGE_FEATURES = 5  # relative position (2), distance (1), relative velocity (2)


def neighbour_form(neighbours: str, n_agents: int, comm_range: float | None, max_neighbours: int) -> str:
    """What ``model.neighbours`` means for this team: "dense" or "sparse".

    auto is sparse for teams of ``AUTO_SPARSE_AGENTS`` or more that have a communication range
    and more other agents than ``max_neighbours``. Without a range every agent hears everyone by
    definition, and keeping only the K nearest would be another model: auto stays dense there.
    """
    if neighbours != "auto":
        return neighbours
    sparse = comm_range is not None and n_agents >= AUTO_SPARSE_AGENTS and max_neighbours < n_agents - 1
    return "sparse" if sparse else "dense"


def gather_senders(x: torch.Tensor, senders: torch.Tensor) -> torch.Tensor:
    """``x [..., A, F]`` -> ``[..., A_i, K, F]``: x_j for the k-th sender j of each receiver i.

    ``senders`` is ``[A, K]`` (one list for every sample) or ``[..., A, K]`` (a list per sample).
    """
    if senders.dim() == 2:
        return x[..., senders, :]
    # Per sample: one index_select over the flattened agents, so that the backward pass adds into
    # [..., A, F] and never materialises an [..., A, A, F] tensor (as take_along_dim's would).
    n, f = x.shape[-2], x.shape[-1]
    batch = math.prod(senders.shape[:-2])
    offsets = torch.arange(batch, device=x.device).mul_(n).view(batch, 1, 1)
    flat = (senders.reshape(batch, n, -1) + offsets).reshape(-1)
    return x.reshape(batch * n, f).index_select(0, flat).reshape(*senders.shape, f)


def edge_features(pos: torch.Tensor, vel: torch.Tensor, senders: torch.Tensor | None = None) -> torch.Tensor:
    """``[..., A, 2]`` positions and velocities -> ``[..., A_i, K, 5]``: p_i - p_j, |p_i - p_j|, v_i - v_j.

    ``senders[i, k]`` (or ``senders[..., i, k]``, per sample) is the k-th candidate sender j of
    receiver i; None means every agent (K = A).
    """
    x = torch.cat([pos, vel], dim=-1)
    x_j = x.unsqueeze(-3) if senders is None else gather_senders(x, senders)  # [..., (1 or A), K, 4]
    rel = x.unsqueeze(-2) - x_j
    dist = torch.linalg.vector_norm(rel[..., :2], dim=-1, keepdim=True)
    return torch.cat([rel[..., :2], dist, rel[..., 2:]], dim=-1)


def other_agents(n: int, device=None) -> torch.Tensor:
    """``[A, A-1]``: for each receiver i the indices j != i (the full graph without self-loops)."""
    idx = torch.arange(n, device=device)
    return torch.stack([torch.cat([idx[:i], idx[i + 1 :]]) for i in range(n)]) if n > 1 else idx.new_zeros(n, 0)


def in_range(dist: torch.Tensor, comm_range: float | None) -> torch.Tensor:
    """Bool of the same shape: the pair at distance ``dist`` exchanges messages (None: always)."""
    if comm_range is None:
        return torch.ones_like(dist, dtype=torch.bool)
    if comm_range <= 0:  # no communication, even between agents that coincide
        return torch.zeros_like(dist, dtype=torch.bool)
    return dist <= comm_range


def neighbourhood(pos: torch.Tensor, comm_range: float | None) -> torch.Tensor:
    """``[..., A_i, A_j]`` bool: j is in N_i (j != i, within range; range None = everyone)."""
    n = pos.shape[-2]
    not_self = ~torch.eye(n, dtype=torch.bool, device=pos.device)
    if comm_range is None:
        return not_self.expand(*pos.shape[:-2], n, n)
    dist = torch.linalg.vector_norm(pos.unsqueeze(-2) - pos.unsqueeze(-3), dim=-1)
    return in_range(dist, comm_range) & not_self


def nearest_senders(pos: torch.Tensor, k: int) -> torch.Tensor:
    """``[..., A_i, K]``: per sample, the indices of each receiver's k nearest other agents.

    A top-k over the ``[..., A, A]`` distances: quadratic in the team, but one float per pair,
    without gradient, against the dense form's ``hidden + edge_hidden`` floats per pair and their
    gradients; the pair tensors that the messages need are then ``[..., A, K]``.
    """
    n = pos.shape[-2]
    with torch.no_grad():  # the indices only; the edge features are recomputed from the picked pairs
        flat = pos.reshape(-1, n, pos.shape[-1])
        # The exact (not matrix-product) form, so distances agree with the edge features' own.
        dist = torch.cdist(flat, flat, compute_mode="donot_use_mm_for_euclid_dist")
        dist.diagonal(dim1=-2, dim2=-1).fill_(math.inf)  # never one's own sender
        senders = dist.topk(k, dim=-1, largest=False, sorted=False).indices
    return senders.reshape(*pos.shape[:-2], n, k)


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
        neighbours: str = "dense",
        max_neighbours: int = 8,
    ):
        super().__init__()
        self.comm_range, self.aggregation = comm_range, aggregation
        self.sparse = neighbour_form(neighbours, n_agents, comm_range, max_neighbours) == "sparse"
        self.max_neighbours = min(max_neighbours, max(n_agents - 1, 0))  # K of the sparse form
        # Candidate senders of the dense form, built once: the other agents on a full graph (only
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
        n = z.shape[-2]
        if self.sparse:
            senders = nearest_senders(pos, self.max_neighbours)
            raw = edge_features(pos, vel, senders)
            mask = in_range(raw[..., 2], self.comm_range).to(z.dtype)  # [..., i, k]
        else:
            senders = self.senders
            raw = edge_features(pos, vel, senders)
            if self.comm_range is None:
                mask = torch.ones(*z.shape[:-2], n, max(n - 1, 0), dtype=z.dtype, device=z.device)
            else:
                mask = neighbourhood(pos, self.comm_range).to(z.dtype)  # [..., i, j]
        count = mask.sum(dim=-1, keepdim=True)  # [..., i, 1] neighbours of i
        edges = self.encode(raw)
        if len(self.phi) == 1:
            agg = self.linear_messages(z, edges, mask, count, senders)
        else:
            agg = self.dense_messages(z, edges, mask, senders)
        if self.aggregation == "mean":
            agg = agg / count.clamp(min=1)
        return self.act(self.psi(z) + agg)

    def encode(self, raw: torch.Tensor) -> torch.Tensor:
        """``[..., i, k, 5]`` raw edge features -> the receiver's encoding ``[..., i, k, E]``."""
        return raw if self.edge_encoder is None else receiver_first(self.edge_encoder, raw)

    def encode_edges(self, pos: torch.Tensor, vel: torch.Tensor, senders: torch.Tensor | None = None) -> torch.Tensor:
        """``[..., i, k, E]``: the receiver's encoding of each candidate edge (or the raw five features)."""
        return self.encode(edge_features(pos, vel, senders))

    def linear_messages(self, z, edges, mask, count, senders) -> torch.Tensor:
        """sum_j m_ij phi_i(z_j || eps_ij) for a linear phi, without applying phi to the node pairs."""
        m = mask.unsqueeze(-1)
        if self.sparse:
            sum_z = (m * gather_senders(z, senders)).sum(dim=-2)  # [..., i, K, H]: K << A
        elif self.comm_range is None:  # full graph: the sum over j != i is the total minus i
            sum_z = z.sum(dim=-2, keepdim=True) - z
            count = z.shape[-2] - 1  # the same A - 1 senders for every receiver: a number, not a tensor
        else:  # (a batched matmul of tiny [A, A] matrices is slower than this broadcast)
            sum_z = (m * z.unsqueeze(-3)).sum(dim=-2)  # sum_j m_ij z_j
        sum_e = (m * edges).sum(dim=-2)  # sum_j m_ij eps_ij
        # Each neighbour's message carries phi's bias: count_i of them, all in the one product.
        return cast(AgentLinear, self.phi[0]).with_bias_times(torch.cat([sum_z, sum_e], dim=-1), count)

    def dense_messages(self, z, edges, mask, senders) -> torch.Tensor:
        """sum_j m_ij phi_i(z_j || eps_ij), phi applied to every candidate pair (any phi, either form)."""
        z_j = gather_senders(z, senders)  # [..., i, k, H] holds z_j for the k-th sender of i
        messages = receiver_first(self.phi, torch.cat([z_j, edges], dim=-1))  # [..., i, k, H]
        return (messages * mask.unsqueeze(-1)).sum(dim=-2)
