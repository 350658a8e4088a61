"""Training: ``train(config) -> RunResult``, the one entry point the CLI, sweeps and tests call.

The loop reads in the order it runs. Each iteration:

  1. seed the simulator and the sampler from (seed, iteration), so a resumed run replays exactly
  2. let callbacks (curricula) adjust the scenario
  3. collect one batch of whole episodes with the current policy, or with ``ppo.rollout_steps``
     the next part of episodes that go on across iterations (and, every ``snd_every``
     iterations, measure its SND on them); with ``train.collect_ahead`` the batch was collected
     during the last update, and the next one starts now (``collection.Collector``)
  4. per-agent GAE, then ``epochs`` passes of minibatch PPO; adapt the KL coefficient
  5. log metrics (CSV + TensorBoard), snapshot the state, write checkpoints when due

Nothing touches the disk until the environment and the model have been built, so bad input
leaves no half-made run directory behind.
"""

from __future__ import annotations

import copy
import math
import shutil
import signal
import time
from dataclasses import dataclass
from pathlib import Path

import torch
import yaml

from hetmarl.checkpoint import FORMAT_VERSION, CheckpointDir, atomic_write_text, load_checkpoint
from hetmarl.collection import (
    Collector,
    iteration_seed,
    iteration_shape,
    num_envs_for,
    plan_shares,
    rollout_steps,
    segment_iterations,
    update_threads_for,
)
from hetmarl.config import Config, TrainConfig
from hetmarl.curriculum import Callback, build_curriculum
from hetmarl.envs import EnvSignature, TeamEnv
from hetmarl.errors import HetmarlError
from hetmarl.logger import MetricsLogger, progress_bar, progress_postfix
from hetmarl.models import build_model
from hetmarl.models.diversity import snd, spread_sample
from hetmarl.ppo import EpisodeStats, NonFiniteError, make_batch, proximal, update
from hetmarl.ppo.update import kl_coefficients, make_loss_fn
from hetmarl.presets import check_config
from hetmarl.rundir import read_config
from hetmarl.threads import sigint_deferred, torch_threads, usable_cores

STOP_WINDOW = 3
"""Iterations whose training success must all reach ``train.stop_at_success`` to stop early: one
batch's success rate is noisy, three in a row say the task is solved."""

SND_OBSERVATIONS = 2_000
"""Team observations of an iteration's rollout that ``hetero/snd`` is measured on: enough for a
mean over states to settle, few enough to cost little beside the iteration."""


class TrainingInterrupted(Exception):
    """Ctrl-C: the last completed iteration was saved."""

    def __init__(self, run_dir: Path, iteration: int):
        super().__init__(f"interrupted; saved iteration {iteration} in {run_dir}")
        self.run_dir, self.iteration = run_dir, iteration


@dataclass
class RunResult:
    run_dir: Path
    iterations: int
    frames: int
    metrics: dict[str, float]
    """Metrics of the last iteration."""


def resolve_device(name: str) -> torch.device:
    if name == "cuda" and not torch.cuda.is_available():
        raise HetmarlError("train.device=cuda but no CUDA device is available; use cpu or auto")
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(name)


def default_run_dir(cfg: Config) -> Path:
    stamp = time.strftime("%Y%m%d-%H%M%S")
    return Path("runs") / f"{cfg.env.scenario}-{cfg.model.name}-s{cfg.train.seed}-{stamp}"


class Trainer:
    def __init__(self, cfg: Config, callbacks: list[Callback] | None = None):
        self.cfg = cfg
        self.device = resolve_device(cfg.train.device)
        self.update_threads = update_threads_for(cfg, usable_cores())
        shares = plan_shares(num_envs_for(cfg), cfg.train.collect_workers, self.device, cfg.train.collect_ahead)
        self.env = TeamEnv(cfg.env, shares[0], self.device, seed=cfg.train.seed)  # this process's share
        if cfg.train.stop_at_success is not None and not self.env.has_success:
            raise HetmarlError(f"train.stop_at_success needs a success signal, and {cfg.env.scenario} has none; unset it")
        torch.manual_seed(cfg.train.seed)
        self.model = build_model(cfg.model, self.env).to(self.device)
        self.optimizer = torch.optim.Adam(self.model.parameters(), lr=cfg.ppo.lr)
        self.loss_fn = make_loss_fn(cfg.train.precision, cfg.train.compile, self.device)
        self.callbacks = build_curriculum(cfg.train.curriculum) + list(callbacks or [])
        self.sampler = torch.Generator(device=self.device)
        self.shuffler = torch.Generator()
        self.iteration = 0
        self.frames = 0
        self.elapsed = 0.0
        # One KL coefficient per agent where agents have their own parameters (ppo/update.py).
        self.kl_coeff = kl_coefficients(cfg.ppo.kl_coeff, 1 if self.model.family.shared else self.env.n_agents)
        if self.model.deviations is not None:  # dico: a measured SND estimate before the first rollout acts on it
            self.model.track_diversity(self.env.reset())
        self.best_reward = -math.inf
        # Episodes go on across the iterations of a segment; each segment starts from a seeded
        # reset, and a resume inside one replays it from there (collection.py).
        self.segment = segment_iterations(cfg)
        # A round: the iterations in which every env completes one episode (a segment has K of them).
        self.round = cfg.env.episode_steps // rollout_steps(cfg)
        self.round_episodes: list[EpisodeStats] = []
        self.collector = Collector(cfg, self.env, shares, cfg.train.collect_ahead)  # last: it starts the worker processes, if any

    def close(self) -> None:
        """Stop the collection workers (``train()`` does; a bare Trainer's end with the interpreter)."""
        self.collector.close()

    # ------------------------------------------------------------------ state
    def state_dict(self) -> dict:
        return {
            "format_version": FORMAT_VERSION,
            "iteration": self.iteration,
            "frames": self.frames,
            "elapsed_s": self.elapsed,
            "model": self.model.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "kl_coeff": self.kl_coeff.clone(),
            "best_reward": self.best_reward,
            "callbacks": [cb.state_dict() for cb in self.callbacks],
            "signature": vars(self.env.signature),
            "config": self.cfg.to_dict(),
            "collection_since_reset": self.collector.since_reset,
            "collection_pending": self.collector.pending,
        }

    def load_state_dict(self, state: dict) -> None:
        EnvSignature(**state["signature"]).check(self.env.signature, "the checkpoint")
        self.model.load_state_dict(state["model"])
        self.optimizer.load_state_dict(state["optimizer"])
        self.iteration, self.frames = int(state["iteration"]), int(state["frames"])
        self.elapsed = float(state.get("elapsed_s", 0.0))
        # A checkpoint from before per-agent coefficients holds one float: every agent starts from it.
        self.kl_coeff = kl_coefficients(state["kl_coeff"], len(self.kl_coeff))
        self.best_reward = float(state["best_reward"])
        for cb, cb_state in zip(self.callbacks, state.get("callbacks", [])):
            cb.load_state_dict(cb_state)
        # Inside a segment, its collections so far run again to bring the episodes back to where they stood.
        replayed = self.collector.replay(state.get("collection_since_reset", []), self.model, state.get("collection_pending"))
        in_round = self.iteration % self.round  # the iterations of the current round of episodes
        self.round_episodes = replayed[len(replayed) - in_round :] if in_round else []

    # ------------------------------------------------------------------ one iteration
    def run_iteration(self) -> dict[str, float]:
        cfg = self.cfg
        seed = iteration_seed(cfg.train.seed, self.iteration)
        self.env.seed(seed)
        self.sampler.manual_seed(seed)
        self.shuffler.manual_seed(seed)
        for cb in self.callbacks:
            cb.on_iteration_start(self, self.iteration)

        t0 = time.perf_counter()
        self.model.eval()
        with torch_threads(cfg.train.threads):
            # Collecting ahead, the next iteration's collection starts here, before this update.
            following = self.iteration + 1
            then = (iteration_seed(cfg.train.seed, following), *iteration_shape(cfg, following)) if cfg.train.collect_ahead else None
            shape = iteration_shape(cfg, self.iteration)
            rollout, episodes = self.collector.collect(self.model, seed, self.sampler, *shape, then=then)
        t1 = time.perf_counter()
        hetero = self.measure_diversity(rollout.obs) if cfg.train.snd_every else {}
        t_update = time.perf_counter()
        self.model.train()
        # Big minibatch matmuls use every core well; the simulator's small ops do not.
        with torch_threads(self.update_threads):
            # Collected ahead, by the policy from before the last update: see ``proximal``.
            batch = proximal(rollout, self.model, cfg.ppo) if self.collector.lagged else make_batch(rollout, cfg.ppo)
            track = self.model.track_diversity  # dico's SND estimate follows every gradient step
            self.kl_coeff, stats = update(self.model, self.optimizer, batch, cfg.ppo, self.kl_coeff, self.shuffler, track, self.loss_fn)
        t2 = time.perf_counter()

        self.iteration += 1
        self.frames += rollout.frames
        self.elapsed += t2 - t0
        self.round_episodes.append(episodes)
        metrics = {**self.episode_metrics(), **{f"train/{k}": v for k, v in stats.items()}}
        metrics |= {
            "time/frames": float(self.frames),
            "time/fps": rollout.frames / (t2 - t0),
            "time/collect_fps": rollout.frames / (t1 - t0),
            "time/collect_s": t1 - t0,
            "time/update_s": t2 - t_update,
            "time/elapsed_s": self.elapsed,
            **hetero,
        }
        for cb in self.callbacks:
            cb.on_iteration_end(self, self.iteration - 1, metrics)
            metrics.update(cb.metrics())
        return metrics

    def episode_metrics(self) -> dict[str, float]:
        """``rollout/*`` over the episodes that ended in this round, where it ends; NaN inside it, as
        the episodes that end early are the quick ones (on give_way the successes)."""
        if self.iteration % self.round:
            spec = self.env.spec
            nan = {"rollout/reward_mean": math.nan, "rollout/reward_std": math.nan, "rollout/success": math.nan, "rollout/episodes": 0.0}
            return nan | {f"rollout/{k}": math.nan for k in (*spec.episode_metrics, *spec.success_metrics)}
        episodes = EpisodeStats.concat(self.round_episodes)
        self.round_episodes = []
        summary = episodes.summary()
        return {
            "rollout/reward_mean": summary.reward_mean,
            "rollout/reward_std": summary.reward_std,
            "rollout/success": math.nan if summary.success is None else summary.success,  # a CSV column: NaN, not empty
            "rollout/episodes": float(summary.episodes),
            **{f"rollout/{k}": _episode_mean(v, episodes.success, k in self.env.spec.success_metrics) for k, v in episodes.extras.items()},
        }

    def measure_diversity(self, obs: torch.Tensor) -> dict[str, float]:
        """``hetero/snd`` of the policy that collected ``obs``, every ``snd_every`` iterations.

        The column is written on every row (NaN between measurements) because metrics.csv takes
        its columns from the first row. The subsample is evenly spaced, not drawn, and the
        forward passes sample nothing, so no RNG stream moves: a run learns the same with it on.
        """
        if (self.iteration + 1) % self.cfg.train.snd_every:
            return {"hetero/snd": math.nan, "time/snd_s": math.nan}
        t0 = time.perf_counter()
        # Small matmuls, like collection's: one thread (``train.threads``) beats several. The model
        # is still in eval mode, as it collected.
        with torch_threads(self.cfg.train.threads):
            value = snd(self.model, spread_sample(obs, SND_OBSERVATIONS))
        return {"hetero/snd": value, "time/snd_s": time.perf_counter() - t0}


def _episode_mean(values: torch.Tensor, success: torch.Tensor | None, over_successes: bool) -> float:
    """Mean of an episode metric; a value recorded on the step of success counts only where it came."""
    if over_successes:
        values = values[success] if success is not None else values[:0]
    return float(values.mean()) if len(values) else math.nan


# ---------------------------------------------------------------------- entry point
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
        if cfg.train.update_threads is None:
            cfg.train.update_threads = update_threads_for(cfg, usable_cores())  # recorded, so a resume computes the same
    if iterations is not None:
        cfg.train.iterations = iterations
        check_config(cfg)

    with torch_threads(cfg.train.threads):
        trainer = Trainer(cfg, callbacks)  # builds env + model: bad input fails here, before any file
        try:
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
            return _loop(trainer, run_dir, resumed=state is not None, progress=progress, tensorboard=tensorboard)
        finally:
            trainer.close()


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
    # The state to fall back on after Ctrl-C or a NaN: the last completed iteration (inside a
    # segment of ppo.rollout_steps too: its resume replays the segment's collections so far).
    snapshot = copy.deepcopy(trainer.state_dict())
    metrics: dict[str, float] = {}
    last_save = time.monotonic()
    previous_sigint = signal.getsignal(signal.SIGINT)
    if previous_sigint is None or previous_sigint is signal.SIG_IGN:
        signal.signal(signal.SIGINT, signal.default_int_handler)  # e.g. started in the background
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
                if not math.isnan(metrics["rollout/reward_mean"]):  # inside a round: keep the last round's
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
        signal.signal(signal.SIGINT, previous_sigint if previous_sigint is not None else signal.SIG_DFL)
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
