"""Translation-invariant message passing over the communication graph (paper §5).

    h_i = act( psi_i(z_i) + AGG_{j in N_i} phi_i(z_j || e_ij) ),   e_ij = (p_i - p_j) || (v_i - v_j)

phi and psi belong to the receiver i (with a shared model there is only one of each). Edges are
relative, so shifting every agent by the same vector changes nothing. The dense form works on
``[..., A, A, F]`` tensors, which is right for teams up to a few dozen agents.

With ``message_layers=1`` phi is linear, so aggregating first and transforming after is exact:
sum_j m_ij (W [z_j || e_ij] + b) = W [sum_j m_ij z_j || sum_j m_ij e_ij] + (sum_j m_ij) b.
That path never builds the ``[A, A]`` pair tensor and costs one ordinary layer; deeper phi
(``message_layers >= 2``) runs the dense pair form.
"""

from __future__ import annotations

import torch
from torch import nn

from hetmarl.models.layers import ACTIVATIONS, AgentLinear, AgentMLP

EDGE_FEATURES = 4  # relative position (2) and relative velocity (2)


def edge_features(pos: torch.Tensor, vel: torch.Tensor) -> torch.Tensor:
    """``[..., A, 2]`` positions and velocities -> ``[..., A_i, A_j, 4]`` with e_ij = x_i - x_j."""
    x = torch.cat([pos, vel], dim=-1)
    return x.unsqueeze(-2) - x.unsqueeze(-3)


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


class MessagePassing(nn.Module):
    def __init__(
        self,
        groups: int,
        n_agents: int,
        hidden: int,
        message_layers: int,
        activation: str,
        aggregation: str,
        comm_range: float | None,
    ):
        super().__init__()
        self.comm_range, self.aggregation = comm_range, aggregation
        self.psi = AgentLinear(groups, n_agents, hidden, hidden)
        self.phi = AgentMLP(groups, n_agents, hidden + EDGE_FEATURES, hidden, hidden, message_layers, activation, activate_last=False)
        self.act = ACTIVATIONS[activation]()

    def forward(self, z: torch.Tensor, pos: torch.Tensor, vel: torch.Tensor) -> torch.Tensor:
        mask = neighbourhood(pos, self.comm_range).to(z.dtype)  # [..., i, j]
        count = mask.sum(dim=-1, keepdim=True)  # [..., i, 1] neighbours of i
        if len(self.phi) == 1:
            agg = self.linear_messages(z, pos, vel, mask, count)
        else:
            agg = self.dense_messages(z, pos, vel, mask)
        if self.aggregation == "mean":
            agg = agg / count.clamp(min=1)
        return self.act(self.psi(z) + agg)

    def linear_messages(self, z, pos, vel, mask, count) -> torch.Tensor:
        """sum_j m_ij phi_i(z_j || e_ij) for a linear phi, without the pair tensor."""
        x = torch.cat([pos, vel], dim=-1)
        if self.comm_range is None:  # full graph: the sum over j != i is the total minus i
            sum_z = z.sum(dim=-2, keepdim=True) - z
            sum_x = x.sum(dim=-2, keepdim=True) - x
        else:  # (a batched matmul of tiny [A, A] matrices is slower than this broadcast)
            m = mask.unsqueeze(-1)
            sum_z = (m * z.unsqueeze(-3)).sum(dim=-2)  # sum_j m_ij z_j
            sum_x = (m * x.unsqueeze(-3)).sum(dim=-2)
        sum_e = count * x - sum_x  # sum_j m_ij (x_i - x_j)
        phi = self.phi[0]
        return phi(torch.cat([sum_z, sum_e], dim=-1)) + (count - 1) * phi.bias.transpose(0, 1).squeeze(0)

    def dense_messages(self, z, pos, vel, mask) -> torch.Tensor:
        n = z.shape[-2]
        z_j = z.unsqueeze(-3).expand(*z.shape[:-2], n, n, z.shape[-1])  # [..., i, j, H] holds z_j
        pair = torch.cat([z_j, edge_features(pos, vel)], dim=-1)
        # phi belongs to the receiver i: put i on the agent axis (-2) that AgentLinear maps over.
        messages = self.phi(pair.transpose(-3, -2)).transpose(-3, -2)  # [..., i, j, H]
        return (messages * mask.unsqueeze(-1)).sum(dim=-2)
