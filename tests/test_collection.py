"""``train.collect_workers``: a batch collected by several processes, each simulating a share."""

import pytest
import torch

from conftest import tiny_config
from hetmarl.collection import Collector, plan_shares, share_seed, share_sizes
from hetmarl.collection_worker import collect_share
from hetmarl.curriculum import Callback
from hetmarl.envs import TeamEnv
from hetmarl.errors import HetmarlError
from hetmarl.logger import read_metrics
from hetmarl.models import build_model
from hetmarl.train import Trainer, TrainingInterrupted, train
from test_checkpoint import InterruptAt, comparable

TWO = ["train.collect_workers=2"]
HALF = ["ppo.rollout_steps=100"]  # het_mass episodes are 200 steps: segments of 2 iterations


def test_the_shares_split_the_environments_evenly_and_share_0_keeps_the_iteration_seed():
    assert share_sizes(7, 3) == [3, 2, 2] and share_sizes(4, 1) == [4]
    assert share_seed(123, 0) == 123
    seeds = {share_seed(s, w) for s in range(50) for w in range(1, 4)} | set(range(50))
    assert len(seeds) == 50 * 4  # no share repeats another share's or an iteration's seed


def test_collect_workers_must_fit_the_batch_and_the_device():
    with pytest.raises(HetmarlError) as err:
        plan_shares(4, 5, torch.device("cpu"))
    assert "train.collect_workers=5" in str(err.value) and "4 environments" in str(err.value)
    with pytest.raises(HetmarlError) as err:
        plan_shares(4, 2, torch.device("cuda"))
    assert "train.device=cpu" in str(err.value) and "\n" not in str(err.value)
    with pytest.raises(HetmarlError) as err:
        tiny_config(extra=["train.collect_workers=0"])
    assert "train.collect_workers" in str(err.value)


def local_share(cfg, model, share, seed, overrides=()):
    """What a worker should have collected for ``share``: the same env, seed and policy, here."""
    env = TeamEnv(cfg.env, 2, "cpu", seed=share_seed(cfg.train.seed, share))
    for name, value in overrides:
        env.set_scenario_param(name, value)
    env.seed(share_seed(seed, share))
    sampler = torch.Generator().manual_seed(share_seed(seed, share))
    rollout, _, _ = collect_share(env, model, sampler, None, 50, 50, False, 0)
    return rollout


def test_a_workers_share_is_what_this_process_collects_with_the_same_seed_policy_and_scenario():
    cfg = tiny_config(extra=[*TWO, "env.max_steps=50"])  # 4 environments: 2 here, 2 in a worker
    env = TeamEnv(cfg.env, 2, "cpu", seed=cfg.train.seed)
    torch.manual_seed(1)
    model = build_model(cfg.model, env).eval()
    collector = Collector(cfg, env, [2, 2])
    try:
        env.set_scenario_param("green_mass", 40.0)  # as a curriculum would: the worker must be told
        env.seed(9)
        rollout, episodes = collector.collect(model, 9, torch.Generator().manual_seed(9), 50, 50, False, 0)
    finally:
        collector.close()
    assert rollout.obs.shape[:2] == (50, 4) and len(episodes.returns) == 4
    here = local_share(cfg, model, 0, 9, [("green_mass", 40.0)])
    there = local_share(cfg, model, 1, 9, [("green_mass", 40.0)])
    for key in ("obs", "actions", "rewards", "values", "next_values"):
        torch.testing.assert_close(getattr(rollout, key)[:, :2], getattr(here, key), rtol=0, atol=0)
        torch.testing.assert_close(getattr(rollout, key)[:, 2:], getattr(there, key), rtol=0, atol=0)
    # The comparison can fail: without the scenario parameter the worker's share would differ.
    assert not torch.equal(rollout.obs[:, 2:], local_share(cfg, model, 1, 9).obs)


class KeepWorkers(Callback):
    """Keeps the run's collector and its worker processes, to look at after ``train()`` returned."""

    def on_iteration_start(self, trainer, iteration):
        self.collector, self.processes = trainer.collector, [w.process for w in trainer.collector._workers]


@pytest.mark.parametrize("extra, envs", [([], 4), (HALF, 8)], ids=["whole-episodes", "segments"])
def test_a_run_with_two_collection_workers_resumes_exactly_and_leaves_no_process_behind(tmp_path, extra, envs):
    cfg = [*TWO, *extra, "train.iterations=4", "train.checkpoint_every=10"]
    keep = KeepWorkers()
    full = train(tiny_config(extra=cfg), out=tmp_path / "full", tensorboard=False, callbacks=[keep])
    assert keep.collector.sizes == [envs // 2, envs // 2] and len(keep.processes) == 1
    assert all(p.poll() is not None for p in keep.processes)  # the worker has exited
    with pytest.raises(TrainingInterrupted) as stop:  # with segments, inside one: the resume replays it
        train(tiny_config(extra=cfg), out=tmp_path / "cut", tensorboard=False, callbacks=[InterruptAt(3)])
    assert stop.value.iteration == 3
    train(resume=tmp_path / "cut", tensorboard=False)
    rows = read_metrics(full.run_dir / "metrics.csv")
    assert comparable(rows) == comparable(read_metrics(tmp_path / "cut" / "metrics.csv"))
    assert rows[-1]["rollout/episodes"] == envs and rows[-1]["time/frames"] == 4 * 800  # every share's episodes


def test_a_worker_that_dies_is_one_error_line():
    trainer = Trainer(tiny_config(extra=TWO))
    try:
        trainer.collector._workers[0].process.kill()
        trainer.collector._workers[0].process.wait()  # dead before the job is sent, not after
        with pytest.raises(HetmarlError) as err:
            trainer.run_iteration()
    finally:
        trainer.close()
    message = str(err.value)
    assert "collection worker" in message and "ended unexpectedly (exit code -9)" in message and "\n" not in message


def test_more_collection_workers_than_environments_is_one_line_and_nothing_written(tmp_path, capsys):
    from hetmarl.cli import main

    out = tmp_path / "run"
    args = ["--set", "train.collect_workers=9", "--set", "ppo.batch_size=800"]  # het_mass: 4 environments
    code = main(["train", "het_mass", "--out", str(out), "--no-progress", *args])
    err = capsys.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert "train.collect_workers=9" in err and "4 environments" in err
    assert not out.exists()


def start_worker(parent: int):
    """A collection worker as ``Worker`` starts one, on a socket whose other end is this test's;
    ``parent`` is the trainer's pid it is told."""
    import os
    import socket
    import subprocess
    import sys
    from multiprocessing.connection import Connection

    ours, theirs = socket.socketpair()
    argv = [sys.executable, "-m", "hetmarl.collection_worker", str(theirs.fileno()), str(parent)]
    pipes = {"stdout": subprocess.PIPE, "stderr": subprocess.PIPE}
    proc = subprocess.Popen(argv, pass_fds=[theirs.fileno()], text=True, env=dict(os.environ), **pipes)
    theirs.close()
    return proc, Connection(ours.detach())


@pytest.mark.parametrize("when", ["before its setup", "while it builds its share"])
def test_a_worker_whose_trainer_is_gone_exits_quietly(when):
    import os

    from hetmarl.collection_worker import pack

    proc, conn = start_worker(os.getpid())
    if when == "while it builds its share":
        conn.send_bytes(pack({"config": tiny_config().to_dict(), "num_envs": 4, "seed": 0}))
    conn.close()  # the trainer's end goes as it goes when the trainer is killed
    try:
        out, err = proc.communicate(timeout=120)
    finally:
        proc.kill()
    assert (proc.returncode, out, err) == (0, "", "")


def test_a_worker_whose_parent_is_no_longer_its_trainer_exits_quietly_while_it_waits():
    proc, conn = start_worker(1)  # told of another trainer: its parent (this test) is already "not the trainer"
    try:
        out, err = proc.communicate(timeout=120)  # the socket stays open: only the watch can end it
    finally:
        proc.kill()
        conn.close()
    assert (proc.returncode, out, err) == (0, "", "")
