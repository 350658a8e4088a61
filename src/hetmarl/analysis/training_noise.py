"""Resilience to training noise (paper Fig. 7): success after training against training noise.

The success of a run after training is the mean ``rollout/success`` of its last ``window``
iterations (the training success rate, as the paper reports it), read from metrics.csv.
"""

from __future__ import annotations

import math
import statistics
from pathlib import Path

from hetmarl.errors import HetmarlError
from hetmarl.evaluate import load_run
from hetmarl.logger import read_metrics


def final_mean(run_dir: str | Path, key: str, window: int = 5) -> float | None:
    """Mean of a metrics.csv column over the last ``window`` iterations; None when the run has none."""
    rows = read_metrics(Path(run_dir) / "metrics.csv")
    values = [r[key] for r in rows[-window:] if key in r and not math.isnan(r[key])]
    return sum(values) / len(values) if values else None


def final_success(run_dir: str | Path, window: int = 5) -> float:
    value = final_mean(run_dir, "rollout/success", window)
    if value is None:
        raise HetmarlError(f"run {str(run_dir)!r} has no success metric (its scenario defines none)")
    return value


def success_by_noise(run_dirs: list[str | Path], window: int = 5) -> list[dict]:
    """Rows (model, obs_noise, success_mean, success_std, runs), sorted by model and noise."""
    groups: dict[tuple[str, float], list[float]] = {}
    scenarios = set()
    for run in run_dirs:
        cfg, _, _ = load_run(run)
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


def plot_success_by_noise(rows: list[dict], out: str | Path) -> Path:
    from hetmarl.plots import model_color, new_figure, save_figure

    fig, axes = new_figure(1, 1, (5, 3.4))
    ax = axes[0, 0]
    for model in sorted({r["model"] for r in rows}):
        pts = [r for r in rows if r["model"] == model]
        x = [r["obs_noise"] for r in pts]
        y = [r["success_mean"] for r in pts]
        e = [r["success_std"] for r in pts]
        ax.errorbar(x, y, yerr=e, marker="o", capsize=3, label=model, color=model_color(model))
    ax.set_xlabel("training observation noise (uniform ±σ)")
    ax.set_ylabel("success after training")
    ax.set_ylim(-0.05, 1.05)
    ax.legend()
    return save_figure(fig, out)
