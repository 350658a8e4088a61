"""Training curves (paper Fig. 4b, 6b): per model, mean ± std across runs of a metrics.csv column,
on the iterations all of a model's runs have. ``hetmarl.plots.plot_training`` draws them."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hetmarl.analysis.runs import common_scenario
from hetmarl.envs import spec_for
from hetmarl.errors import HetmarlError
from hetmarl.rundir import RunDir

METRICS = {"reward": "rollout/reward_mean", "success": "rollout/success"}
X_AXES = {"iterations": "iteration", "frames": "time/frames"}


@dataclass
class Curve:
    model: str
    runs: list[str]
    x: np.ndarray
    """Iterations, or frames (mean over the runs at each iteration)."""
    mean: np.ndarray
    std: np.ndarray
    """Sample std across runs (0 for a single run)."""


def training_curves(run_dirs, metric: str = "reward", x: str = "iterations") -> dict[str, Curve]:
    """Per model (cfg.model.name): mean ± std across runs of a metric, on the iterations all runs have."""
    if metric not in METRICS or x not in X_AXES:
        raise HetmarlError(f"metric {metric!r} / x {x!r}: choose metric from {', '.join(METRICS)} and x from {', '.join(X_AXES)}")
    run_dirs = [str(d) for d in run_dirs]
    runs_on_disk = [RunDir(d) for d in run_dirs]
    configs = [r.config for r in runs_on_disk]
    scenario = common_scenario(run_dirs, configs)
    if metric == "success" and spec_for(scenario).success is None:
        raise HetmarlError(f"--metric success: scenario {scenario} defines no success; use --metric reward")
    groups: dict[str, list[tuple[str, dict]]] = {}
    for d, run, cfg in zip(run_dirs, runs_on_disk, configs):
        rows = run.metrics()
        if not rows:
            raise HetmarlError(f"{d!r} has no training metrics (metrics.csv is missing or empty)")
        groups.setdefault(cfg.model.name, []).append((d, {int(r["iteration"]): r for r in rows}))
    curves = {}
    for model, runs in groups.items():
        common = sorted(set.intersection(*(set(by_iter) for _, by_iter in runs)))
        if not common:
            raise HetmarlError(f"the {model} runs share no iteration: {', '.join(d for d, _ in runs)}")
        values = np.array([[by_iter[i][METRICS[metric]] for i in common] for _, by_iter in runs])
        xs = np.array([[by_iter[i][X_AXES[x]] for i in common] for _, by_iter in runs]).mean(0)
        std = values.std(0, ddof=1) if len(runs) > 1 else np.zeros(len(common))
        curves[model] = Curve(model, [d for d, _ in runs], xs, values.mean(0), std)
    return curves
