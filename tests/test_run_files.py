"""What a run leaves behind: file modes, checkpoints by wall-clock, restarts, and no process-wide state."""

import os
import signal
import stat

import pytest
import torch

from conftest import tiny_config
from hetmarl.checkpoint import CheckpointDir, atomic_write_text, current_umask, save_checkpoint
from hetmarl.curriculum import Callback
from hetmarl.errors import HetmarlError
from hetmarl.evaluate import evaluate
from hetmarl.logger import read_metrics
from hetmarl.rundir import ADDED_LATER
from hetmarl.threads import sigint_armed, sigint_deferred, torch_threads
from hetmarl.training import train
from test_checkpoint import comparable


def mode_of(path):
    return stat.S_IMODE(path.stat().st_mode)


@pytest.mark.parametrize("umask, mode", [(0o022, 0o644), (0o077, 0o600)])
def test_written_files_follow_the_umask(tmp_path, umask, mode):
    old = os.umask(umask)
    try:
        assert current_umask() == umask
        atomic_write_text(tmp_path / "report.md", "text")
        save_checkpoint(tmp_path / "c.pt", {"x": torch.ones(1)})
    finally:
        os.umask(old)
    assert mode_of(tmp_path / "report.md") == mode
    assert mode_of(tmp_path / "c.pt") == mode


def saved_iterations(run_dir):
    return [int(p.stem.split("_")[1]) for p in CheckpointDir(run_dir, 1).iteration_files()]


def test_checkpoints_by_elapsed_time_change_nothing_learned(tmp_path):
    # Keep every file, so the directory shows every save.
    by_time = tiny_config(extra=["train.checkpoint_every=1000", "train.checkpoint_seconds=1e-9", "train.keep_checkpoints=100"])
    by_count = tiny_config(extra=["train.checkpoint_every=2", "train.checkpoint_seconds=0", "train.keep_checkpoints=100"])
    a = train(by_time, out=tmp_path / "time", tensorboard=False)
    b = train(by_count, out=tmp_path / "count", tensorboard=False)
    assert saved_iterations(a.run_dir) == [1, 2, 3]
    assert saved_iterations(b.run_dir) == [2, 3]
    assert comparable(read_metrics(a.run_dir / "metrics.csv")) == comparable(read_metrics(b.run_dir / "metrics.csv"))


def test_checkpoint_seconds_must_be_a_non_negative_number():
    with pytest.raises(HetmarlError, match="train.checkpoint_seconds"):
        tiny_config(extra=["train.checkpoint_seconds=-1"])


class Killed(Exception):
    """Stands in for SIGKILL: nothing in train() saves on it."""


class KillAt(Callback):
    def __init__(self, iteration):
        self.iteration = iteration

    def on_iteration_start(self, trainer, iteration):
        if iteration == self.iteration:
            raise Killed


def test_run_killed_before_its_first_checkpoint_starts_again(tmp_path):
    extra = ["train.checkpoint_every=1000", "train.checkpoint_seconds=0"]
    fresh = train(tiny_config(extra=extra), out=tmp_path / "fresh", tensorboard=False)
    cut = tmp_path / "cut"
    with torch_threads(3), pytest.raises(Killed):
        try:
            train(tiny_config(extra=extra), out=cut, tensorboard=False, callbacks=[KillAt(2)])
        finally:
            assert torch.get_num_threads() == 3  # restored on the way out of a failure too
    assert saved_iterations(cut) == [] and len(read_metrics(cut / "metrics.csv")) == 2
    (cut / "tensorboard").mkdir()
    (cut / "tensorboard" / "events.out.tfevents.lost").write_text("stale")

    result = train(resume=cut, tensorboard=False)
    assert result.iterations == 3 and saved_iterations(cut) == [3]
    assert not (cut / "tensorboard").exists()  # the lost attempt's events would mix with the new ones
    assert comparable(read_metrics(cut / "metrics.csv")) == comparable(read_metrics(fresh.run_dir / "metrics.csv"))


@pytest.mark.parametrize("make", [lambda p: p, lambda p: p.mkdir() or p])
def test_resume_without_a_config_is_one_clear_error(tmp_path, make):
    run_dir = make(tmp_path / "not_a_run")
    with pytest.raises(HetmarlError, match="no config.yaml"):
        train(resume=run_dir, tensorboard=False)


def test_train_and_evaluate_leave_the_caller_state_alone(tmp_path):
    cfg = tiny_config(extra=["train.iterations=3"])
    before = cfg.to_dict()
    with torch_threads(3):
        result = train(cfg, out=tmp_path / "run", tensorboard=False, iterations=2)
        assert torch.get_num_threads() == 3
        evaluate(result.run_dir, episodes=4)
        assert torch.get_num_threads() == 3
    assert result.iterations == 2
    assert cfg.to_dict() == before  # iterations=2 went to the run's copy only


def test_torch_threads_restores_on_error():
    previous = torch.get_num_threads()
    with pytest.raises(RuntimeError), torch_threads(previous + 1):
        assert torch.get_num_threads() == previous + 1
        raise RuntimeError
    assert torch.get_num_threads() == previous


def ctrl_c_now() -> None:
    """Send this process a Ctrl-C and give its handler the bytecodes it runs between."""
    os.kill(os.getpid(), signal.SIGINT)
    for _ in range(1000):
        pass


def test_a_ctrl_c_inside_sigint_deferred_is_raised_when_the_block_has_ended():
    # Python's own handler, also where this test process inherited SIGINT ignored (started with &).
    outer = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        done = []
        with pytest.raises(KeyboardInterrupt):
            with sigint_deferred():
                ctrl_c_now()
                done.append("the rest of the block")
        assert done == ["the rest of the block"] and signal.getsignal(signal.SIGINT) is signal.default_int_handler
    finally:
        signal.signal(signal.SIGINT, outer)


def test_a_ctrl_c_held_back_where_sigint_is_ignored_stays_ignored():
    outer = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        with sigint_deferred():
            ctrl_c_now()
        assert signal.getsignal(signal.SIGINT) == signal.SIG_IGN
    finally:
        signal.signal(signal.SIGINT, outer)


def test_a_ctrl_c_held_back_by_sigint_deferred_reaches_the_handler_in_place():
    seen = []

    def handler(signum, frame):
        seen.append(signum)
        raise KeyboardInterrupt

    before = signal.signal(signal.SIGINT, handler)
    try:
        with pytest.raises(KeyboardInterrupt):
            with sigint_deferred():
                ctrl_c_now()
                assert seen == []  # held back while the block runs
        assert seen == [signal.SIGINT]
    finally:
        signal.signal(signal.SIGINT, before)


def test_sigint_deferred_without_a_ctrl_c_raises_nothing_and_restores_the_handler():
    before = signal.getsignal(signal.SIGINT)
    with sigint_deferred():
        assert signal.getsignal(signal.SIGINT) is not before  # held back while the block runs
    assert signal.getsignal(signal.SIGINT) is before


def test_sigint_armed_gives_an_ignored_ctrl_c_back_for_the_block_only():
    before = signal.signal(signal.SIGINT, signal.SIG_IGN)  # as a command started with & inherits it
    try:
        with pytest.raises(KeyboardInterrupt):
            with sigint_armed():
                ctrl_c_now()
        assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
    finally:
        signal.signal(signal.SIGINT, before)


def test_sigint_armed_keeps_a_handler_the_caller_installed():
    caught: list[int] = []
    before = signal.signal(signal.SIGINT, lambda signum, frame: caught.append(signum))
    try:
        with sigint_armed():
            ctrl_c_now()
        assert caught == [signal.SIGINT]
    finally:
        signal.signal(signal.SIGINT, before)


@pytest.mark.parametrize("section, key", list(ADDED_LATER))
def test_a_config_yaml_written_before_a_key_reads_as_those_runs_trained(tmp_path, section, key):
    import yaml

    from hetmarl.rundir import read_config

    data = tiny_config("het_mass", "gppo").to_dict()
    trained_with = ADDED_LATER[section, key]
    assert data[section][key] != trained_with  # what a new run records differs
    (tmp_path / "config.yaml").write_text(yaml.safe_dump(data, sort_keys=False))
    assert getattr(getattr(read_config(tmp_path / "config.yaml"), section), key) == data[section][key]
    del data[section][key]  # a run written before the key
    (tmp_path / "config.yaml").write_text(yaml.safe_dump(data, sort_keys=False))
    assert getattr(getattr(read_config(tmp_path / "config.yaml"), section), key) == trained_with
