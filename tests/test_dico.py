"""DiCo: the team's SND is held at ``model.snd_target`` (issue 8 §4)."""

import math

import pytest
import torch

import hetmarl.training.collector as collector_module
from conftest import tiny_config
from hetmarl.analysis.snd import measure_snd, snd
from hetmarl.config import ModelConfig
from hetmarl.models import ActorCritic
from hetmarl.models.dico import diversity_scale
from hetmarl.rundir import RunDir
from hetmarl.sweeps import run_sweep
from hetmarl.training import Trainer

A, OBS, ACT = 3, 8, 2


def make(target: float, n_agents: int = A) -> ActorCritic:
    torch.manual_seed(0)
    return ActorCritic(ModelConfig(name="dico", hidden=16, snd_target=target), n_agents, OBS, ACT, slice(0, 2), slice(2, 4), None)


def observations(n=256, n_agents=A):
    return torch.randn(n, n_agents, OBS, generator=torch.Generator().manual_seed(1))


def test_the_scale_follows_the_target_and_its_special_cases():
    est = torch.tensor(0.5)
    assert float(diversity_scale(0.3, est, A)) == pytest.approx(0.6)
    assert float(diversity_scale(0.0, est, A)) == 0.0  # homogeneous
    assert float(diversity_scale(-1.0, est, A)) == 1.0  # unconstrained
    assert float(diversity_scale(0.3, est, 1)) == 1.0  # one agent
    assert float(diversity_scale(0.3, torch.tensor(math.nan), A)) == 1.0  # no estimate yet
    assert float(diversity_scale(0.3, torch.tensor(0.0), A)) == 1.0  # identical deviations


def test_a_current_estimate_puts_the_teams_snd_on_the_target():
    model, obs = make(0.3), observations()
    model.track_diversity(obs)  # the first measurement is taken as it is
    assert snd(model, obs) == pytest.approx(0.3, rel=1e-4)
    # sigma is shared and mu_h cancels: W2(pi_i, pi_j) = r |Delta_i - Delta_j|, so doubling the
    # deviations doubles the team's SND until the estimate catches up, at rate tau per step.
    with torch.no_grad():
        for p in model.deviations.head[-1].parameters():
            p.mul_(2)
    assert snd(model, obs) == pytest.approx(0.6, rel=1e-4)
    before = float(model.deviations.estimate)
    model.track_diversity(obs)
    assert float(model.deviations.estimate) == pytest.approx((1 - 0.01) * before + 0.01 * 2 * before, rel=1e-5)


def test_target_zero_is_a_homogeneous_team_and_negative_is_unconstrained():
    obs = observations()
    homogeneous = make(0.0)
    homogeneous.track_diversity(obs)
    assert snd(homogeneous, obs) == 0.0
    assert math.isnan(float(homogeneous.deviations.estimate))  # nothing to estimate
    free = make(-1.0)
    assert snd(free, obs) > 0  # r = 1: the deviations act as they are


def test_one_agent_and_the_estimate_in_the_state_dict():
    single = make(0.3, n_agents=1)
    obs = observations(n_agents=1)
    single.track_diversity(obs)
    assert single(obs)[0].shape == (256, 1, ACT)
    model = make(0.3)
    model.track_diversity(observations())
    state = model.state_dict()
    assert "deviations.estimate" in state and math.isfinite(float(state["deviations.estimate"]))
    fresh = make(0.3)
    fresh.load_state_dict(state)
    assert torch.equal(fresh.deviations.estimate, model.deviations.estimate)


def trained_team(monkeypatch, target: float, iterations: int = 4):
    """A dico team trained on het_mass, and the observations of its last training batch. 48
    gradient steps an iteration: tau = 0.1 lets the estimate keep up (0.01 needs hundreds)."""
    extra = [f"model.snd_target={target}", "model.snd_tau=0.1", "ppo.batch_size=1200", "ppo.minibatch_size=200", "ppo.epochs=8"]
    trainer = Trainer(tiny_config(model="dico", extra=extra))
    batches = []
    real_collect = collector_module.collect

    def recording(*args, **kwargs):
        rollout, episodes = real_collect(*args, **kwargs)
        batches.append(rollout.obs.flatten(0, 1))
        return rollout, episodes

    monkeypatch.setattr(collector_module, "collect", recording)
    for _ in range(iterations):
        trainer.run_iteration()
    return trainer.model, batches[-1]


def test_a_trained_team_holds_its_snd_target(monkeypatch):
    # Measured on the states it trained on last, after its networks changed by 192 gradient steps
    # (its raw deviations' SND grows several-fold meanwhile, so r must follow it).
    model, obs = trained_team(monkeypatch, 0.3)
    assert float(model.deviations.estimate) > 0.5  # the deviations did change
    assert snd(model, obs) == pytest.approx(0.3, rel=0.1)


def test_a_trained_team_with_target_zero_stays_homogeneous(monkeypatch):
    model, obs = trained_team(monkeypatch, 0.0, iterations=1)
    assert snd(model, obs) == 0.0


SWEEP = """
name: dico-targets
scenario: het_mass
preset: fast
set: {model.name: dico, ppo.batch_size: 400, ppo.minibatch_size: 200, ppo.epochs: 1, train.iterations: 1}
grid:
  model.snd_target: [0.0, 0.2]
"""


def test_a_sweep_over_snd_targets_trains_every_run(tmp_path):
    (tmp_path / "sweep.yaml").write_text(SWEEP)
    outcomes = run_sweep(tmp_path / "sweep.yaml", out_dir=tmp_path / "out", workers=1)
    assert [o.status for o in outcomes] == ["done", "done"], [o.error for o in outcomes]
    targets = [RunDir(o.run_dir).config.model.snd_target for o in outcomes]
    assert targets == [0.0, 0.2]
    homogeneous, diverse = (measure_snd(o.run_dir, episodes=2).value for o in outcomes)
    assert homogeneous == 0.0 and diverse > 0


def test_a_resumed_dico_run_replays_the_uninterrupted_one(tmp_path):
    # The estimate is model state, moved only by measurements that draw no random numbers.
    from hetmarl.checkpoint import CheckpointDir, load_checkpoint
    from hetmarl.logger import read_metrics
    from hetmarl.training import train
    from test_checkpoint import comparable

    extra = ["model.snd_target=0.3", "train.iterations=2"]
    full = train(tiny_config(model="dico", extra=extra), out=tmp_path / "full", tensorboard=False)
    part = train(tiny_config(model="dico", extra=[*extra, "train.iterations=1"]), out=tmp_path / "part", tensorboard=False)
    train(resume=part.run_dir, iterations=2, tensorboard=False)
    assert comparable(read_metrics(full.run_dir / "metrics.csv")) == comparable(read_metrics(part.run_dir / "metrics.csv"))
    a, b = (load_checkpoint(CheckpointDir(r.run_dir, 3).latest()) for r in (full, part))
    assert torch.equal(a["model"]["deviations.estimate"], b["model"]["deviations.estimate"])
    assert torch.equal(a["kl_coeff"], b["kl_coeff"]) and a["kl_coeff"].shape == (2,)
