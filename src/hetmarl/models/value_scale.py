"""The critic's targets in their own units: returns standardised by their statistics (PopArt).

A value head trained on raw returns has a loss as large as the returns' variance. On a reward
scale of hundreds that dwarfs the policy loss: its gradient then decides what the encoder and
the GNN, shared by policy and value, learn, and what the gradient-norm clip leaves of the
policy's step. ``ValueScale`` keeps the mean and standard deviation of the latest batch's
returns; the value head predicts ``(return - mean) / std``, and the model reports
``std * prediction + mean``, so everything outside the model sees returns. The loss divides the
error by ``std`` (``ActorCritic.value_unit``): the same size on any reward scale.

When the statistics change, the head's last layer is rescaled so that every value it predicted
stays what it was ("preserving outputs precisely", van Hasselt et al. 2016): only the targets'
units move, never the critic's estimates.
"""

from __future__ import annotations

import torch
from torch import nn

from hetmarl.models.layers import AgentLinear

MIN_STD = 1e-4
"""Floor of the returns' standard deviation: a batch of equal returns must not divide by zero."""


class ValueScale(nn.Module):
    mean: torch.Tensor  # buffers, declared for the type checker
    std: torch.Tensor

    def __init__(self) -> None:
        super().__init__()
        self.register_buffer("mean", torch.zeros(()))
        self.register_buffer("std", torch.ones(()))

    def forward(self, prediction: torch.Tensor) -> torch.Tensor:
        """The head's standardised ``prediction`` as a return, in float32 (a bf16 product of
        returns near 1 000 would round them by several units)."""
        return prediction.float() * self.std + self.mean

    @torch.no_grad()
    def fit(self, returns: torch.Tensor, last: AgentLinear) -> None:
        """Take the statistics of ``returns`` (every agent's, one batch), and rescale ``last``,
        the value head's last layer, so that its outputs as returns are unchanged."""
        returns = returns.float()
        mean, std = returns.mean(), returns.std().clamp(min=MIN_STD)
        last.weight.mul_(self.std / std)
        last.bias.mul_(self.std).add_(self.mean - mean).div_(std)
        self.mean.copy_(mean)
        self.std.copy_(std)
