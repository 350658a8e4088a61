"""Deployment-noise sweep: normalised reward of trained teams against observation noise (paper Fig. 5).

Every run is evaluated (``hetmarl.evaluate.evaluate``, the same seeded episodes at every level)
under U(-s, s) noise on every observation component, for each level s. Actions are **sampled**
from the policy by default, as the authors' resilience script did (exploration on);
``deterministic=True`` plays the mean action instead. Rewards are normalised by one fixed map:

    normalised = (r - r_random) / (r_ref - r_random)

0 is a uniform-random team and 1 the scenario's scripted reference team
(``hetmarl.analysis.references``), both played without noise on the same episodes; the map does
not depend on the runs compared. Scenarios without a script fall back to 1 = the best noise-free
run among those compared (``NoiseSweep.reference`` says which map was used). Standard deviations
scale by the same ``1 / (r_ref - r_random)``.
"""

from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from hetmarl.analysis.references import random_team_reward, reference_reward
from hetmarl.analysis.runs import common_scenario
from hetmarl.checkpoint import atomic_write_text
from hetmarl.errors import HetmarlError
from hetmarl.evaluate import EVAL_SEED, evaluate, load_run

COLUMNS = (
    "run", "model", "scenario", "noise", "reward_mean", "reward_std", "success", "normalised_mean", "normalised_std", "episodes",
    "actions", "reference", "r_random", "r_ref",
)  # fmt: skip
"""The last four are the same on every row: they make each CSV say how it was measured."""
BEST_RUN = "best noise-free run among those compared (no script for this scenario)"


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


def _span(r_random: float, r_ref: float) -> float:
    span = r_ref - r_random
    if not span > 0:
        raise HetmarlError(
            f"cannot normalise: the reference team's reward {r_ref:.4g} is not above the random team's {r_random:.4g}; "
            "train the runs longer or compare other runs"
        )
    return span


def normalise(r, r_random: float, r_ref: float):
    """``(r - r_random) / (r_ref - r_random)``: 1 = the reference team, 0 = the random team.

    ``r`` a number or an array; HetmarlError when ``r_ref <= r_random`` (no scale to measure on).
    """
    out = (np.asarray(r, dtype=np.float64) - r_random) / _span(r_random, r_ref)
    return float(out) if out.ndim == 0 else out


@dataclass
class NoiseSweep:
    scenario: str
    levels: list[float]
    rows: list[dict]
    """One dict per (run, level) with the keys of ``COLUMNS``."""
    r_random: float
    r_ref: float
    reference: str
    """What defines 1: a script (``script: ...``) or, without one, the best noise-free run."""
    deterministic: bool = False
    """True: mean actions; False: actions sampled from the policy (the authors' way)."""
    normalisable: bool = True
    """False when the reference did not beat the random team (only with ``strict=False``)."""

    @property
    def actions(self) -> str:
        return "mean" if self.deterministic else "sampled"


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
    deterministic: bool = False,
) -> NoiseSweep:
    """Evaluate every run at every noise level and normalise (see the module docstring).

    ``strict=False``: when the reference does not beat the random team there is no scale to
    normalise on; the normalised columns are then NaN (``NoiseSweep.normalisable`` is False)
    instead of an error.
    """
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

    scripted = reference_reward(configs[0].env, episodes, seed, device)
    grid = [(d, s) for d in run_dirs for s in levels]
    if scripted is None:
        grid += [(d, 0.0) for d in run_dirs if 0.0 not in levels]  # the fallback reference needs noise 0
    results = {}
    for d, s in tqdm(grid, desc="noise-sweep", unit="eval", disable=not progress, leave=False):
        results[d, s] = evaluate(d, episodes, s, deterministic, checkpoint, seed, device)
    if scripted is not None:
        r_ref, reference = scripted
    else:
        best_run = max(run_dirs, key=lambda d: results[d, 0.0]["reward_mean"])
        r_ref, reference = results[best_run, 0.0]["reward_mean"], f"{BEST_RUN}: {best_run}"
    r_random, _ = random_team_reward(configs[0].env, episodes, seed, device)
    normalisable = r_ref > r_random
    span = _span(r_random, r_ref) if strict or normalisable else math.nan  # raises when strict and unnormalisable
    actions = "mean" if deterministic else "sampled"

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
                    "normalised_mean": normalise(r["reward_mean"], r_random, r_ref) if normalisable else math.nan,
                    "normalised_std": r["reward_std"] / span,
                    "episodes": r["episodes"],
                    "actions": actions,
                    "reference": reference,
                    "r_random": r_random,
                    "r_ref": r_ref,
                }
            )
    return NoiseSweep(scenario, levels, rows, r_random, r_ref, reference, deterministic, normalisable)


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
