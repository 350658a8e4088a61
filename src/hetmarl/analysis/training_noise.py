"""Resilience to training noise (paper Fig. 7): success after training against training noise.

The success of a run after training is the mean ``rollout/success`` of its last ``window``
iterations (the training success rate, as the paper reports it), read from metrics.csv.
"""

from __future__ import annotations

import math
import statistics
from collections.abc import Sequence
from pathlib import Path

from hetmarl.errors import HetmarlError
from hetmarl.rundir import RunDir


def final_mean(run_dir: str | Path, key: str, window: int = 5) -> float | None:
    """Mean of a metrics.csv column over the last ``window`` iterations; None when the run has none."""
    rows = RunDir(run_dir).metrics()
    values = [r[key] for r in rows[-window:] if key in r and not math.isnan(r[key])]
    return sum(values) / len(values) if values else None


def final_success(run_dir: str | Path, window: int = 5) -> float:
    # No rows at all is a metrics.csv problem, not the scenario's: say which file to look at.
    if not RunDir(run_dir).metrics():
        raise HetmarlError(f"run {str(run_dir)!r} has no training metrics (metrics.csv is missing or empty)")
    value = final_mean(run_dir, "rollout/success", window)
    if value is None:
        raise HetmarlError(f"run {str(run_dir)!r} has no success metric (its scenario defines none)")
    return value


def success_by_noise(run_dirs: Sequence[str | Path], window: int = 5) -> list[dict]:
    """Rows (model, obs_noise, success_mean, success_std, runs), sorted by model and noise."""
    groups: dict[tuple[str, float], list[float]] = {}
    scenarios = set()
    for run in run_dirs:
        cfg = RunDir(run).config
        scenarios.add(cfg.env.scenario)
        groups.setdefault((cfg.model.name, float(cfg.env.obs_noise or 0.0)), []).append(final_success(run, window))
    if len(scenarios) > 1:
        raise HetmarlError(f"runs of different scenarios cannot share one plot: {', '.join(sorted(scenarios))}")
    return [
        {
            "model": model,
            "obs_noise": noise,
            "success_mean": statistics.fmean(v),
            "success_std": statistics.pstdev(v) if len(v) > 1 else 0.0,
            "runs": len(v),
        }
        for (model, noise), v in sorted(groups.items())
    ]
