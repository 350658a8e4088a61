"""SND (System Neural Diversity) and the behavioural-typing diagnosis: the W2 arithmetic, the team
of copies, SND 0 for every shared model, training's ``hetero/snd`` and the two commands."""

import json
import math

import pytest
import torch
from torch.func import functional_call

from conftest import tiny_config
from hetmarl.analysis.snd import copies_policy, measure_snd, pairwise_distances, snd, team_observations, w2_diag_gaussian
from hetmarl.analysis.typing_diagnosis import RoleSwap, apparent_heterogeneity, diagnose_typing, role_flips
from hetmarl.cli import main
from hetmarl.envs import TeamEnv
from hetmarl.errors import HetmarlError
from hetmarl.evaluate import load_run
from hetmarl.logger import read_metrics
from hetmarl.models import build_model
from hetmarl.models.diversity import per_agent_parameters
from hetmarl.ppo import collect
from hetmarl.training import train

SHORT = ["env.max_steps=50"]  # 16 envs x 50 steps per tiny batch: quick episodes for every measure
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


# --------------------------------------------------------------------------- W2
def test_w2_of_hand_computed_cases():
    zero, one = torch.zeros(2), torch.ones(2)
    assert float(w2_diag_gaussian(zero, one, torch.tensor([3.0, 4.0]), one)) == pytest.approx(5.0)  # means only
    assert float(w2_diag_gaussian(zero[:1], one[:1], zero[:1], torch.tensor([3.0]))) == pytest.approx(2.0)  # std's only
    # both count: sqrt(1 + 4 + (1 - 3)^2 + 0)
    w2 = w2_diag_gaussian(zero, torch.tensor([1.0, 2.0]), torch.tensor([1.0, 2.0]), torch.tensor([3.0, 2.0]))
    assert float(w2) == pytest.approx(3.0)
    assert float(w2_diag_gaussian(one, one, one, one)) == 0.0
    assert w2_diag_gaussian(torch.zeros(5, 1, 3), torch.ones(5, 1, 3), torch.zeros(4, 3), torch.ones(4, 3)).shape == (5, 4)


def test_w2_matches_the_distance_of_quantile_functions():
    """1-D W2^2 is the L2 distance of the quantile functions; a diagonal Gaussian sums it over dims."""
    gen = torch.Generator().manual_seed(0)
    mean_a, mean_b = torch.randn(3, generator=gen, dtype=torch.float64), torch.randn(3, generator=gen, dtype=torch.float64)
    std_a, std_b = torch.rand(3, generator=gen, dtype=torch.float64) + 0.1, torch.rand(3, generator=gen, dtype=torch.float64) + 0.1
    p = (torch.arange(200_000, dtype=torch.float64) + 0.5) / 200_000  # a fine grid of probabilities
    z = torch.special.ndtri(p)
    quantile_a, quantile_b = mean_a[:, None] + std_a[:, None] * z, mean_b[:, None] + std_b[:, None] * z
    numerical = (quantile_a - quantile_b).square().mean(-1).sum().sqrt()
    assert float(w2_diag_gaussian(mean_a, std_a, mean_b, std_b)) == pytest.approx(float(numerical), rel=1e-3)


# --------------------------------------------------------------------------- the team of copies
def _model(name, scenario="het_mass", extra=()):
    cfg = tiny_config(scenario, name, extra)
    env = TeamEnv(cfg.env, num_envs=2, seed=0)
    torch.manual_seed(0)
    return build_model(cfg.model, env).eval(), env


def _real_obs(model, env, steps=10):
    env.seed(1)
    return collect(env, model, steps, torch.Generator().manual_seed(1))[0].obs  # [T, E, A, obs_dim]


@pytest.mark.parametrize(
    ("name", "scenario"), [("gppo", "het_mass"), ("ippo", "het_mass"), ("mappo", "het_mass"), ("gppo-index", "give_way")]
)
def test_snd_is_exactly_zero_for_every_shared_model(name, scenario):
    model, env = _model(name, scenario)
    obs = _real_obs(model, env)
    assert per_agent_parameters(model) == {}  # the mappo critic (one pseudo-agent) is not per agent
    assert snd(model, obs) == 0.0
    assert pairwise_distances(model, obs).abs().max() == 0.0
    mean, log_std, _ = model(obs)
    copy_mean, copy_std = copies_policy(model, 1, obs)
    assert torch.equal(copy_mean, mean) and torch.equal(copy_std, log_std.exp())


def test_a_fresh_hetgppo_is_diverse_symmetric_with_a_zero_diagonal():
    model, env = _model("hetgppo", "navigation", ["env.kwargs.n_agents=3"])
    obs = _real_obs(model, env)
    d = pairwise_distances(model, obs)
    assert d.shape == (3, 3)
    assert torch.equal(d, d.T) and torch.all(d.diagonal() == 0)
    assert torch.all(d[~torch.eye(3, dtype=torch.bool)] > 0)  # per-agent init: the agents differ from the start
    assert snd(model, obs) == pytest.approx(float(d[torch.triu_indices(3, 3, 1).unbind()].mean()))


def test_agents_with_identical_weights_are_at_distance_zero():
    model, env = _model("hetgppo", "navigation", ["env.kwargs.n_agents=3"])
    with torch.no_grad():
        for p in per_agent_parameters(model).values():
            p[1] = p[0]
    d = pairwise_distances(model, _real_obs(model, env))
    assert d[0, 1] == 0.0 and d[1, 0] == 0.0
    assert d[0, 2] > 0 and d[1, 2] == d[0, 2]


def test_copies_run_agent_i_in_every_slot_messages_included():
    """The gather equals a model whose every agent was given agent 1's weights by hand."""
    model, env = _model("hetgppo")
    obs = _real_obs(model, env)
    by_hand, _ = _model("hetgppo")
    state = {k: v.clone() for k, v in model.state_dict().items()}
    for name in per_agent_parameters(model):
        state[name][:] = state[name][1]
    by_hand.load_state_dict(state)
    mean, log_std, _ = by_hand(obs)
    copy_mean, copy_std = copies_policy(model, 1, obs)
    torch.testing.assert_close(copy_mean, mean)
    torch.testing.assert_close(copy_std, log_std.exp())
    with pytest.raises(ValueError):
        copies_policy(model, 2, obs)


def test_the_copies_measure_dico_at_its_target():
    """DiCo scales its per-agent deviations to a target SND; the gather sees exactly that."""
    model, env = _model("dico", extra=["model.snd_target=0.5"])
    obs = _real_obs(model, env)
    model.track_diversity(obs)
    assert snd(model, obs) == pytest.approx(0.5, rel=1e-4)


def test_a_shared_model_can_look_heterogeneous_with_snd_zero():
    model, env = _model("gppo-index")
    obs = _real_obs(model, env)
    assert snd(model, obs) == 0.0
    assert apparent_heterogeneity(model, obs) > 0  # the index input makes the agents act differently


def test_role_swap_is_the_index_swap_for_gppo_index_and_nothing_for_gppo():
    model, env = _model("gppo-index", "give_way")
    obs = _real_obs(model, env, steps=3)
    swap = RoleSwap(model, [1, 0])
    swap.active = True
    swapped_index = functional_call(model, {"agent_index": model.agent_index[[1, 0]]}, (obs,))
    for got, want in zip(swap(obs), swapped_index):
        torch.testing.assert_close(got, want)
    swap.active = False
    assert torch.equal(swap(obs)[0], model(obs)[0])
    gppo, _ = _model("gppo", "give_way")
    swap = RoleSwap(gppo, [1, 0])
    swap.active = True
    torch.testing.assert_close(swap(obs)[0], gppo(obs)[0])  # permutation-equivariant: a shared team re-types


def test_no_role_flip_without_noise():
    model, env = _model("gppo")
    obs = _real_obs(model, env)
    assert not role_flips(model, obs, obs).any()
    assert role_flips(model, obs, obs.flip(-2)).shape == obs.shape[:-2]


# --------------------------------------------------------------------------- real runs
@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """Tiny real runs on short het_mass episodes: HetGPPO logging SND every 2 iterations, GPPO without."""
    root = tmp_path_factory.mktemp("hetero")
    out = {}
    for model, extra in (("hetgppo", ["train.snd_every=2"]), ("gppo", [])):
        cfg = tiny_config("het_mass", model, [*SHORT, *extra])
        out[model] = train(cfg, out=root / model, tensorboard=False).run_dir
    return out


def test_training_logs_snd_every_n_iterations(runs):
    rows = read_metrics(runs["hetgppo"] / "metrics.csv")
    assert [math.isnan(r["hetero/snd"]) for r in rows] == [True, False, True]
    assert rows[1]["hetero/snd"] > 0 and rows[1]["time/snd_s"] > 0
    assert "hetero/snd" not in read_metrics(runs["gppo"] / "metrics.csv")[0]  # off by default: no column


def test_snd_logging_leaves_training_unchanged(runs, tmp_path):
    cfg = tiny_config("het_mass", "hetgppo", SHORT)
    plain = train(cfg, out=tmp_path / "plain", tensorboard=False).run_dir
    with_snd, without = (read_metrics(d / "metrics.csv") for d in (runs["hetgppo"], plain))
    for a, b in zip(with_snd, without):
        assert {k: v for k, v in a.items() if k.startswith(("rollout/", "train/"))} == {
            k: v for k, v in b.items() if k.startswith(("rollout/", "train/"))
        }
    for (k, a), b in zip(load_run(runs["hetgppo"])[1]["model"].items(), load_run(plain)[1]["model"].values()):
        assert torch.equal(a, b), k


def test_snd_every_must_not_be_negative():
    with pytest.raises(HetmarlError, match="train.snd_every"):
        tiny_config(extra=["train.snd_every=-1"])


def test_measure_snd_of_runs(runs):
    het = measure_snd(runs["hetgppo"], episodes=2)
    assert het.value > 0 and het.observations == 2 * 50 and het.model == "hetgppo"
    assert het.matrix[0][1] == het.matrix[1][0] == het.value
    assert measure_snd(runs["gppo"], episodes=2).value == 0.0
    cfg, state, _ = load_run(runs["hetgppo"])
    assert team_observations(cfg, state, 3).shape == (3 * 50, 2, state["signature"]["obs_dim"])


def test_typing_diagnosis_of_runs(runs):
    for model in ("hetgppo", "gppo"):
        d = diagnose_typing(runs[model], episodes=2, levels=[0.0, 0.5], swap_step=20)
        assert len(d.returns) == len(d.swapped_returns) == 2
        assert d.flips is not None and d.flips[0] == 0.0
        assert d.observations == 2 * 50 and len(d.noisy_returns) == 2
        assert "| SND" in d.markdown()
    assert d.snd == 0.0 and d.returns == pytest.approx(d.swapped_returns)  # gppo re-types after a swap
    with pytest.raises(HetmarlError, match="swap-step"):
        diagnose_typing(runs["gppo"], episodes=1, swap_step=50)


def test_snd_and_typing_commands(runs, tmp_path, capsys):
    out = tmp_path / "snd.png"
    assert main(["snd", str(runs["hetgppo"]), "--episodes", "2", "--out", str(out), "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert {"run", "model", "scenario", "value", "matrix", "observations", "out"} <= set(result) and result["value"] > 0
    assert out.read_bytes().startswith(PNG_MAGIC)
    assert main(["snd", str(runs["gppo"]), "--episodes", "1", "--out", str(tmp_path / "s.svg")]) == 0
    assert "SND 0.0000" in capsys.readouterr().out

    out = tmp_path / "typing.png"
    assert main(["typing", str(runs["gppo"]), "--episodes", "1", "--levels", "0:0.5:2", "--out", str(out), "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert {"snd", "apparent", "returns", "swapped_returns", "success", "levels", "flips", "out"} <= set(result)
    assert result["levels"] == [0.0, 0.5] and result["flips"][0] == 0.0
    assert out.read_bytes().startswith(PNG_MAGIC)
    assert main(["typing", str(runs["gppo"]), "--out", str(tmp_path / "t.txt")]) == 2  # checked before any episode
