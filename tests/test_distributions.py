"""The policy's distribution (``model.distribution``): a tanh_normal policy is a Gaussian over
pre-squash actions that the environment executes as their tanh; a squashed_mean one puts the tanh
on the mean, whose gradient then vanishes at the bound."""

import dataclasses

import pytest
import torch

from conftest import tiny_config
from hetmarl.config import ModelConfig
from hetmarl.envs import TeamEnv
from hetmarl.models import ActorCritic, build_model
from hetmarl.ppo import distributions as D
from hetmarl.ppo.rollout import collect

A, OBS, ACT = 2, 6, 2


def policy(distribution: str, pre_squash: float) -> ActorCritic:
    """A hetgppo policy whose Gaussian mean is constant: tanh(pre_squash) after the squash."""
    cfg = dataclasses.replace(ModelConfig(name="hetgppo", hidden=16), distribution=distribution)
    model = ActorCritic(cfg, A, OBS, ACT, slice(0, 2), slice(2, 4), None)
    last = model.policy_head[-1]
    with torch.no_grad():
        last.weight.zero_()
        last.bias[..., :ACT] = pre_squash
        last.bias[..., ACT:] = 0.0  # std 1
    return model


@pytest.mark.parametrize("distribution", ["tanh_normal", "squashed_mean"])
def test_both_forms_execute_the_tanh_of_the_head_as_their_deterministic_action(distribution):
    model = policy(distribution, 0.7)
    mean = model(torch.randn(5, A, OBS))[0]
    torch.testing.assert_close(D.executed(model, mean), torch.full_like(mean, float(torch.tanh(torch.tensor(0.7)))))


def test_at_a_saturated_mean_only_the_tanh_normal_keeps_its_gradient():
    obs, noise = torch.randn(64, A, OBS), torch.randn(64, A, ACT, generator=torch.Generator().manual_seed(0))
    grads = {}
    for distribution in ("tanh_normal", "squashed_mean"):
        model = policy(distribution, 4.0)  # far into tanh's flat region
        mean, log_std, _ = model(obs)
        action = (mean + log_std.exp() * noise).detach()  # a sample, as the rollout stores it
        D.log_prob(action, mean, log_std).sum().backward()
        grads[distribution] = model.policy_head[-1].bias.grad[..., :ACT].abs().sum()
    # tanh'(4) = 1.3e-3: the squashed mean passes on that fraction of the same sample's gradient.
    assert grads["squashed_mean"] < 0.01 * grads["tanh_normal"]
    assert grads["tanh_normal"] > 1.0


def test_a_tanh_normal_rollout_stores_the_pre_squash_sample_and_executes_its_tanh():
    cfg = tiny_config("het_mass", "hetgppo", ["env.max_steps=20"])
    env = TeamEnv(cfg.env, num_envs=4, seed=0)
    torch.manual_seed(0)
    model = build_model(cfg.model, env)
    executed = []
    step = env.step
    env.step = lambda action: executed.append(action) or step(action)  # records what reaches the world
    rollout, _ = collect(env, model, 20, torch.Generator().manual_seed(1))
    stored = rollout.actions
    assert stored.abs().max() > 1.0  # std 1 before the squash: samples beyond the range
    torch.testing.assert_close(torch.stack(executed), torch.tanh(stored))
    torch.testing.assert_close(rollout.log_probs, D.log_prob(stored, rollout.means, rollout.log_stds))
