"""Figures of the analyses (Agg backend, no display) and the training-curve data behind them.

Figures are built on ``matplotlib.figure.Figure`` with an Agg canvas rather than pyplot, so
nothing here touches pyplot's global state or needs a display, and they are written atomically.
Each model keeps one colour across all figures.
"""

from __future__ import annotations

import io
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hetmarl.checkpoint import atomic_write_bytes
from hetmarl.errors import HetmarlError

FIGURE_FORMATS = (".png", ".pdf", ".svg")
METRICS = {"reward": "rollout/reward_mean", "success": "rollout/success"}
X_AXES = {"iterations": "iteration", "frames": "time/frames"}


def check_figure_path(out: str | Path) -> Path:
    out = Path(out)
    if out.suffix.lower() not in FIGURE_FORMATS:
        raise HetmarlError(f"--out {str(out)!r}: a figure must end in {', '.join(FIGURE_FORMATS)}")
    return out


def model_color(name: str) -> str:
    from hetmarl.models import MODELS

    names = list(MODELS)
    return f"C{names.index(name)}" if name in names else "C9"


def new_figure(rows: int, cols: int, size: tuple[float, float]):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=size, layout="constrained")
    FigureCanvasAgg(fig)
    return fig, fig.subplots(rows, cols, squeeze=False)


def save_figure(fig, out: str | Path) -> Path:
    out = check_figure_path(out)
    buf = io.BytesIO()
    # "tight" keeps captions placed below the axes (fig.text at y < 0) inside the file.
    fig.savefig(buf, format=out.suffix[1:].lower(), dpi=120, bbox_inches="tight")
    atomic_write_bytes(out, lambda f: f.write(buf.getvalue()))
    return out


# --------------------------------------------------------------------------- vector fields
def plot_vector_fields(results, out: str | Path, noise: float) -> Path:
    """Fig. 3: one column per run; top row without deployment noise, bottom row with it."""
    fig, axes = new_figure(2, len(results), (4.2 * len(results), 8.4))
    for col, res in enumerate(results):
        vmax = float(res.axis[-1])
        v1, v2 = np.meshgrid(res.axis, res.axis, indexing="ij")
        for row, trace in enumerate(res.traces):
            ax = axes[row, col]
            ax.quiver(v1, v2, res.field[..., 0], res.field[..., 1], color="0.55", angles="xy", pivot="mid")
            ax.plot([-vmax, vmax], [-vmax, vmax], ls=":", color="0.3", lw=0.8)  # the symmetry axis
            if trace.noise > 0:
                ax.scatter(*trace.observed.T, s=4, color="tab:red", alpha=0.25, lw=0, label="observed (noisy)")
            ax.plot(*trace.velocities.T, color="tab:red", lw=1.6, label="rollout")
            ax.plot(*trace.velocities[0], "o", color="tab:red", ms=4)
            ax.set(xlim=(-1.05 * vmax, 1.05 * vmax), ylim=(-1.05 * vmax, 1.05 * vmax), aspect="equal", xlabel="$v_1$", ylabel="$v_2$")
            when = "no noise" if trace.noise == 0 else f"noise ±{trace.noise:g}"
            ax.set_title(
                f"{res.model} ({Path(res.run).name}), {when}\nasymmetry {res.asymmetry:.3f}, return {trace.reward:.1f}", fontsize=9
            )
        axes[1, col].legend(loc="lower right", fontsize=7)
    fig.suptitle(
        f"{results[0].scenario}: team mean action [f1, f2] (gray) as a function of the observed velocities [v1, v2];\n"
        "red: rollout from v = [0, 0] (dots: what the policy observed under noise); dotted: v1 = v2",
        fontsize=10,
    )
    return save_figure(fig, out)


# --------------------------------------------------------------------------- noise sweep
def plot_noise_sweep(sweep, out: str | Path) -> Path:
    """Fig. 5: normalised reward (mean ± std over episodes) against deployment noise, per model."""
    from hetmarl.analysis.noise_sweep import model_curves

    fig, axes = new_figure(1, 1, (6.4, 4.8))
    ax = axes[0, 0]
    for model, (x, mean, std) in model_curves(sweep).items():
        runs = len({r["run"] for r in sweep.rows if r["model"] == model})
        ax.plot(x, mean, color=model_color(model), label=f"{model} ({runs} run{'s' * (runs > 1)})", marker="." if len(x) < 30 else None)
        ax.fill_between(x, mean - std, mean + std, color=model_color(model), alpha=0.2, lw=0)
    ax.axhline(1.0, color="0.6", lw=0.6, ls="--")
    ax.axhline(0.0, color="0.6", lw=0.6, ls="--")
    ax.set(xlabel="deployment noise s (observations + U(-s, s))", ylabel="normalised reward", title=sweep.scenario)
    ax.legend()
    fig.text(
        0.5,
        -0.02,
        f"normalised = (r - r_random) / (r_ref - r_random); 1 = {_short_reference(sweep.reference)} (r_ref = {sweep.r_ref:.3g}),\n"
        f"0 = uniform random actions (r_random = {sweep.r_random:.3g}), both noise-free on the same episodes. "
        f"Policy actions {sweep.actions}. Mean ± std over the episodes of all runs of a model.",
        ha="center",
        va="top",
        fontsize=8,
    )
    return save_figure(fig, out)


def _short_reference(reference: str) -> str:
    # The fallback names a run by its full path; its directory name is enough under a plot.
    head, _, run = reference.partition(": ")
    return f"{head} ({Path(run).name})" if run and not head.startswith("script") else reference


# --------------------------------------------------------------------------- training curves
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
    from hetmarl.analysis import common_scenario, run_config
    from hetmarl.envs import spec_for
    from hetmarl.logger import read_metrics

    if metric not in METRICS or x not in X_AXES:
        raise HetmarlError(f"metric {metric!r} / x {x!r}: choose metric from {', '.join(METRICS)} and x from {', '.join(X_AXES)}")
    run_dirs = [str(d) for d in run_dirs]
    configs = [run_config(d) for d in run_dirs]
    scenario = common_scenario(run_dirs, configs)
    if metric == "success" and spec_for(scenario).success is None:
        raise HetmarlError(f"--metric success: scenario {scenario} defines no success; use --metric reward")
    groups: dict[str, list[tuple[str, dict]]] = {}
    for d, cfg in zip(run_dirs, configs):
        path = Path(d) / "metrics.csv"
        rows = read_metrics(path) if path.is_file() else []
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


def plot_training(curves: dict[str, Curve], out: str | Path, metric: str, x: str, scenario: str) -> Path:
    fig, axes = new_figure(1, 1, (6.4, 4.8))
    ax = axes[0, 0]
    for model, c in curves.items():
        n = len(c.runs)
        ax.plot(c.x, c.mean, color=model_color(model), label=f"{model} ({n} run{'s' * (n > 1)})")
        ax.fill_between(c.x, c.mean - c.std, c.mean + c.std, color=model_color(model), alpha=0.2, lw=0)
    label = "training reward (per-agent episode return)" if metric == "reward" else "training success rate"
    # (training rollouts sample actions, so these are below what ``hetmarl eval`` reports)
    ax.set(xlabel=x, ylabel=label, title=f"{scenario}: mean ± std across runs")
    if metric == "success":
        ax.set_ylim(-0.02, 1.02)
    ax.legend()
    return save_figure(fig, out)
