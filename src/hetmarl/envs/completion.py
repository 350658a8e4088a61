"""give_way's task completion: how far both robots have come toward their goals, on x only.

The authors' measure (their plotting script), with thresholds at ±2:

    completion = 1 - (|min(x_1 - 2, 0)| + |max(x_2 + 2, 0)|) / 8

In VMAS 1.5.2's give_way, ``agent_0`` (robot 1) spawns at x = -2 and ``agent_1`` (robot 2) at
x = +2, so completion is 0 at the spawn and 1 once robot 1 is at x >= 2 and robot 2 at x <= -2.
Both ``hetmarl deploy`` (``analysis.deployment``) and ``hetmarl sim-plant`` (``deploy.world``)
report it, so it sits on the floor they share.
"""

from __future__ import annotations

import torch

X_GOAL = 2.0  # the authors' thresholds: robot 1 to x >= 2, robot 2 to x <= -2
X_SPAN = 8.0  # the sum of both distances at the spawn (4 + 4): completion 0 there


def completion(x1: torch.Tensor, x2: torch.Tensor) -> torch.Tensor:
    """The authors' task completion from robot 1's (agent_0) and robot 2's (agent_1) x."""
    return 1 - ((x1 - X_GOAL).clamp(max=0).abs() + (x2 + X_GOAL).clamp(min=0).abs()) / X_SPAN
