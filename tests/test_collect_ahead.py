"""``train.collect_ahead``: the next batch is collected by workers while the update runs."""

import copy
import dataclasses

import pytest
import torch

from conftest import tiny_config
from hetmarl.checkpoint import CheckpointDir, load_checkpoint
from hetmarl.collection import iteration_seed, plan_shares, update_threads_for
from hetmarl.envs import TeamEnv
from hetmarl.errors import HetmarlError
from hetmarl.logger import read_metrics
from hetmarl.models import build_model
from hetmarl.ppo import collect, make_batch, proximal
from hetmarl.ppo import distributions as D
from hetmarl.ppo.rollout import collect_segment
from hetmarl.ppo.update import ppo_loss
from hetmarl.train import Trainer, TrainingInterrupted, train
from test_checkpoint import InterruptAt, comparable
from test_collection import KeepWorkers

AHEAD = ["train.collect_ahead=true"]
SAME_UPDATE = ["train.update_threads=1"]  # both runs sum gradients in the same order
HALF = ["ppo.rollout_steps=100"]  # het_mass episodes are 200 steps: segments of 2 iterations


def train_rows(tmp_path, name, extra, **kwargs):
    result = train(tiny_config(extra=[*SAME_UPDATE, *extra]), out=tmp_path / name, tensorboard=False, **kwargs)
    return result, read_metrics(result.run_dir / "metrics.csv")


def train_columns(row):
    return {k: v for k, v in row.items() if k.startswith("train/")}


def test_collecting_ahead_learns_its_first_batch_as_before_and_then_from_a_policy_one_update_older(tmp_path):
    _, before = train_rows(tmp_path, "before", ["train.iterations=2"])
    _, ahead = train_rows(tmp_path, "ahead", [*AHEAD, "train.iterations=2"])
    # Iteration 0: both collect with the initial policy, the worker as this process would.
    assert comparable(ahead)[0] == comparable(before)[0]
    # Iteration 1: collected during iteration 0's update, with the policy from before it.
    assert train_columns(ahead[1]) != train_columns(before[1])


@pytest.mark.parametrize(
    "extra",
    [[], HALF, [*HALF, "ppo.segment_episodes=2"]],  # the last: a resume inside a segment, its collections replayed
    ids=["whole-episodes", "segments", "segments-of-two-episodes"],
)
def test_a_run_collecting_ahead_resumes_exactly_and_leaves_no_process_behind(tmp_path, extra):
    cfg = [*AHEAD, *extra, "train.iterations=4", "train.checkpoint_every=10"]
    keep = KeepWorkers()
    full, rows = train_rows(tmp_path, "full", cfg, callbacks=[keep])
    assert len(keep.processes) == 1 and all(p.poll() is not None for p in keep.processes)
    with pytest.raises(TrainingInterrupted) as stop:  # while iteration 3's collection is in flight
        train(tiny_config(extra=[*SAME_UPDATE, *cfg]), out=tmp_path / "cut", tensorboard=False, callbacks=[InterruptAt(3)])
    assert stop.value.iteration == 3
    saved = load_checkpoint(CheckpointDir(tmp_path / "cut", 3).latest())
    assert saved["iteration"] == 3 and saved["collection_pending"]["seed"] == iteration_seed(0, 3)  # iteration 3's, in flight
    train(resume=tmp_path / "cut", tensorboard=False)
    assert comparable(rows) == comparable(read_metrics(tmp_path / "cut" / "metrics.csv"))
    end = [load_checkpoint(CheckpointDir(d, 3).latest())["model"] for d in (full.run_dir, tmp_path / "cut")]
    assert all(torch.equal(end[0][k], end[1][k]) for k in end[0])


def test_a_resume_that_drops_the_collection_in_flight_is_no_longer_the_same_run(tmp_path):
    """The exactness above rests on the checkpoint's record of the collection in flight: without
    it, iteration 3 collects with the policy after iteration 2's update, not the one before."""
    cfg = [*SAME_UPDATE, *AHEAD, "train.iterations=4", "train.checkpoint_every=1"]
    full = train(tiny_config(extra=cfg), out=tmp_path / "full", tensorboard=False)
    state = load_checkpoint(full.run_dir / "checkpoints" / "iter_000003.pt")
    expected = read_metrics(full.run_dir / "metrics.csv")[3]
    for drop, same in ((False, True), (True, False)):
        trainer = Trainer(tiny_config(extra=cfg))
        try:
            trainer.load_state_dict(state | ({"collection_pending": None} if drop else {}))
            got = trainer.run_iteration()
        finally:
            trainer.close()
        assert (got["train/policy_loss"] == expected["train/policy_loss"]) is same


def test_collecting_ahead_leaves_the_update_the_cores_the_workers_do_not_use():
    def threads(extra, cores):
        cfg = tiny_config(extra=extra)
        cfg.train.update_threads = None  # as a run's config has it before train() records it
        return update_threads_for(cfg, cores)

    assert threads(AHEAD, cores=2) == 1
    assert threads([*AHEAD, "train.collect_workers=2"], cores=2) == 1
    assert threads([*AHEAD, "train.collect_workers=2"], cores=8) == 6
    assert threads([], cores=2) == 2 and threads(["train.collect_workers=2"], cores=2) == 2
    assert update_threads_for(tiny_config(extra=[*AHEAD, "train.update_threads=2"]), cores=2) == 2


def test_collecting_ahead_needs_the_cpu_and_a_boolean():
    with pytest.raises(HetmarlError) as err:
        plan_shares(4, 1, torch.device("cuda"), ahead=True)
    assert "train.collect_ahead=true" in str(err.value) and "train.device=cpu" in str(err.value) and "\n" not in str(err.value)
    with pytest.raises(HetmarlError) as err:
        tiny_config(extra=["train.collect_ahead=3"])
    assert "train.collect_ahead must be true or false, got 3" in str(err.value)


def test_a_batch_of_an_older_policy_is_clipped_against_the_current_one_and_weighted_by_the_collectors():
    cfg = tiny_config(extra=["env.max_steps=50", "ppo.kl_coeff=0", "ppo.vf_coeff=0", "ppo.entropy_coeff=0"])
    env = TeamEnv(cfg.env, 4, seed=0)
    torch.manual_seed(0)
    old = build_model(cfg.model, env).eval()
    new = copy.deepcopy(old)
    with torch.no_grad():  # one update's worth of change
        for p in new.parameters():
            p.add_(0.05 * torch.randn_like(p))
    rollout, _ = collect(env, old, 50, torch.Generator().manual_seed(0))
    batch = make_batch(rollout, cfg.ppo)
    _, naive = ppo_loss(new, batch, cfg.ppo, 0.0)
    fixed = proximal(rollout, new, cfg.ppo)
    loss, stats = ppo_loss(new, fixed, cfg.ppo, 0.0)
    # Against the collector, the update would start with part of its clip used up; against the
    # current policy nothing is clipped yet and the KL is zero.
    assert naive["clip_frac"] > 0.05 and stats["clip_frac"] == 0 and stats["kl"] < 1e-6
    mean, log_std, _ = new(batch.obs)
    torch.testing.assert_close(fixed.weights, torch.exp(D.log_prob(batch.actions, mean, log_std) - batch.log_probs))
    # Its gradient is the importance-sampled policy gradient for the collected data, unclipped.
    reference = -(torch.exp(D.log_prob(batch.actions, mean, log_std) - batch.log_probs) * fixed.advantages).mean()
    got = torch.autograd.grad(loss, list(new.parameters()), allow_unused=True)
    want = torch.autograd.grad(reference, list(new.parameters()), allow_unused=True)
    for g, w in zip(got, want):
        if w is not None:
            torch.testing.assert_close(g, w, rtol=1e-4, atol=1e-6)


def test_a_batch_collected_ahead_is_valued_by_the_current_critic_and_equals_the_on_policy_batch_without_a_lag():
    cfg = tiny_config(extra=["env.max_steps=50"])
    env = TeamEnv(cfg.env, 4, seed=0)
    torch.manual_seed(0)
    old = build_model(cfg.model, env).eval()
    rollout, _ = collect_segment(env, old, 25, torch.Generator().manual_seed(0), time_limit=50, continues=True)[:2]
    # The rollout keeps where its episodes stand after the cut: the collector's bootstrap value is of it.
    torch.testing.assert_close(old(rollout.bootstrap_obs[0])[2], rollout.next_values[-1])
    on_policy = make_batch(rollout, cfg.ppo)
    same = proximal(rollout, old, cfg.ppo)  # no update in between: nothing to correct
    for name in ("advantages", "returns", "log_probs", "means", "log_stds"):
        torch.testing.assert_close(getattr(same, name), getattr(on_policy, name), rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(same.weights, torch.ones_like(same.weights), rtol=1e-5, atol=1e-5)
    new = copy.deepcopy(old)
    with torch.no_grad():  # a critic one update newer gives other advantages, from its own values
        for p in new.parameters():
            p.add_(0.05 * torch.randn_like(p))
    revalued = proximal(rollout, new, cfg.ppo)
    values = new(torch.cat([rollout.obs, rollout.bootstrap_obs]).flatten(0, 1))[2].unflatten(0, (26, 4))
    want = make_batch(dataclasses.replace(rollout, values=values[:-1], next_values=values[1:]), cfg.ppo)
    torch.testing.assert_close(revalued.advantages, want.advantages)
    torch.testing.assert_close(revalued.returns, want.returns)
    assert not torch.allclose(revalued.returns, on_policy.returns, atol=1e-3)
