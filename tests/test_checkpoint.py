"""Runs that never lose work: round trip, exact resume, refusal of corrupt or foreign files."""

import math

import pytest
import torch

from conftest import tiny_config
from hetmarl.checkpoint import CheckpointDir, load_checkpoint, save_checkpoint
from hetmarl.curriculum import Callback
from hetmarl.envs import TeamEnv
from hetmarl.errors import HetmarlError
from hetmarl.evaluate import load_run, policy_for
from hetmarl.logger import read_metrics
from hetmarl.training import Trainer, TrainingInterrupted, train


def comparable(rows):
    """Metrics without wall-clock columns."""
    return [{k: v for k, v in r.items() if not k.startswith("time/") or k == "time/frames"} for r in rows]


def test_round_trip_restores_model_and_optimizer(tmp_path):
    cfg = tiny_config()
    result = train(cfg, out=tmp_path / "run")
    state = load_checkpoint(CheckpointDir(result.run_dir, 3).latest())
    assert state["iteration"] == 3
    trainer = Trainer(cfg)
    trainer.load_state_dict(state)
    for k, v in trainer.model.state_dict().items():
        torch.testing.assert_close(v, state["model"][k])
    assert trainer.optimizer.state_dict()["state"][0]["step"] == state["optimizer"]["state"][0]["step"]


def test_resume_reproduces_the_uninterrupted_run(tmp_path):
    full = train(tiny_config(extra=["train.iterations=4"]), out=tmp_path / "full", tensorboard=False)
    part = train(tiny_config(extra=["train.iterations=2"]), out=tmp_path / "part", tensorboard=False)
    resumed = train(resume=part.run_dir, iterations=4, tensorboard=False)
    assert resumed.iterations == 4
    assert comparable(read_metrics(full.run_dir / "metrics.csv")) == comparable(read_metrics(part.run_dir / "metrics.csv"))
    a = load_checkpoint(CheckpointDir(full.run_dir, 3).latest())["model"]
    b = load_checkpoint(CheckpointDir(part.run_dir, 3).latest())["model"]
    for k in a:
        assert torch.equal(a[k], b[k])


class InterruptAt(Callback):
    def __init__(self, iteration):
        self.iteration = iteration

    def on_iteration_start(self, trainer, iteration):
        if iteration == self.iteration:
            raise KeyboardInterrupt


def test_interrupt_saves_last_completed_iteration_and_resume_matches(tmp_path):
    full = train(tiny_config(extra=["train.iterations=4", "train.checkpoint_every=10"]), out=tmp_path / "full", tensorboard=False)
    with pytest.raises(TrainingInterrupted) as stop:
        train(
            tiny_config(extra=["train.iterations=4", "train.checkpoint_every=10"]),
            out=tmp_path / "cut",
            tensorboard=False,
            callbacks=[InterruptAt(2)],
        )
    assert stop.value.iteration == 2
    assert load_checkpoint(CheckpointDir(tmp_path / "cut", 3).latest())["iteration"] == 2
    train(resume=tmp_path / "cut", tensorboard=False)
    assert comparable(read_metrics(full.run_dir / "metrics.csv")) == comparable(read_metrics(tmp_path / "cut" / "metrics.csv"))


class PoisonAt(Callback):
    """Writes NaN into the weights, as a diverging update would."""

    def __init__(self, iteration):
        self.iteration = iteration

    def on_iteration_start(self, trainer, iteration):
        if iteration == self.iteration:
            with torch.no_grad():
                next(trainer.model.parameters()).fill_(math.nan)


def test_nan_stops_with_a_message_and_keeps_the_last_good_state(tmp_path):
    with pytest.raises(HetmarlError, match="non-finite") as err:
        train(tiny_config(extra=["train.iterations=5"]), out=tmp_path / "run", tensorboard=False, callbacks=[PoisonAt(2)])
    assert "iteration 3" in str(err.value)
    state = load_checkpoint(CheckpointDir(tmp_path / "run", 3).latest())
    assert state["iteration"] == 2
    assert all(torch.isfinite(v).all() for v in state["model"].values())


def test_corrupt_and_foreign_checkpoints_are_refused(tmp_path):
    result = train(tiny_config(), out=tmp_path / "run", tensorboard=False)
    path = CheckpointDir(result.run_dir, 3).latest()
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(HetmarlError, match="corrupt"):
        load_checkpoint(path)
    path.write_bytes(b"not a checkpoint at all")
    with pytest.raises(HetmarlError, match="corrupt"):
        load_checkpoint(path)
    save_checkpoint(path, {"hello": torch.zeros(1)})
    with pytest.raises(HetmarlError, match="missing keys"):
        load_checkpoint(path)
    with pytest.raises(HetmarlError, match="does not exist"):
        load_checkpoint(tmp_path / "nope.pt")


def test_checkpoint_is_checked_against_the_environment(tmp_path):
    result = train(tiny_config(), out=tmp_path / "run", tensorboard=False)
    cfg, state, _ = load_run(result.run_dir)
    other = TeamEnv(tiny_config("give_way").env, num_envs=2)
    with pytest.raises(HetmarlError, match="trained on het_mass"):
        policy_for(cfg, state, other)


def test_only_the_last_checkpoints_and_best_are_kept(tmp_path):
    result = train(tiny_config(extra=["train.iterations=5", "train.keep_checkpoints=2"]), out=tmp_path / "run", tensorboard=False)
    ckpts = CheckpointDir(result.run_dir, 2)
    assert [p.name for p in ckpts.iteration_files()] == ["iter_000004.pt", "iter_000005.pt"]
    assert ckpts.best.is_file()


def test_interrupted_write_leaves_the_old_file(tmp_path):
    path = tmp_path / "c.pt"
    save_checkpoint(path, {"x": torch.ones(1)})

    class Boom:
        def __reduce__(self):
            raise RuntimeError("crash while writing")

    with pytest.raises(RuntimeError):
        save_checkpoint(path, {"x": Boom()})
    assert torch.load(path, weights_only=True)["x"].item() == 1.0
    assert [p.name for p in tmp_path.iterdir()] == ["c.pt"]  # no temp file left behind


def test_existing_run_dir_needs_resume_or_overwrite(tmp_path):
    train(tiny_config(), out=tmp_path / "run", tensorboard=False)
    with pytest.raises(HetmarlError, match="already exists"):
        train(tiny_config(), out=tmp_path / "run")
    train(tiny_config(), out=tmp_path / "run", overwrite=True, tensorboard=False)
