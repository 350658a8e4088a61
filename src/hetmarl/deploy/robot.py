"""One robot's share of a trained team, as two plain PyTorch modules split at the communication step.

A team model (``models.ActorCritic``) computes every agent at once with ``AgentLinear`` layers of
``weight[G, in, out]``. Robot i keeps only group ``g = 0`` (shared parameters) or ``g = i`` (its
own), copied into ordinary ``nn.Linear`` layers, so what is exported holds no other agent's
parameters and runs without hetmarl:

    RobotMessage  obs [obs_dim]                        -> message [H + 4]  = z_i || p_i || v_i
    RobotPolicy   message [H + 4], received [K, H + 4] -> action [action_size] in the env's units

``RobotPolicy`` evaluates, for receiver i and the K messages it got,

    e_ij = (p_i - p_j, |p_i - p_j|, v_i - v_j)
    h_i  = act( psi_i(z_i) + AGG_j phi_i(z_j || eps_i(e_ij)) )        AGG: sum, or sum / max(K, 1)
    a_i  = tanh(mean_i(h_i))[:action_size] * u_range_i              mean_i: the head's mean outputs

which is ``models.gnn.MessagePassing`` for one receiver. The team model may take the sum before a
linear phi (an exact rewrite); here each message is transformed on its own, as a robot receives
them. A family without communication (ippo, mappo's actor) has ``h_i = z_i`` and ignores
``received``, which stays an input so that every family has one interface.
"""

from __future__ import annotations

from typing import cast

import torch
from torch import nn

from hetmarl.models import ActorCritic, AgentLinear
from hetmarl.models.gnn import MessagePassing

POS_VEL = 4  # a message ends with the sender's position (2) and velocity (2)


def agent_slice(layers: nn.Module, g: int) -> nn.Sequential:
    """An ``AgentMLP`` (or a single ``AgentLinear``) cut down to group ``g``: plain Linear layers."""
    stack = list(layers) if isinstance(layers, nn.Sequential) else [layers]
    plain: list[nn.Module] = []
    for layer in stack:
        if isinstance(layer, AgentLinear):
            linear = nn.Linear(layer.in_features, layer.out_features)
            with torch.no_grad():  # AgentLinear computes x @ W[g] + b[g]; nn.Linear stores W transposed
                linear.weight.copy_(layer.weight[g].T)
                linear.bias.copy_(layer.bias[g, 0])
            plain.append(linear)
        else:  # an activation: stateless, a fresh one of the same kind
            plain.append(type(layer)())
    return nn.Sequential(*plain)


def robot_group(model: ActorCritic, i: int) -> int:
    return 0 if model.family.shared else i


def message_dim(model: ActorCritic) -> int:
    """``H + 4``: z_i (the encoder's width, which the policy head reads) and p_i, v_i."""
    return cast(AgentLinear, model.policy_head[0]).in_features + POS_VEL


class RobotMessage(nn.Module):
    """Robot i's part 1: its observation -> the message it sends (``z_i || p_i || v_i``)."""

    keep: torch.Tensor  # buffers, declared for the type checker
    index: torch.Tensor

    def __init__(self, model: ActorCritic, i: int):
        super().__init__()
        self.pos_slice, self.vel_slice = model.pos_slice, model.vel_slice
        self.register_buffer("keep", model.keep.clone())
        # gppo-index: the one-hot index is a constant of this robot's network, not an input.
        self.with_index = model.family.index
        self.register_buffer("index", model.agent_index[i].clone())
        self.encoder = agent_slice(model.encoder, robot_group(model, i))

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        x = obs.index_select(-1, self.keep)
        if self.with_index:
            x = torch.cat([x, self.index], dim=-1)
        z = self.encoder(x)
        return torch.cat([z, obs[self.pos_slice], obs[self.vel_slice]], dim=-1)


class RobotPolicy(nn.Module):
    """Robot i's part 2: its own message and the K it received -> its deterministic action."""

    u_range: torch.Tensor  # a buffer, declared for the type checker

    def __init__(self, model: ActorCritic, i: int, u_range: torch.Tensor, action_size: int):
        super().__init__()
        g = robot_group(model, i)
        self.hidden = message_dim(model) - POS_VEL
        self.act_dim, self.action_size = model.act_dim, action_size
        self.register_buffer("u_range", u_range[:action_size].clone().float())
        gnn = cast(MessagePassing | None, model.gnn)
        self.comm = gnn is not None
        if gnn is not None:
            self.aggregation = gnn.aggregation
            self.psi = agent_slice(gnn.psi, g)
            self.edge_encoder = agent_slice(gnn.edge_encoder, g) if gnn.edge_encoder is not None else None
            self.phi = agent_slice(gnn.phi, g)
            self.act = type(gnn.act)()
        # The head's last layer emits the mean and the log-std; a robot runs the mean only.
        self.policy_head = agent_slice(model.policy_head, g)
        last = cast(nn.Linear, self.policy_head[-1])
        last.weight, last.bias = nn.Parameter(last.weight[: self.act_dim].clone()), nn.Parameter(last.bias[: self.act_dim].clone())

    def forward(self, message: torch.Tensor, received: torch.Tensor) -> torch.Tensor:
        z = message[: self.hidden]
        h = self.act(self.psi(z) + self.aggregate(message, received)) if self.comm else z
        mean = torch.tanh(self.policy_head(h))
        return mean[: self.action_size] * self.u_range

    def aggregate(self, message: torch.Tensor, received: torch.Tensor) -> torch.Tensor:
        z_j = received[:, : self.hidden]
        rel = message[self.hidden :] - received[:, self.hidden :]  # [K, 4]: p_i - p_j || v_i - v_j
        dist = torch.linalg.vector_norm(rel[:, :2], dim=-1, keepdim=True)
        edges = torch.cat([rel[:, :2], dist, rel[:, 2:]], dim=-1)
        if self.edge_encoder is not None:
            edges = self.edge_encoder(edges)
        agg = self.phi(torch.cat([z_j, edges], dim=-1)).sum(dim=0)
        if self.aggregation == "mean":
            # K from the tensor, not from Python: the exported graph must divide by the K it is given.
            count = torch.ones_like(received[:, :1]).sum(dim=0)
            agg = agg / count.clamp(min=1.0)
        return agg
