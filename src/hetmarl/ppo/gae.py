"""Generalised advantage estimation, per agent.

Each agent uses its own reward and its own value: tensors are ``[T, E, A]`` and the recursion
runs over T only. Termination cuts the bootstrap (the value after it is zero); a truncation, an
episode cut where it does not end, bootstraps from the value of the observation where it stands,
which the caller puts in ``next_values`` at that step.
"""

from __future__ import annotations

import torch


def gae(
    rewards: torch.Tensor,
    values: torch.Tensor,
    next_values: torch.Tensor,
    terminated: torch.Tensor,
    episode_end: torch.Tensor,
    gamma: float,
    gae_lambda: float,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Advantages and value targets (returns), both shaped like ``rewards``.

    Args:
        rewards, values, next_values: ``[T, E, A]``. ``next_values[t]`` is V(s_{t+1}); at a
            truncation it is V(observation at the cut), not the value of a reset state.
        terminated: ``[T, E]`` bool, the episode ended in a terminal state at step t.
        episode_end: ``[T, E]`` bool, terminated or truncated at step t (no recursion across it).
    """
    while terminated.dim() < rewards.dim():
        terminated, episode_end = terminated.unsqueeze(-1), episode_end.unsqueeze(-1)
    not_terminal = (~terminated).to(rewards.dtype)
    carry = (~episode_end).to(rewards.dtype)
    deltas = rewards + gamma * next_values * not_terminal - values
    advantages = torch.zeros_like(rewards)
    running = torch.zeros_like(rewards[0])
    for t in range(rewards.shape[0] - 1, -1, -1):
        running = deltas[t] + gamma * gae_lambda * carry[t] * running
        advantages[t] = running
    return advantages, advantages + values
