"""An exact speed-up of the passage scenarios' reward: no contact distances when contacts cost 0.

VMAS 1.5.2's joint_passage and joint_passage_size compute, in every step's reward, the distance
of each robot (and the package) to every passage box and outer wall, and of the rod to every box,
to add ``collision_reward`` wherever one touches. joint_passage does so even when
``collision_reward`` is 0, its default and the setting of the paper's Fig. 7: then every addition
adds 0 and the distances cannot change the reward. Those distances are the larger part of the
reward's work, and the reward a large share of the step (benchmarks/bench_physics.py).

``skip_unpaid_collision_distances`` wraps one scenario instance's ``reward``: while it runs with
a zero ``collision_reward``, the world answers ``get_distance`` with "far" (+inf) instead of
computing it. The reward reads ``get_distance`` for nothing else, and the world's physics never
calls it, so rewards, observations and trajectories are bit for bit VMAS's
(tests/test_physics.py). The VMAS classes, and other users of VMAS in the process, are unchanged.
"""

from __future__ import annotations

from typing import Any

import torch

PASSAGE_SCENARIOS = ("joint_passage", "joint_passage_size")
"""By name: VMAS builds a scenario named by a string from its file, under a class of no module."""


def skip_unpaid_collision_distances(name: str, scenario: Any) -> None:
    """Make the reward of ``scenario``, built as the scenario ``name``, skip its contact distances
    while its ``collision_reward`` is 0 (read at every call). Other scenarios are left as they are."""
    if name not in PASSAGE_SCENARIOS:
        return
    reward = scenario.reward
    world = scenario.world
    # One answer for every call: the reward only compares it, never writes into it.
    far_away = torch.full((world.batch_dim,), float("inf"), device=world.device)

    def far(entity_a: Any, entity_b: Any, env_index: int | None = None) -> torch.Tensor:
        return far_away if env_index is None else far_away[:1]

    def reward_without_unpaid_distances(agent: Any) -> torch.Tensor:
        if scenario.collision_reward != 0:
            return reward(agent)
        # An attribute of the instance is found before the class's method, so the reward calls this.
        world.get_distance = far
        try:
            return reward(agent)
        finally:
            del world.get_distance

    scenario.reward = reward_without_unpaid_distances
