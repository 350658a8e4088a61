"""The PPO loss's optional terms do what their config says."""

import dataclasses

import pytest
import torch

from hetmarl.config import PPOConfig
from hetmarl.ppo.update import Batch, ppo_loss


class Saturated(torch.nn.Module):
    """A policy whose pre-squash mean is one parameter, far into tanh's flat region."""

    def __init__(self):
        super().__init__()
        self.pre = torch.nn.Parameter(torch.tensor(4.0))

    def forward(self, obs):
        mean = torch.tanh(self.pre).expand(*obs.shape[:-1], 1)
        return mean, torch.zeros_like(mean), torch.zeros(obs.shape[:-1])


def batch(n=16):
    obs = torch.zeros(n, 2, 3)
    zeros = torch.zeros(n, 2, 1)
    return Batch(obs, zeros, torch.zeros(n, 2), zeros + torch.tanh(torch.tensor(4.0)), zeros, torch.zeros(n, 2), torch.zeros(n, 2))


def test_mean_penalty_pulls_a_saturated_mean_back_with_a_gradient_that_does_not_vanish():
    model = Saturated()
    off, _ = ppo_loss(model, batch(), PPOConfig(), kl_coeff=0.0)
    on, _ = ppo_loss(model, batch(), dataclasses.replace(PPOConfig(), mean_penalty=0.01), kl_coeff=0.0)
    (grad_off,) = torch.autograd.grad(off, model.pre)
    (grad_on,) = torch.autograd.grad(on, model.pre)
    assert on > off
    # d/dpre of 0.01 * pre^2 is 0.08 at pre = 4, although tanh'(4) is only 0.0013.
    torch.testing.assert_close(grad_on - grad_off, torch.tensor(0.08), rtol=1e-3, atol=1e-5)


def test_on_a_tanh_normal_policy_the_mean_penalty_is_on_the_mean_itself():
    model = Saturated()
    model.mean_is_squashed = False  # its mean is then tanh(4) as a pre-squash value
    off, _ = ppo_loss(model, batch(), PPOConfig(), kl_coeff=0.0)
    on, _ = ppo_loss(model, batch(), dataclasses.replace(PPOConfig(), mean_penalty=0.01), kl_coeff=0.0)
    pre = torch.tanh(torch.tensor(4.0))
    torch.testing.assert_close(on - off, 0.01 * pre**2, rtol=1e-4, atol=1e-6)


def test_with_value_norm_the_value_loss_is_the_same_on_any_reward_scale():
    from hetmarl.config import ModelConfig
    from hetmarl.models import ActorCritic

    def value_loss(value_norm: bool, scale: float) -> float:
        torch.manual_seed(0)
        cfg = dataclasses.replace(ModelConfig(name="gppo", hidden=16), value_norm=value_norm)
        model = ActorCritic(cfg, 2, 3, 1, slice(0, 2), slice(0, 2), None)
        returns = scale * torch.randn(16, 2, generator=torch.Generator().manual_seed(1))
        model.fit_value_scale(returns)
        b = dataclasses.replace(batch(), returns=returns)
        return ppo_loss(model, b, PPOConfig(), kl_coeff=0.0)[1]["value_loss"].item()

    assert value_loss(True, 1000.0) == pytest.approx(value_loss(True, 1.0), rel=1e-4)
    assert value_loss(False, 1000.0) > 1e5 * value_loss(False, 1.0)  # raw returns: the loss grows as scale²
