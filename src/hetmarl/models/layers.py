"""The layer that carries the architecture: a linear map with an agent dimension.

``AgentLinear`` holds ``weight[G, in, out]``. With ``G = 1`` every agent uses the same
parameters (homogeneous, GPPO); with ``G = n_agents`` each agent has its own (heterogeneous,
HetGPPO). Either way the forward pass is one batched matmul over ``x[..., n_agents, in]``,
never a Python loop over agents, so both cost about the same and a trained model can be cut
into per-agent pieces (``weight[i]``) for decentralised deployment.
"""

from __future__ import annotations

import math

import torch
from torch import nn

ACTIVATIONS = {"tanh": nn.Tanh, "relu": nn.ReLU, "elu": nn.ELU, "silu": nn.SiLU}


class AgentLinear(nn.Module):
    """``y[..., a, :] = x[..., a, :] @ weight[g(a)] + bias[g(a)]`` with g(a) = a or 0."""

    def __init__(self, groups: int, n_agents: int, in_features: int, out_features: int, gain: float = 1.0):
        super().__init__()
        if groups not in (1, n_agents):
            raise ValueError(f"groups must be 1 or n_agents={n_agents}, got {groups}")
        self.n_agents, self.in_features, self.out_features = n_agents, in_features, out_features
        self.weight = nn.Parameter(torch.empty(groups, in_features, out_features))
        self.bias = nn.Parameter(torch.zeros(groups, 1, out_features))
        for g in range(groups):  # orthogonal init per agent, as is usual for PPO
            nn.init.orthogonal_(self.weight.data[g].T, gain=gain)

    @property
    def shared(self) -> bool:
        return self.weight.shape[0] == 1

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        # x: [..., A, in]. Fold the leading dims into a batch and do one bmm with agents first.
        return self.product(x, self.weight, self.bias)

    def with_bias_times(self, x: torch.Tensor, scale: torch.Tensor | float) -> torch.Tensor:
        """``x @ weight + scale * bias``, the bias counted ``scale`` times: a number, or one count
        per row (``scale [..., A, 1]``). A number scales the bias of the one product; counts
        become one more input feature, and the bias one more row of the weight."""
        if not isinstance(scale, torch.Tensor):
            return self.product(x, self.weight, self.bias * scale)
        weight = torch.cat([self.weight, self.bias], dim=1)  # [G, in + 1, out]
        return self.product(torch.cat([x, scale.to(x.dtype)], dim=-1), weight, None)

    def product(self, x: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor | None) -> torch.Tensor:
        """``x [..., A, in] @ weight[g(a)] (+ bias[g(a)])`` for a ``weight [G, in, out]`` and ``bias [G, 1, out]``."""
        lead, width, out = x.shape[:-2], weight.shape[1], weight.shape[2]
        if weight.shape[0] == 1:  # one fused matmul (+ bias) over every agent of every sample
            flat = x.reshape(-1, width)
            y = flat @ weight[0] if bias is None else torch.addmm(bias[0, 0], flat, weight[0])
            return y.reshape(*x.shape[:-1], out)
        xa = x.reshape(-1, self.n_agents, width).transpose(0, 1)  # [A, B, in]
        y = torch.bmm(xa, weight) if bias is None else torch.baddbmm(bias, xa, weight)  # [A, B, out]
        return y.transpose(0, 1).reshape(*lead, self.n_agents, out)

    def extra_repr(self) -> str:
        return f"groups={self.weight.shape[0]}, in={self.in_features}, out={self.out_features}"


class AgentMLP(nn.Sequential):
    """Stack of AgentLinear layers with an activation between them (and after, if asked)."""

    def __init__(
        self,
        groups: int,
        n_agents: int,
        in_features: int,
        hidden: int,
        out_features: int,
        layers: int,
        activation: str,
        activate_last: bool = True,
        last_gain: float = math.sqrt(2),
    ):
        sizes = [in_features] + [hidden] * (layers - 1) + [out_features]
        modules: list[nn.Module] = []
        for i, (a, b) in enumerate(zip(sizes[:-1], sizes[1:])):
            last = i == len(sizes) - 2
            modules.append(AgentLinear(groups, n_agents, a, b, gain=last_gain if last else math.sqrt(2)))
            if not last or activate_last:
                modules.append(ACTIVATIONS[activation]())
        super().__init__(*modules)
