"""A training run: ``train(config) -> RunResult``, the one entry point the CLI, sweeps and tests call.

``train`` builds the ``Trainer`` (environment and model first, so that bad input leaves no
half-made run directory behind), then loops: one iteration, its metrics row (CSV and
TensorBoard), a snapshot of the state to fall back on, and a checkpoint when one is due. Ctrl-C
and a non-finite loss save the last completed iteration; ``train(resume=RUN_DIR)`` continues from
the latest checkpoint.
"""

from __future__ import annotations

import copy
import math
import shutil
import time
from dataclasses import dataclass
from pathlib import Path

import yaml

from hetmarl.checkpoint import CheckpointDir, atomic_write_text, load_checkpoint
from hetmarl.config import Config, TrainConfig
from hetmarl.curriculum import Callback
from hetmarl.errors import HetmarlError
from hetmarl.logger import MetricsLogger, progress_bar, progress_postfix
from hetmarl.ppo import NonFiniteError
from hetmarl.presets import check_config
from hetmarl.rundir import read_config
from hetmarl.threads import sigint_armed, sigint_deferred, torch_threads, usable_cores
from hetmarl.training.loss_fn import resolved_precision
from hetmarl.training.sizing import update_threads_for
from hetmarl.training.trainer import Trainer, resolve_device

STOP_WINDOW = 3
"""Iterations whose training success must all reach ``train.stop_at_success`` to stop early: one
batch's success rate is noisy, three in a row say the task is solved."""


class TrainingInterrupted(Exception):
    """Ctrl-C: the last completed iteration was saved."""

    def __init__(self, run_dir: Path, iteration: int):
        super().__init__(f"interrupted; saved iteration {iteration} in {run_dir}")
        self.run_dir, self.iteration = run_dir, iteration


@dataclass
class RunResult:
    """What ``train`` returns: where the run is and how far it got."""

    run_dir: Path
    iterations: int
    frames: int
    metrics: dict[str, float]
    """Metrics of the last iteration ({} when a resumed run had nothing left to train)."""


def default_run_dir(cfg: Config) -> Path:
    stamp = time.strftime("%Y%m%d-%H%M%S")
    return Path("runs") / f"{cfg.env.scenario}-{cfg.model.name}-s{cfg.train.seed}-{stamp}"


def train(
    cfg: Config | None = None,
    out: str | Path | None = None,
    overwrite: bool = False,
    resume: str | Path | None = None,
    progress: bool = False,
    tensorboard: bool = True,
    callbacks: list[Callback] | None = None,
    iterations: int | None = None,
) -> RunResult:
    """Train a new run (``cfg``, written to ``out``) or continue one (``resume=RUN_DIR``).

    On resume the run's own config.yaml is used; ``iterations`` may extend it. A run killed
    before its first checkpoint starts again from iteration 0 with that config. The caller's
    ``cfg`` and torch thread count are left as they were.
    """
    if resume is not None:
        run_dir = Path(resume)
        cfg, state = _resume_point(run_dir)
    else:
        if cfg is None:
            raise HetmarlError("train() needs a config or resume=RUN_DIR")
        run_dir = Path(out) if out is not None else default_run_dir(cfg)
        if run_dir.exists() and any(run_dir.iterdir()) and not overwrite:
            raise HetmarlError(f"run directory {str(run_dir)!r} already exists; pass --resume to continue it or --overwrite")
        state = None
        cfg = copy.deepcopy(cfg)  # resolved fields below must not leak into the caller's object
        # Recorded in config.yaml as resolved here, so a resume (on any machine) computes the same.
        if cfg.train.update_threads is None:
            cfg.train.update_threads = update_threads_for(cfg, usable_cores())
        cfg.train.precision = resolved_precision(cfg.train.precision, resolve_device(cfg.train.device))
    if iterations is not None:
        cfg.train.iterations = iterations
        check_config(cfg)

    with torch_threads(cfg.train.threads):
        trainer = Trainer(cfg, callbacks)  # builds env + model: bad input fails here, before any file
        if state is not None:
            trainer.load_state_dict(state)
            CheckpointDir(run_dir, cfg.train.keep_checkpoints).drop_after(trainer.iteration)
        elif resume is not None:
            _clear_outputs(run_dir)
        else:
            if run_dir.exists():
                shutil.rmtree(run_dir)
            run_dir.mkdir(parents=True)
        atomic_write_text(run_dir / "config.yaml", yaml.safe_dump(cfg.to_dict(), sort_keys=False))
        with sigint_armed():  # also when started with & by a script: Ctrl-C saves and stops
            return _loop(trainer, run_dir, resumed=state is not None, progress=progress, tensorboard=tensorboard)


def _resume_point(run_dir: Path) -> tuple[Config, dict | None]:
    """A run's saved config and its latest checkpoint (None: it was killed before the first one)."""
    if not (run_dir / "config.yaml").is_file():
        raise HetmarlError(f"--resume {str(run_dir)!r}: not a run directory (it has no config.yaml)")
    cfg = read_config(run_dir / "config.yaml")
    ckpt_path = CheckpointDir(run_dir, keep=1).latest()
    return cfg, (load_checkpoint(ckpt_path) if ckpt_path is not None else None)


def _clear_outputs(run_dir: Path) -> None:
    """Before a restart from iteration 0: drop what the lost attempt logged.

    config.yaml stays, so a kill during the restart leaves a directory that can be resumed
    again; metrics.csv is truncated by the logger. A best.pt without iteration checkpoints and
    old TensorBoard events would mix the lost attempt into the new one.
    """
    for name in ("checkpoints", "tensorboard"):
        shutil.rmtree(run_dir / name, ignore_errors=True)


def _checkpoint_due(t: TrainConfig, iteration: int, since_last_s: float) -> bool:
    """Every ``checkpoint_every`` iterations, at the end, and once ``checkpoint_seconds`` have passed."""
    if iteration % t.checkpoint_every == 0 or iteration == t.iterations:
        return True
    return t.checkpoint_seconds > 0 and since_last_s >= t.checkpoint_seconds


def _loop(trainer: Trainer, run_dir: Path, resumed: bool, progress: bool, tensorboard: bool) -> RunResult:
    cfg = trainer.cfg
    ckpts = CheckpointDir(run_dir, cfg.train.keep_checkpoints)
    resume_iteration = trainer.iteration if resumed else None
    logger = MetricsLogger(run_dir, resume_iteration, tensorboard=tensorboard, wandb=cfg.train.wandb, config=cfg.to_dict())
    bar = progress_bar(cfg.train.iterations, trainer.iteration, f"{cfg.env.scenario}/{cfg.model.name}") if progress else None
    # The state to fall back on after Ctrl-C or a NaN: the last completed iteration.
    snapshot = copy.deepcopy(trainer.state_dict())
    metrics: dict[str, float] = {}
    last_save = time.monotonic()
    recent_success: list[float] = []
    try:
        while trainer.iteration < cfg.train.iterations:
            metrics = trainer.run_iteration()
            if not math.isnan(metrics["rollout/success"]):  # NaN: no episode ended in this iteration
                recent_success = [*recent_success, metrics["rollout/success"]][-STOP_WINDOW:]
            solved = _solved(cfg.train.stop_at_success, recent_success)
            is_best = metrics["rollout/reward_mean"] > trainer.best_reward
            trainer.best_reward = max(trainer.best_reward, metrics["rollout/reward_mean"])  # (NaN: not best)
            with sigint_deferred():  # a Ctrl-C here would leave a metrics row the fallback state lacks
                logger.log(trainer.iteration, metrics)
                snapshot = copy.deepcopy(trainer.state_dict())
            # Saving reads the snapshot only, so when it happens cannot change what is learned.
            if solved or _checkpoint_due(cfg.train, trainer.iteration, time.monotonic() - last_save):
                ckpts.save(snapshot, is_best=is_best)
                last_save = time.monotonic()
            elif is_best:
                ckpts.save_best(snapshot)
            if bar is not None:
                bar.update(1)
                if not math.isnan(metrics["rollout/reward_mean"]):  # no episode counted: keep the last figures
                    bar.set_postfix_str(progress_postfix(metrics), refresh=False)
            if solved:
                break
    except KeyboardInterrupt:
        ckpts.save(snapshot, is_best=False)
        raise TrainingInterrupted(run_dir, snapshot["iteration"]) from None
    except NonFiniteError as err:
        path = ckpts.save(snapshot, is_best=False)
        raise HetmarlError(f"{err} at iteration {trainer.iteration + 1}; the last good state is in {path}") from None
    finally:
        logger.close()
        if bar is not None:
            bar.close()
    if not metrics:  # resumed a run that had already finished
        latest = ckpts.latest()
        if latest is None:
            raise HetmarlError(f"{str(run_dir)!r} finished training but holds no checkpoint")
        state = load_checkpoint(latest)
        return RunResult(run_dir, state["iteration"], state["frames"], {})
    return RunResult(run_dir, trainer.iteration, trainer.frames, metrics)


def _solved(threshold: float | None, recent_success: list[float]) -> bool:
    """Whether each of the last ``STOP_WINDOW`` iterations where episodes ended reached
    ``train.stop_at_success``."""
    if threshold is None or len(recent_success) < STOP_WINDOW:
        return False
    return all(s >= threshold for s in recent_success)
