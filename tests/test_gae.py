"""GAE against a plain-loop reference, with time-limit truncation and termination."""

import torch

from hetmarl.ppo.gae import gae


def reference_gae(rewards, values, next_values, terminated, episode_end, gamma, lam):
    """One scalar at a time, straight from the definitions."""
    T, E, A = rewards.shape
    adv = torch.zeros(T, E, A, dtype=torch.float64)
    for e in range(E):
        for a in range(A):
            running = 0.0
            for t in reversed(range(T)):
                bootstrap = 0.0 if terminated[t, e] else next_values[t, e, a].item()
                delta = rewards[t, e, a].item() + gamma * bootstrap - values[t, e, a].item()
                if episode_end[t, e]:
                    running = 0.0
                running = delta + gamma * lam * running
                adv[t, e, a] = running
    return adv


def test_gae_matches_reference_with_truncation_and_termination():
    g = torch.Generator().manual_seed(0)
    T, E, A = 12, 3, 2
    rewards = torch.randn(T, E, A, generator=g, dtype=torch.float64)
    values = torch.randn(T, E, A, generator=g, dtype=torch.float64)
    final_values = torch.randn(T, E, A, generator=g, dtype=torch.float64)  # V(final obs) at truncations
    terminated = torch.zeros(T, E, dtype=torch.bool)
    truncated = torch.zeros(T, E, dtype=torch.bool)
    terminated[4, 0] = True  # env 0 terminates mid-rollout
    truncated[7, 1] = True  # env 1 hits a time limit mid-rollout
    truncated[-1] = ~terminated[-1]  # the rollout ends at a time limit for everybody
    episode_end = terminated | truncated
    next_values = torch.cat([values[1:], torch.zeros(1, E, A, dtype=torch.float64)])
    next_values[truncated] = final_values[truncated]

    adv, ret = gae(rewards, values, next_values, terminated, episode_end, 0.99, 0.9)
    expected = reference_gae(rewards, values, next_values, terminated, episode_end, 0.99, 0.9)
    torch.testing.assert_close(adv, expected)
    torch.testing.assert_close(ret, expected + values)


def test_termination_ignores_next_value_but_truncation_uses_it():
    rewards = torch.ones(1, 2, 1)
    values = torch.zeros(1, 2, 1)
    next_values = torch.full((1, 2, 1), 10.0)
    terminated = torch.tensor([[True, False]])
    episode_end = torch.tensor([[True, True]])
    adv, _ = gae(rewards, values, next_values, terminated, episode_end, 0.5, 1.0)
    assert adv[0, 0, 0] == 1.0  # terminal: no bootstrap
    assert adv[0, 1, 0] == 1.0 + 0.5 * 10.0  # truncated: bootstrap from V(final obs)


def test_agents_use_their_own_reward_and_value():
    rewards = torch.tensor([[[1.0, 0.0]]]).repeat(3, 1, 1)
    values = torch.zeros(3, 1, 2)
    end = torch.tensor([[False], [False], [True]])
    adv, _ = gae(rewards, values, values.clone(), torch.zeros_like(end), end, 1.0, 1.0)
    assert torch.allclose(adv[:, 0, 0], torch.tensor([3.0, 2.0, 1.0]))
    assert torch.all(adv[:, 0, 1] == 0)
