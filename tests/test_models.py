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


@pytest.mark.parametrize("groups", [1, A])
def test_agent_linear_counts_its_bias_per_row_or_by_a_number(groups):
    layer = AgentLinear(groups, A, 5, 4)
    with torch.no_grad():
        layer.bias.normal_()
    x, count = torch.randn(7, A, 5), torch.randint(0, 4, (7, A, 1)).float()
    product = torch.einsum("bai,aio->bao", x, layer.weight.expand(A, 5, 4))
    torch.testing.assert_close(layer.with_bias_times(x, count), product + count * layer.bias.expand(A, 1, 4).transpose(0, 1))
    torch.testing.assert_close(layer.with_bias_times(x, 3), product + 3 * layer.bias.expand(A, 1, 4).transpose(0, 1))


@pytest.mark.parametrize("comm_range", [None, 1.0])
def test_messages_stay_in_the_autocast_precision(comm_range):
    """Under bf16 autocast the GNN's output is bf16, as every product's is: a float32 term in the
    sum would promote the hidden state, and every layer after it, to float32."""
    from hetmarl.models.gnn import MessagePassing

    mp = MessagePassing(A, A, 16, 1, "relu", "sum", comm_range, edge_hidden=8)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        z = torch.randn(9, A, 16).bfloat16()
        assert mp(z, torch.randn(9, A, 2), torch.randn(9, A, 2)).dtype == torch.bfloat16


def test_shared_and_per_agent_models_cost_the_same_parameters_per_agent():
    shared, het = make("gppo"), make("hetgppo")
    n_shared = sum(p.numel() for p in shared.parameters())
    n_het = sum(p.numel() for p in het.parameters())
    assert n_het == A * n_shared


@pytest.mark.parametrize("groups", [1, A])
@pytest.mark.parametrize("comm_range", [None, 1.0])
@pytest.mark.parametrize("edge_layers", [0, 1, 2])
def test_linear_message_shortcut_equals_the_dense_pair_form(groups, comm_range, edge_layers):
    from hetmarl.models.gnn import MessagePassing, neighbourhood

    torch.manual_seed(0)
    mp = MessagePassing(groups, A, 16, 1, "tanh", "sum", comm_range, edge_layers=edge_layers, edge_hidden=8)
    with torch.no_grad():
        mp.phi[0].bias.normal_()
    z, pos, vel = torch.randn(9, A, 16), torch.randn(9, A, 2), torch.randn(9, A, 2)
    fast = mp(z, pos, vel)
    # The reference: every ordered pair (i, j), masked, with the message network applied per pair.
    senders = torch.arange(A).expand(A, A)
    mask = neighbourhood(pos, comm_range).float()
    dense = mp.dense_messages(z, mp.encode_edges(pos, vel, senders), mask, senders)
    torch.testing.assert_close(fast, mp.act(mp.psi(z) + dense))


def test_edge_features_are_relative_position_distance_and_relative_velocity():
    from hetmarl.models.gnn import EDGE_FEATURES, edge_features

    pos = torch.tensor([[0.0, 0.0], [3.0, 4.0]])
    vel = torch.tensor([[1.0, 0.0], [0.0, 2.0]])
    e = edge_features(pos, vel, torch.arange(2).expand(2, 2))
    assert e.shape == (2, 2, EDGE_FEATURES) == (2, 2, 5)
    torch.testing.assert_close(e[0, 1], torch.tensor([-3.0, -4.0, 5.0, 1.0, -2.0]))
    torch.testing.assert_close(e[1, 0], torch.tensor([3.0, 4.0, 5.0, -1.0, 2.0]))
    torch.testing.assert_close(e[1, 1], torch.zeros(5))


def test_messages_depend_on_the_distance_through_the_edge_encoder():
    # Two layouts with the same summed relative position but different distances: a linear
    # message of raw (p_i - p_j) cannot tell them apart; the distance feature and the edge
    # encoder can.
    from hetmarl.models.gnn import MessagePassing

    torch.manual_seed(0)
    mp = MessagePassing(1, 3, 8, 1, "tanh", "sum", None, edge_layers=1, edge_hidden=8)
    z = torch.zeros(1, 3, 8)
    vel = torch.zeros(1, 3, 2)
    near = torch.tensor([[[0.0, 0.0], [1.0, 0.0], [-1.0, 0.0]]])
    far = torch.tensor([[[0.0, 0.0], [4.0, 0.0], [-4.0, 0.0]]])
    assert not torch.allclose(mp(z, near, vel)[:, 0], mp(z, far, vel)[:, 0], atol=1e-4)


@pytest.mark.parametrize("name", ["gppo", "hetgppo"])
def test_a_position_copy_in_the_node_features_breaks_translation_invariance(name):
    # With env.pos_node_feature the environment appends the position to the observation; the
    # model strips only obs[pos_slice], so the copy reaches the encoder and translations matter.
    torch.manual_seed(0)
    cfg = ModelConfig(name=name, hidden=16)
    model = ActorCritic(cfg, A, OBS + 2, ACT, POS, VEL, None)
    with torch.no_grad():
        model.policy_head[-1].weight.normal_()
    obs = torch.randn(6, A, OBS + 2, generator=torch.Generator().manual_seed(1))
    obs[..., OBS:] = obs[..., POS]
    shifted = obs.clone()
    shifted[..., POS] += torch.tensor([3.0, -7.5])
    shifted[..., OBS:] += torch.tensor([3.0, -7.5])
    assert not torch.allclose(model(obs)[0], model(shifted)[0], atol=1e-4)


@pytest.mark.parametrize("name", list(MODELS))
def test_the_value_scale_changes_the_targets_units_and_keeps_every_value(name):
    model = make(name)
    obs = random_obs(32)
    before = model(obs)[2]
    returns = 500 + 300 * torch.randn(1000, A, generator=torch.Generator().manual_seed(2))
    model.fit_value_scale(returns)
    torch.testing.assert_close(model(obs)[2], before, rtol=0, atol=1e-3)  # PopArt: outputs preserved
    assert float(model.value_unit) == pytest.approx(returns.std().item(), rel=1e-5)
    assert float(model.value_scale.mean) == pytest.approx(returns.mean().item(), rel=1e-5)
    model.fit_value_scale(returns / 100)  # the units move again; still no value changes
    torch.testing.assert_close(model(obs)[2], before, rtol=0, atol=1e-3)
    assert float(model.value_unit) == pytest.approx(returns.std().item() / 100, rel=1e-5)


def test_without_value_norm_the_model_keeps_no_value_scale():
    model = make("gppo", value_norm=False)
    assert model.value_scale is None and model.value_unit == 1.0
    assert not any("value_scale" in key for key in model.state_dict())  # older checkpoints load
    before = model(random_obs(4))[2]
    model.fit_value_scale(torch.full((10, A), 1000.0))
    torch.testing.assert_close(model(random_obs(4))[2], before)


@pytest.mark.parametrize("name", [n for n in MODELS if not MODELS[n].central_critic])
def test_a_separate_critic_shares_no_parameter_with_the_policy(name):
    model = make(name, critic="separate")
    obs = random_obs(16)
    mean, log_std, value = model(obs)
    critic = {id(p) for p in model.critic_parameters()}
    policy = [p for p in model.parameters() if id(p) not in critic]
    value_grads = torch.autograd.grad(value.sum(), policy, allow_unused=True)
    assert all(g is None or not g.any() for g in value_grads)  # the value loss never moves the policy
    action_grads = torch.autograd.grad((mean.sum() + log_std.sum()), list(model.critic_parameters()), allow_unused=True)
    assert all(g is None or not g.any() for g in action_grads)


@pytest.mark.parametrize("name", ["gppo", "hetgppo"])
def test_a_shared_critic_reads_the_policys_gnn(name):
    model = make(name, critic="shared")
    assert model.critic_parameters() == []
    grad = torch.autograd.grad(model(random_obs(16))[2].sum(), list(model.gnn.parameters()))
    assert any(g.abs().sum() > 0 for g in grad)
    # Half the parameters of a separate critic's model: the policy's encoder and GNN are not repeated.
    n_shared = sum(p.numel() for p in model.parameters())
    n_separate = sum(p.numel() for p in make(name, critic="separate").parameters())
    n_body = sum(p.numel() for m in (model.encoder, model.gnn) for p in m.parameters())
    assert n_separate == n_shared + n_body
