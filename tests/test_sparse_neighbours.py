"""The sparse neighbour form (``model.neighbours=sparse``): each receiver's K nearest agents in
range, ``[..., A, K]`` pair tensors, the dense result whenever every neighbour fits in K; and
navigation, the scenario for big teams."""

import dataclasses
import math

import pytest
import torch

from hetmarl.cli import main
from hetmarl.config import ModelConfig
from hetmarl.envs import TeamEnv
from hetmarl.errors import HetmarlError
from hetmarl.models import ActorCritic
from hetmarl.models.gnn import MessagePassing, neighbour_form, neighbourhood
from hetmarl.presets import resolve_config

A, OBS, ACT, K, RANGE = 12, 8, 2, 4, 1.0
POS, VEL = slice(0, 2), slice(2, 4)


def spread_obs(lead=6, seed=1):
    """Observations of A agents spread over a 7 m square: some in range of each other, none with more than K."""
    g = torch.Generator().manual_seed(seed)
    obs = torch.randn(lead, A, OBS, generator=g)
    obs[..., POS] = torch.rand(lead, A, 2, generator=g) * 7.0
    counts = neighbourhood(obs[..., POS], RANGE).sum(-1)
    assert 0 < counts.max() <= K and counts.sum() > lead * A / 2, counts  # the property needs both
    return obs


def model_pair(name, **kw):
    """The same weights in the dense and the sparse form."""
    cfg = dataclasses.replace(ModelConfig(name=name, hidden=16, edge_hidden=8, max_neighbours=K), **kw)
    models = []
    for form in ("dense", "sparse"):
        torch.manual_seed(0)
        model = ActorCritic(dataclasses.replace(cfg, neighbours=form), A, OBS, ACT, POS, VEL, RANGE)
        with torch.no_grad():  # break the near-zero inits so that every layer's output matters
            for p in model.parameters():
                p.normal_(0.0, 0.3)
        models.append(model)
    models[1].load_state_dict(models[0].state_dict())
    return models


@pytest.mark.parametrize("name", ["gppo", "hetgppo"])
@pytest.mark.parametrize("aggregation", ["sum", "mean"])
@pytest.mark.parametrize("message_layers", [1, 2])
def test_sparse_form_equals_the_dense_one_when_every_neighbour_fits_in_k(name, aggregation, message_layers):
    dense, sparse = model_pair(name, aggregation=aggregation, message_layers=message_layers)
    assert sparse.gnn.sparse and not dense.gnn.sparse and sparse.gnn.max_neighbours == K < A - 1
    obs = spread_obs()
    for a, b in zip(dense(obs), sparse(obs)):
        torch.testing.assert_close(a, b)
    # And the gradients the update follows.
    for model in (dense, sparse):
        mean, _, value = model(obs)
        (mean.square().sum() + value.sum()).backward()
    for (key, p), q in zip(dense.named_parameters(), sparse.parameters()):
        torch.testing.assert_close(p.grad, q.grad, msg=key)


def test_sparse_pair_tensors_are_a_by_k_not_a_by_a():
    _, sparse = model_pair("hetgppo", message_layers=2)
    shapes = []
    sparse.gnn.edge_encoder.register_forward_hook(lambda m, inputs, out: shapes.append(inputs[0].shape))
    sparse.gnn.phi.register_forward_hook(lambda m, inputs, out: shapes.append(inputs[0].shape))
    sparse(spread_obs(lead=3))
    # receiver_first hands each per-receiver layer [..., K, A, F]: K candidate senders, not A.
    assert [s[:3] for s in shapes] == [(3, K, A), (3, K, A)]


def test_sparse_form_keeps_each_receivers_k_nearest_when_more_are_in_range():
    torch.manual_seed(0)
    dense = MessagePassing(1, 6, 8, 2, "tanh", "sum", 2.0, edge_hidden=8)
    sparse = MessagePassing(1, 6, 8, 2, "tanh", "sum", 2.0, edge_hidden=8, neighbours="sparse", max_neighbours=2)
    sparse.load_state_dict(dense.state_dict())
    z, vel = torch.randn(1, 6, 8), torch.randn(1, 6, 2)
    # Receiver 0 has all five others in range, at 0.3, 0.6, 1.0, 1.4 and 1.8 m.
    crowd = torch.tensor([[[0.0, 0.0], [0.3, 0.0], [0.0, -0.6], [-1.0, 0.0], [0.0, 1.4], [1.8, 0.0]]])
    nearest_only = crowd.clone()
    nearest_only[0, 3:] *= 10.0  # the three farthest moved out of range: only the two nearest remain
    torch.testing.assert_close(sparse(z, crowd, vel)[:, 0], dense(z, nearest_only, vel)[:, 0])
    assert not torch.allclose(sparse(z, crowd, vel)[:, 0], dense(z, crowd, vel)[:, 0], atol=1e-4)


@pytest.mark.parametrize("name, aggregation, message_layers", [("gppo", "sum", 1), ("hetgppo", "mean", 2)])
def test_a_robots_cut_of_a_sparse_model_acts_as_the_team_given_its_k_nearest_in_range(name, aggregation, message_layers):
    from hetmarl.deploy.robot import RobotMessage, RobotPolicy

    _, sparse = model_pair(name, aggregation=aggregation, message_layers=message_layers)
    obs = spread_obs(lead=1, seed=3)[0]
    obs[:, POS] *= 0.4  # crowd them: some receivers have more than K agents in range
    assert neighbourhood(obs[:, POS], RANGE).sum(-1).max() > K
    team = torch.tanh(sparse(obs)[0])  # the team's mean actions as executed (tanh_normal)
    messages = torch.stack([RobotMessage(sparse, i)(obs[i]) for i in range(A)])
    for i in range(A):
        dist = (obs[:, POS] - obs[i, POS]).norm(dim=-1)
        dist[i] = math.inf
        nearest = [int(j) for j in dist.argsort()[:K] if dist[j] <= RANGE]
        robot = RobotPolicy(sparse, i, torch.ones(ACT), ACT)
        torch.testing.assert_close(robot(messages[i], messages[nearest]), team[i])


@pytest.mark.parametrize("name", ["gppo", "hetgppo"])
def test_sparse_form_is_translation_invariant(name):
    _, sparse = model_pair(name)
    obs = spread_obs()
    shifted = obs.clone()
    shifted[..., POS] += torch.tensor([3.0, -7.5])
    for before, after in zip(sparse(obs), sparse(shifted)):
        torch.testing.assert_close(before, after)


def test_auto_is_sparse_only_for_big_teams_with_a_range_and_more_agents_than_k():
    assert neighbour_form("auto", 16, 0.5, 8) == neighbour_form("auto", 64, 0.5, 8) == "sparse"
    assert neighbour_form("auto", 4, 0.5, 8) == neighbour_form("auto", 12, 0.5, 8) == "dense"  # the paper's teams, and small ones
    assert neighbour_form("auto", 64, None, 8) == "dense"  # no range: everyone hears everyone
    assert neighbour_form("auto", 64, 0.5, 63) == "dense"  # K holds the whole team anyway
    assert neighbour_form("sparse", 4, None, 8) == "sparse" and neighbour_form("dense", 64, 0.5, 8) == "dense"


@pytest.mark.parametrize(
    "override, words",
    [("model.neighbours=knn", ["model.neighbours", "'knn'", "sparse"]), ("model.max_neighbours=0", ["model.max_neighbours", ">= 1"])],
)
def test_bad_neighbour_settings_are_named(override, words):
    with pytest.raises(HetmarlError) as err:
        resolve_config("navigation", overrides=[override])
    assert "\n" not in str(err.value) and all(w in str(err.value) for w in words)


def test_navigation_spawn_square_grows_with_the_team_so_32_agents_can_be_placed():
    for n, half in ((4, 1.0), (8, math.sqrt(2)), (32, math.sqrt(8))):
        env = TeamEnv(resolve_config("navigation", overrides=[f"env.kwargs.n_agents={n}"]).env, num_envs=1)
        pos = env.positions(env.reset())
        assert env.n_agents == n and env.scenario_param("world_spawning_x") == pytest.approx(half)
        assert pos.abs().max() <= half


def test_navigation_at_8_agents_with_a_range_trains_one_iteration(tmp_path, capsys):
    out = tmp_path / "run"
    sets = ["env.kwargs.n_agents=8", "env.comm_range=0.5", "model.neighbours=sparse", "model.max_neighbours=4", "env.max_steps=20"]
    sets += ["ppo.batch_size=40", "ppo.minibatch_size=20", "ppo.epochs=1", "train.iterations=1", "train.update_threads=1"]
    code = main(["train", "navigation", "--out", str(out), "--no-progress", *[a for kv in sets for a in ("--set", kv)]])
    stdout = capsys.readouterr().out
    assert code == 0 and "iterations 1" in stdout and "  success " in stdout, stdout  # navigation now has a success signal
    assert "neighbours: sparse" in (out / "config.yaml").read_text()


def test_a_robot_of_a_sparse_model_hears_only_its_k_nearest_in_range():
    import numpy as np

    from hetmarl.deploy.runtime import neighbours

    positions = np.array([[0.0, 0.0], [0.3, 0.0], [0.0, 0.1], [0.5, 0.0], [0.2, 0.0], [3.0, 0.0]])
    assert neighbours(positions, 0, 1.0) == [1, 2, 3, 4]  # the dense form: everyone in range
    assert neighbours(positions, 0, 1.0, nearest=2) == [2, 4]  # the two nearest, in sender order
    assert neighbours(positions, 0, None, nearest=3) == [1, 2, 4]
    assert neighbours(positions, 5, 1.0, nearest=2) == []  # nobody in range
