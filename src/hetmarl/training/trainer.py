"""One training iteration, and the state a checkpoint keeps of it.

An iteration, in the order it runs:

  1. seed the simulator, the action sampler and the minibatch shuffler from (seed, iteration),
     so that a resumed run replays the uninterrupted one exactly
  2. let callbacks (curricula) adjust the scenario
  3. collect the batch with the current policy (``collector.Collector``; by default one whole
     episode in every environment) and, every ``train.snd_every`` iterations, measure its SND
  4. per-agent GAE; standardise the critic's targets by the batch's returns; then ``ppo.epochs``
     passes of minibatch PPO; adapt the KL coefficients
  5. return the iteration's metrics (``run.train`` logs them and writes checkpoints)
"""

from __future__ import annotations

import math
import time

import torch

from hetmarl.checkpoint import FORMAT_VERSION
from hetmarl.config import Config
from hetmarl.curriculum import Callback, build_curriculum
from hetmarl.envs import EnvSignature, TeamEnv
from hetmarl.errors import HetmarlError
from hetmarl.models import build_model
from hetmarl.models.diversity import snd, spread_sample
from hetmarl.ppo import EpisodeStats, make_batch, update
from hetmarl.ppo.update import kl_coefficients
from hetmarl.threads import torch_threads, usable_cores
from hetmarl.training.collector import Collector, EpisodeCollector
from hetmarl.training.loss_fn import make_loss_fn
from hetmarl.training.segments import SegmentCollector
from hetmarl.training.sizing import num_envs_for, update_threads_for

SND_OBSERVATIONS = 2_000
"""Team observations of an iteration's rollout that ``hetero/snd`` is measured on: enough for a
mean over states to settle, few enough to cost little beside the iteration."""


def iteration_seed(seed: int, iteration: int) -> int:
    """The seed of iteration ``iteration`` of a run seeded ``seed``: ``seed * 1_000_003 +
    iteration`` modulo the prime 2**31 - 1, a valid seed for torch and VMAS."""
    return (seed * 1_000_003 + iteration) % (2**31 - 1)


def resolve_device(name: str) -> torch.device:
    if name == "cuda" and not torch.cuda.is_available():
        raise HetmarlError("train.device=cuda but no CUDA device is available; use cpu or auto")
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(name)


def build_collector(cfg: Config, env: TeamEnv) -> Collector:
    """The collector ``cfg`` asks for: whole episodes, or ``ppo.rollout_steps``' segments."""
    if cfg.ppo.rollout_steps is None:
        return EpisodeCollector(env, cfg.env.episode_steps)
    return SegmentCollector(cfg, env)


class Trainer:
    """The environment, the model, the optimiser and the collector of one run, and its iterations
    (``run_iteration``); ``state_dict`` is what a checkpoint holds of them."""

    def __init__(self, cfg: Config, callbacks: list[Callback] | None = None):
        self.cfg = cfg
        self.device = resolve_device(cfg.train.device)
        self.update_threads = update_threads_for(cfg, usable_cores())
        self.env = TeamEnv(cfg.env, num_envs_for(cfg), self.device, seed=cfg.train.seed)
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
        self.collector = build_collector(cfg, self.env)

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
            "collector": self.collector.state_dict(),
        }

    def load_state_dict(self, state: dict) -> None:
        EnvSignature(**state["signature"]).check(self.env.signature, "the checkpoint")
        self.model.load_state_dict(state["model"])
        self.optimizer.load_state_dict(state["optimizer"])
        self.iteration, self.frames = int(state["iteration"]), int(state["frames"])
        self.elapsed = float(state["elapsed_s"])
        self.kl_coeff = kl_coefficients(state["kl_coeff"], len(self.kl_coeff))
        self.best_reward = float(state["best_reward"])
        for cb, cb_state in zip(self.callbacks, state["callbacks"]):
            cb.load_state_dict(cb_state)
        self.collector.load_state_dict(state["collector"], self.model)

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
            collection = self.collector.collect(self.model, self.sampler, seed)
        t1 = time.perf_counter()
        rollout = collection.rollout
        hetero = self.measure_diversity(rollout.obs) if cfg.train.snd_every else {}
        t_update = time.perf_counter()
        self.model.train()
        # Big minibatch matmuls use every core well; the simulator's small ops do not.
        with torch_threads(self.update_threads):
            batch = make_batch(rollout, cfg.ppo)
            self.model.fit_value_scale(batch.returns)
            track = self.model.track_diversity  # dico's SND estimate follows every gradient step
            self.kl_coeff, stats = update(self.model, self.optimizer, batch, cfg.ppo, self.kl_coeff, self.shuffler, track, self.loss_fn)
        t2 = time.perf_counter()

        self.iteration += 1
        self.frames += rollout.frames
        self.elapsed += t2 - t0
        metrics = {**self.episode_metrics(collection.episodes), **{f"train/{k}": v for k, v in stats.items()}}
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

    def episode_metrics(self, episodes: EpisodeStats | None) -> dict[str, float]:
        """``rollout/*`` over ``episodes``; NaN where the collector counted none this iteration."""
        spec = self.env.spec
        if episodes is None:
            nan = {"rollout/reward_mean": math.nan, "rollout/reward_std": math.nan, "rollout/success": math.nan, "rollout/episodes": 0.0}
            return nan | {f"rollout/{k}": math.nan for k in (*spec.episode_metrics, *spec.success_metrics)}
        summary = episodes.summary()
        return {
            "rollout/reward_mean": summary.reward_mean,
            "rollout/reward_std": summary.reward_std,
            "rollout/success": math.nan if summary.success is None else summary.success,  # a CSV column: NaN, not empty
            "rollout/episodes": float(summary.episodes),
            **{f"rollout/{k}": episode_mean(v, episodes.success, k in spec.success_metrics) for k, v in episodes.extras.items()},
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


def episode_mean(values: torch.Tensor, success: torch.Tensor | None, over_successes: bool) -> float:
    """Mean of an episode metric; a value recorded on the step of success counts only where it came."""
    if over_successes:
        values = values[success] if success is not None else values[:0]
    return float(values.mean()) if len(values) else math.nan
