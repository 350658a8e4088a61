"""SND on what reaches the world: ``--on world`` leaves out the action dimensions a scenario
discards (het_mass's y), ``--on executed`` compares the clamped actions the environment executes,
and DiCo holds its target on the SND that ``model.snd_on`` chooses. The clamped actions are those of
``model.distribution=squashed_mean``, which every model here uses; a tanh_normal policy refuses
``--on executed``."""

import dataclasses

import pytest
import torch

from conftest import tiny_config
from hetmarl.analysis.snd import SND_BASES, measure_snd, snd
from hetmarl.cli import main
from hetmarl.envs import TeamEnv
from hetmarl.errors import HetmarlError
from hetmarl.models import build_model
from hetmarl.models.diversity import w2_diag_gaussian, w2_executed
from hetmarl.training import train

SHORT = ["env.max_steps=50", "ppo.batch_size=200", "ppo.minibatch_size=200", "train.iterations=1", "ppo.epochs=1"]


def het_mass(model="hetgppo", extra=()):
    cfg = tiny_config("het_mass", model, ["model.distribution=squashed_mean", *extra])
    env = TeamEnv(cfg.env, num_envs=8, seed=0)
    return cfg, env


def test_het_mass_discards_its_y_action_so_only_x_reaches_the_world():
    cfg, env = het_mass()
    assert env.world_actions == [[True, False], [True, False]]
    before = env.reset()
    push = torch.zeros(8, env.n_agents, env.act_dim)
    push[..., 0] = 0.5
    env.seed(3), env.reset()
    a = env.step(push)[0]
    env.seed(3), env.reset()
    sideways = push.clone()
    sideways[..., 1] = torch.linspace(-1, 1, 8)[:, None]  # only y differs
    b = env.step(sideways)[0]
    assert torch.equal(a, b) and before.shape == a.shape


def two_agents_apart(env, cfg, x=(0.0, 0.0), y=(0.5, -0.5), log_std=-3.0):
    """A hetgppo team whose agents' means are constant: tanh^-1 of ``x`` and ``y`` per agent."""
    torch.manual_seed(0)
    model = build_model(cfg.model, env)
    last = model.policy_head[-1]
    with torch.no_grad():
        last.weight.zero_()
        for i in range(2):
            last.bias[i, 0, :2] = torch.atanh(torch.tensor([x[i], y[i]]))
            last.bias[i, 0, 2:] = log_std
    return model


def test_a_difference_in_a_discarded_action_is_snd_on_the_policy_but_not_in_the_world():
    cfg, env = het_mass()
    obs, world = env.reset(), torch.tensor(env.world_actions)
    model = two_agents_apart(env, cfg)
    assert snd(model, obs) == pytest.approx(1.0, rel=1e-5)  # the y means 0.5 and -0.5
    assert snd(model, obs, "world", world) == 0.0
    assert snd(model, obs, "executed", world) == 0.0


def test_executed_actions_are_clamped_gaussians_and_equal_the_gaussians_away_from_the_bounds():
    cfg, env = het_mass()
    obs, world = env.reset(), torch.tensor(env.world_actions)
    inside = two_agents_apart(env, cfg, x=(0.2, -0.2), y=(0.0, 0.0), log_std=-6.0)
    assert snd(inside, obs, "executed", world) == pytest.approx(snd(inside, obs, "world", world), rel=1e-4)
    wide = two_agents_apart(env, cfg, x=(0.9, 0.3), y=(0.0, 0.0), log_std=0.0)  # std 1: the clamp binds often
    gaussian, executed = snd(wide, obs, "world", world), snd(wide, obs, "executed", world)
    assert gaussian == pytest.approx(0.6, rel=1e-5) and 0.1 < executed < gaussian
    # W2 in one dimension is the mean squared gap of the quantiles: check it against a dense grid
    ma, sa, mb, sb = torch.tensor([[0.9]]), torch.tensor([[1.0]]), torch.tensor([[0.3]]), torch.tensor([[1.0]])
    u = (torch.arange(200_000, dtype=torch.float64) + 0.5) / 200_000
    z = torch.distributions.Normal(0.0, 1.0).icdf(u)
    dense = ((0.9 + z).clamp(-1, 1) - (0.3 + z).clamp(-1, 1)).square().mean().sqrt()
    assert float(w2_executed(ma, sa, mb, sb)) == pytest.approx(float(dense), rel=2e-3)
    assert float(w2_executed(ma * 0, sa, mb * 0 + 0.1, sb)) < float(w2_diag_gaussian(ma * 0, sa, mb * 0 + 0.1, sb))


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("bases") / "run"
    cfg = tiny_config("het_mass", "hetgppo", [*SHORT, "model.distribution=squashed_mean"])
    return train(cfg, out=out, tensorboard=False, progress=False).run_dir


def test_snd_says_what_it_is_taken_on(run, tmp_path, capsys):
    results = {on: measure_snd(run, episodes=1, on=on) for on in SND_BASES}
    assert [r.on for r in results.values()] == list(SND_BASES)
    assert results["policy"].dimensions == [[0, 1], [0, 1]] and results["world"].dimensions == [[0], [0]]
    assert results["world"].value < results["policy"].value  # y's share is gone
    assert main(["snd", str(run), "--episodes", "1", "--on", "executed", "--out", str(tmp_path / "snd.png")]) == 0
    out = capsys.readouterr().out
    assert "on the executed actions (clamped to [-1, 1]) over the dimensions that reach the world" in out
    assert "--on executed; action dimensions agent 0: 0; agent 1: 0" in out
    assert main(["snd", str(run), "--episodes", "1", "--on", "nowhere", "--out", str(tmp_path / "x.png")]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "nowhere" in err and "executed" in err


def dico(on: str, target=0.3):
    cfg, env = het_mass("dico", [f"model.snd_target={target}", f"model.snd_on={on}", "model.snd_tau=1.0"])
    torch.manual_seed(0)
    return build_model(cfg.model, env), env.reset(), torch.tensor(env.world_actions)


@pytest.mark.parametrize("on", ["world", "policy"])
def test_dico_holds_its_target_on_the_snd_it_is_told(on):
    model, obs, world = dico(on)
    model.track_diversity(obs)
    assert snd(model, obs, on, world) == pytest.approx(0.3, rel=1e-4)
    other = "policy" if on == "world" else "world"
    assert snd(model, obs, other, world) != pytest.approx(0.3, rel=1e-2)  # y counts in one and not in the other


def test_dico_on_executed_actions_settles_on_its_target():
    model, obs, world = dico("executed")
    for _ in range(30):  # tau 1: each measurement is the estimate; r <- r * target / SND_executed(r)
        model.track_diversity(obs)
    assert snd(model, obs, "executed", world) == pytest.approx(0.3, rel=1e-3)
    assert snd(model, obs, "world", world) > 0.3  # the clamp shrinks what the Gaussians' means would give


def test_an_unknown_basis_is_one_line_naming_it():
    with pytest.raises(HetmarlError, match="model.snd_on='nowhere'.*executed"):
        tiny_config("het_mass", "dico", ["model.snd_on=nowhere"])
    cfg = tiny_config("het_mass", "dico")
    assert dataclasses.asdict(cfg.model)["snd_on"] == "policy"  # the default is the authors' SND


def test_a_tanh_normal_policy_refuses_the_clamped_basis(tmp_path, capsys):
    with pytest.raises(HetmarlError, match="snd_on=executed.*squashed_mean"):
        tiny_config("het_mass", "dico", ["model.snd_on=executed"])
    run = train(tiny_config("het_mass", "hetgppo", SHORT), out=tmp_path / "run", tensorboard=False, progress=False).run_dir
    assert main(["snd", str(run), "--episodes", "1", "--on", "executed", "--out", str(tmp_path / "snd.png")]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "tanh_normal" in err and "--on policy" in err
