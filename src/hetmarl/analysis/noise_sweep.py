"""Deployment-noise sweep: normalised reward of trained teams against observation noise (paper Fig. 5).

Every run is evaluated (``hetmarl.evaluate.evaluate``: deterministic mean actions, the same
seeded episodes at every level) under U(-s, s) noise on every observation component, for each
level s. Rewards are normalised per sweep:

    normalised = (r - r_random) / (r_best - r_random)

1 is the best noise-free team among the runs (the largest reward_mean at noise 0), 0 a random
team (uniform random actions over the whole action range, played in the same environment on the
same seeded episodes). Standard deviations scale by the same ``1 / (r_best - r_random)``.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from hetmarl.checkpoint import atomic_write_text
from hetmarl.config import EnvConfig
from hetmarl.errors import HetmarlError
from hetmarl.evaluate import EVAL_SEED, evaluate, load_run

COLUMNS = ("run", "model", "scenario", "noise", "reward_mean", "reward_std", "success", "normalised_mean", "normalised_std", "episodes")


def parse_levels(text: str) -> list[float]:
    """``START:STOP:N`` -> N noise levels evenly spaced from START to STOP (both included)."""
    parts = str(text).split(":")
    try:
        if len(parts) != 3:
            raise ValueError
        start, stop, n = float(parts[0]), float(parts[1]), int(parts[2])
    except ValueError:
        raise HetmarlError(f"--levels {text!r} must be START:STOP:N with numbers START <= STOP and an integer N, e.g. 0:2:50") from None
    if not (math.isfinite(start) and math.isfinite(stop)) or start < 0:
        raise HetmarlError(f"--levels {text!r}: noise levels must be finite numbers >= 0")
    if n < 1:
        raise HetmarlError(f"--levels {text!r}: N={n} gives no levels; it must be >= 1")
    if stop < start:
        raise HetmarlError(f"--levels {text!r}: STOP={stop} is below START={start}; the range must not be empty")
    if n == 1 and stop != start:
        raise HetmarlError(f"--levels {text!r}: N=1 names one level, so START and STOP must be equal (e.g. {start}:{start}:1)")
    return [float(s) for s in np.linspace(start, stop, n)]


def _span(r_random: float, r_best: float) -> float:
    span = r_best - r_random
    if not span > 0:
        raise HetmarlError(
            f"cannot normalise: the best noise-free team's reward {r_best:.4g} is not above the random team's {r_random:.4g}; "
            "train the runs longer or compare other runs"
        )
    return span


def normalise(r, r_random: float, r_best: float):
    """``(r - r_random) / (r_best - r_random)``: 1 = best noise-free team, 0 = random team.

    ``r`` a number or an array; HetmarlError when ``r_best <= r_random`` (no scale to measure on).
    """
    out = (np.asarray(r, dtype=np.float64) - r_random) / _span(r_random, r_best)
    return float(out) if out.ndim == 0 else out


class RandomTeam(torch.nn.Module):
    """Uniform random actions over the whole normalised range [-1, 1], ignoring the observation."""

    def __init__(self, act_dim: int, generator: torch.Generator):
        super().__init__()
        self.act_dim, self.generator = act_dim, generator

    def forward(self, obs: torch.Tensor):
        shape = (*obs.shape[:-1], self.act_dim)
        # Returned as the "mean" so that ``collect(deterministic=True)`` plays it as the action.
        action = 2 * torch.rand(shape, generator=self.generator, device=obs.device) - 1
        return action, torch.zeros_like(action), torch.zeros(shape[:-1], device=obs.device)


def random_team_reward(env_cfg: EnvConfig, episodes: int, seed: int = EVAL_SEED, device: str = "cpu") -> tuple[float, float]:
    """(mean, std) per-agent episode return of a random team on the episodes ``evaluate`` plays."""
    # Seeded exactly like evaluate(): the same initial states. Noise is irrelevant to a team
    # that ignores its observations, so it is off.
    from hetmarl.evaluate import play

    generator = torch.Generator(device=device).manual_seed(seed)
    quiet = dataclasses.replace(env_cfg, obs_noise=0.0)
    stats = play(quiet, lambda env: RandomTeam(env.act_dim, generator), episodes, seed, True, device)
    returns = stats.returns.mean(-1)
    return float(returns.mean()), float(returns.std()) if len(returns) > 1 else 0.0


@dataclass
class NoiseSweep:
    scenario: str
    levels: list[float]
    rows: list[dict]
    """One dict per (run, level) with the keys of ``COLUMNS``."""
    r_random: float
    r_best: float
    best_run: str
    """The run whose noise-free reward defines 1."""
    normalisable: bool = True
    """False when no run beat the random team (only with ``strict=False``)."""


def _check_same_env(run_dirs, configs) -> None:
    """Normalising across runs needs one environment (training noise may differ; it is replaced)."""
    key = lambda c: (c.env.kwargs, c.env.max_steps)
    for run_dir, cfg in zip(run_dirs, configs):
        if key(cfg) != key(configs[0]):
            raise HetmarlError(
                f"{str(run_dir)!r} has env kwargs {cfg.env.kwargs} and max_steps {cfg.env.max_steps} but {str(run_dirs[0])!r} "
                f"has {configs[0].env.kwargs} and {configs[0].env.max_steps}; a sweep needs runs of one environment"
            )


def noise_sweep(
    run_dirs,
    levels,
    episodes: int = 100,
    checkpoint: str = "last",
    seed: int = EVAL_SEED,
    device: str = "cpu",
    progress: bool = False,
    strict: bool = True,
) -> NoiseSweep:
    """Evaluate every run at every noise level and normalise (see the module docstring).

    ``strict=False``: when no run beats the random team there is no scale to normalise on; the
    normalised columns are then NaN (``NoiseSweep.normalisable`` is False) instead of an error.
    """
    from hetmarl.analysis import common_scenario

    run_dirs = [str(d) for d in run_dirs]
    levels = [float(s) for s in levels]
    if not levels or any(not (s >= 0 and math.isfinite(s)) for s in levels):
        raise HetmarlError(f"noise levels {levels} must be a non-empty list of finite numbers >= 0")
    if episodes < 1:
        raise HetmarlError(f"--episodes {episodes} is out of range; it must be >= 1")
    # Load everything first: a bad run fails in a second, not after an hour of evaluations.
    configs = [load_run(d, checkpoint)[0] for d in run_dirs]
    scenario = common_scenario(run_dirs, configs)
    _check_same_env(run_dirs, configs)

    grid = [(d, s) for d in run_dirs for s in levels]
    grid += [(d, 0.0) for d in run_dirs if 0.0 not in levels]  # the reference needs noise 0
    results = {}
    for d, s in tqdm(grid, desc="noise-sweep", unit="eval", disable=not progress, leave=False):
        results[d, s] = evaluate(d, episodes, s, True, checkpoint, seed, device)
    best_run = max(run_dirs, key=lambda d: results[d, 0.0]["reward_mean"])
    r_best = results[best_run, 0.0]["reward_mean"]
    r_random, _ = random_team_reward(configs[0].env, episodes, seed, device)
    normalisable = r_best > r_random
    if strict or normalisable:
        span = _span(r_random, r_best)  # raises when the best run is no better than random
    else:
        span = math.nan

    rows = []
    for d, cfg in zip(run_dirs, configs):
        for s in levels:
            r = results[d, s]
            rows.append(
                {
                    "run": d,
                    "model": cfg.model.name,
                    "scenario": scenario,
                    "noise": s,
                    "reward_mean": r["reward_mean"],
                    "reward_std": r["reward_std"],
                    "success": r["success"],
                    "normalised_mean": normalise(r["reward_mean"], r_random, r_best) if normalisable else math.nan,
                    "normalised_std": r["reward_std"] / span,
                    "episodes": r["episodes"],
                }
            )
    return NoiseSweep(scenario, levels, rows, r_random, r_best, best_run, normalisable)


def model_curves(sweep: NoiseSweep) -> dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Per model: (noise, mean, std) of the normalised reward over all episodes of all its runs.

    Each run plays the same seeded episodes, so the mean is the mean over runs; the std pools the
    runs' episodes (within-run spread plus the spread between runs), exactly as if all episodes
    had been one sample.
    """
    curves = {}
    for model in dict.fromkeys(r["model"] for r in sweep.rows):
        mean, std = [], []
        for s in sweep.levels:
            rs = [r for r in sweep.rows if r["model"] == model and r["noise"] == s]
            n = np.array([r["episodes"] for r in rs], dtype=np.float64)
            m = np.array([r["normalised_mean"] for r in rs])
            sd = np.array([r["normalised_std"] for r in rs])
            total = (n * m).sum() / n.sum()
            ss = ((n - 1) * sd**2).sum() + (n * (m - total) ** 2).sum()  # sum of squared deviations
            mean.append(total)
            std.append(math.sqrt(ss / (n.sum() - 1)) if n.sum() > 1 else 0.0)
        curves[model] = (np.array(sweep.levels), np.array(mean), np.array(std))
    return curves


def write_csv(sweep: NoiseSweep, path: str | Path) -> Path:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=COLUMNS, lineterminator="\n")
    w.writeheader()
    for r in sweep.rows:
        w.writerow({k: "" if r[k] is None else r[k] for k in COLUMNS})
    atomic_write_text(Path(path), buf.getvalue())
    return Path(path)
