"""Model properties the paper relies on: shapes, translation invariance, permutation
equivariance (gppo) and its absence (hetgppo), and gradients that flow only through messages."""

import dataclasses

import pytest
import torch

from hetmarl.config import ModelConfig
from hetmarl.models import MODELS, ActorCritic, AgentLinear

A, OBS, ACT = 3, 8, 2
POS, VEL = slice(0, 2), slice(2, 4)


def make(name, comm_range=None, **kw):
    torch.manual_seed(0)
    cfg = dataclasses.replace(ModelConfig(name=name, hidden=16), **kw)
    model = ActorCritic(cfg, A, OBS, ACT, POS, VEL, comm_range)
    # Break the near-zero init of the policy head so outputs depend visibly on the inputs.
    with torch.no_grad():
        model.policy_head[-1].weight.normal_()
    return model


def random_obs(*lead):
    return torch.randn(*lead, A, OBS, generator=torch.Generator().manual_seed(1))


@pytest.mark.parametrize("name", list(MODELS))
def test_output_shapes(name):
    model = make(name)
    for lead in [(5,), (4, 5)]:
        mean, log_std, value = model(random_obs(*lead))
        assert mean.shape == (*lead, A, ACT)
        assert log_std.shape == (*lead, A, ACT)
        assert value.shape == (*lead, A)


@pytest.mark.parametrize("name", [n for n in MODELS if not MODELS[n].central_critic])
def test_translation_invariance(name):
    model = make(name)
    obs = random_obs(6)
    shifted = obs.clone()
    shifted[..., POS] += torch.tensor([3.0, -7.5])  # move the whole team
    for before, after in zip(model(obs), model(shifted)):
        torch.testing.assert_close(before, after)


def test_mappo_critic_sees_absolute_positions():
    # The central critic reads whole observations: it is deliberately not translation invariant.
    model = make("mappo")
    obs = random_obs(6)
    shifted = obs.clone()
    shifted[..., POS] += 3.0
    torch.testing.assert_close(model(obs)[0], model(shifted)[0])  # the actor still is
    assert not torch.allclose(model(obs)[2], model(shifted)[2])


def permute(x, perm):
    return x[..., perm, :] if x.dim() > 2 and x.shape[-2] == A else x[..., perm]


def test_gppo_is_permutation_equivariant():
    model = make("gppo")
    obs = random_obs(6)
    perm = torch.tensor([2, 0, 1])
    mean, log_std, value = model(obs)
    mean_p, log_std_p, value_p = model(obs[:, perm])
    torch.testing.assert_close(mean_p, mean[:, perm])
    torch.testing.assert_close(value_p, value[:, perm])


def test_hetgppo_is_not_permutation_equivariant():
    model = make("hetgppo")
    obs = random_obs(6)
    perm = torch.tensor([2, 0, 1])
    mean, _, value = model(obs)
    mean_p, _, value_p = model(obs[:, perm])
    assert not torch.allclose(mean_p, mean[:, perm], atol=1e-4)
    assert not torch.allclose(value_p, value[:, perm], atol=1e-4)


def encoder_grad_norms(model, obs, agent):
    """|d loss_agent / d encoder parameters of each agent|, for hetgppo's per-agent weights."""
    model.zero_grad()
    mean, _, value = model(obs)
    (mean[..., agent, :].sum() + value[..., agent].sum()).backward()
    first = model.encoder[0]
    return [float(first.weight.grad[j].abs().sum() + first.bias.grad[j].abs().sum()) for j in range(A)]


def test_gradients_flow_only_through_messages_in_range():
    model = make("hetgppo", comm_range=1.5)
    obs = random_obs(1)
    obs[0, :, POS] = torch.tensor([[0.0, 0.0], [1.0, 0.0], [5.0, 0.0]])  # 0-1 in range, 2 isolated
    g = encoder_grad_norms(model, obs, agent=0)
    assert g[0] > 0 and g[1] > 0  # own encoder, and the neighbour's through its message
    assert g[2] == 0  # out of range: no message, no gradient
    g2 = encoder_grad_norms(model, obs, agent=2)
    assert g2[2] > 0 and g2[0] == 0 and g2[1] == 0


def test_no_gradients_between_agents_with_zero_range():
    model = make("hetgppo", comm_range=0.0)
    obs = random_obs(4)
    for i in range(A):
        g = encoder_grad_norms(model, obs, agent=i)
        assert g[i] > 0
        assert all(g[j] == 0 for j in range(A) if j != i)


def test_unlimited_range_connects_everyone():
    model = make("hetgppo", comm_range=None)
    obs = random_obs(1)
    obs[0, :, POS] = torch.tensor([[0.0, 0.0], [100.0, 0.0], [-100.0, 50.0]])
    assert all(g > 0 for g in encoder_grad_norms(model, obs, agent=1))


def test_agent_linear_matches_a_loop_over_agents():
    layer = AgentLinear(A, A, 5, 4)
    with torch.no_grad():
        layer.bias.normal_()
    x = torch.randn(7, 2, A, 5)
    y = layer(x)
    for a in range(A):
        torch.testing.assert_close(y[..., a, :], x[..., a, :] @ layer.weight[a] + layer.bias[a, 0])


def test_shared_and_per_agent_models_cost_the_same_parameters_per_agent():
    shared, het = make("gppo"), make("hetgppo")
    n_shared = sum(p.numel() for p in shared.parameters())
    n_het = sum(p.numel() for p in het.parameters())
    assert n_het == A * n_shared


@pytest.mark.parametrize("groups", [1, A])
@pytest.mark.parametrize("comm_range", [None, 1.0])
def test_linear_message_shortcut_equals_the_dense_pair_form(groups, comm_range):
    from hetmarl.models.gnn import MessagePassing, neighbourhood

    torch.manual_seed(0)
    mp = MessagePassing(groups, A, 16, 1, "tanh", "sum", comm_range)
    with torch.no_grad():
        mp.phi[0].bias.normal_()
    z, pos, vel = torch.randn(9, A, 16), torch.randn(9, A, 2), torch.randn(9, A, 2)
    mask = neighbourhood(pos, comm_range).float()
    fast = mp.linear_messages(z, pos, vel, mask, mask.sum(-1, keepdim=True))
    torch.testing.assert_close(fast, mp.dense_messages(z, pos, vel, mask))
