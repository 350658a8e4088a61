"""Figures of the analyses (Agg backend, no display) and the training-curve data behind them.

Figures are built on ``matplotlib.figure.Figure`` with an Agg canvas rather than pyplot, so
nothing here touches pyplot's global state or needs a display, and they are written atomically.
Each model keeps one colour across all figures.
"""

from __future__ import annotations

import io
import zlib
from pathlib import Path

import numpy as np

from hetmarl.analysis.deployment import Deployment
from hetmarl.analysis.snd import SNDResult
from hetmarl.analysis.training_curves import Curve
from hetmarl.analysis.typing_diagnosis import TypingDiagnosis
from hetmarl.checkpoint import atomic_write_bytes
from hetmarl.errors import HetmarlError

FIGURE_FORMATS = (".png", ".pdf", ".svg")


def check_figure_path(out: str | Path) -> Path:
    out = Path(out)
    if out.suffix.lower() not in FIGURE_FORMATS:
        raise HetmarlError(f"--out {str(out)!r}: a figure must end in {', '.join(FIGURE_FORMATS)}")
    return out


# One colour per model family in every figure, whatever else is plotted and in what order.
MODEL_COLORS = {"gppo": "C0", "hetgppo": "C1", "ippo": "C2", "gppo-index": "C3", "mappo": "C4"}
OTHER_COLORS = ("C5", "C6", "C7", "C8", "C9")


def model_color(name: str) -> str:
    """The family's fixed colour; another name gets one of the rest, chosen by a stable hash."""
    if name in MODEL_COLORS:
        return MODEL_COLORS[name]
    return OTHER_COLORS[zlib.crc32(name.encode()) % len(OTHER_COLORS)]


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


# --------------------------------------------------------------------------- deployment (Fig. 8)
def plot_deployments(deployments: list[Deployment], out: str | Path, seconds: float = 60.0) -> Path:
    """One panel per (model, conditions): completion over time of every run."""
    models = sorted({d.model for d in deployments})
    conds = list(dict.fromkeys(d.conditions.name for d in deployments))
    fig, axes = new_figure(len(conds), len(models), (4.2 * len(models), 3.0 * len(conds)))
    for d in deployments:
        ax = axes[conds.index(d.conditions.name)][models.index(d.model)]
        for row in d.completion:
            ax.plot(d.times, row, lw=0.9, alpha=0.6, color=model_color(d.model))
        ax.set_title(
            f"{d.model}, {d.conditions.name}: {d.completed_within(seconds)}/{len(d.completed_at)} within {seconds:.0f} s", fontsize=9
        )
        ax.set_xlabel("time [s]")
        ax.set_ylim(-0.5, 1.05)
    for row in axes:
        row[0].set_ylabel("task completion")
    return save_figure(fig, out)


# --------------------------------------------------------------------------- training noise (Fig. 7)
def plot_success_by_noise(rows: list[dict], out: str | Path) -> Path:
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


# --------------------------------------------------------------------------- heterogeneity (SND, typing)
def plot_snd(result: SNDResult, out: str | Path) -> Path:
    """Heatmap of the pairwise distances d(i, j) behind a run's SND."""
    d = np.asarray(result.matrix, dtype=np.float64)
    n = len(d)
    fig, axes = new_figure(1, 1, (1.2 * n + 2.6, 1.0 * n + 1.8))
    ax = axes[0, 0]
    image = ax.imshow(d, cmap="viridis", vmin=0.0, vmax=max(float(d.max()), 1e-12))
    for i in range(n):
        for j in range(n):
            ax.text(j, i, f"{d[i, j]:.3g}", ha="center", va="center", fontsize=8, color="w" if d[i, j] < 0.6 * d.max() else "k")
    ax.set(xticks=range(n), yticks=range(n), xlabel="agent j", ylabel="agent i")
    ax.set_title(f"{result.model} on {result.scenario}: SND {result.value:.4f}", fontsize=9)
    fig.colorbar(image, ax=ax, label="d(i, j): mean W2, team of copies of i vs of j")
    fig.text(0.5, -0.02, f"{Path(result.run).name}, {result.observations} team observations", ha="center", va="top", fontsize=8)
    return save_figure(fig, out)


def plot_typing(result: TypingDiagnosis, out: str | Path) -> Path:
    """Three panels: SND beside apparent heterogeneity, the swap test, role flips against noise."""
    fig, axes = new_figure(1, 3, (13.5, 3.8))
    color = model_color(result.model)
    ax = axes[0, 0]
    ax.bar(["SND\n(same input)", "apparent\n(own input)"], [result.snd, result.apparent], color=[color, "0.6"])
    ax.set_ylabel("mean W2 over pairs")
    ax.set_title(result.reading().split(":")[-1].strip(), fontsize=9)

    ax = axes[0, 1]
    x = np.arange(len(result.returns))
    ax.bar(x - 0.2, result.returns, 0.4, color=color, label="unswapped")
    ax.bar(x + 0.2, result.swapped_returns, 0.4, color="0.6", label=f"agents {result.swap_agents[0]}, {result.swap_agents[1]} swapped")
    ax.set(xticks=x, xticklabels=[f"agent {k}" for k in x], ylabel=f"return from step {result.swap_step}")
    title = "swap test"
    if result.success is not None and result.swapped_success is not None:
        title += f": success {result.success:.2f} -> {result.swapped_success:.2f}"
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=7)

    ax = axes[0, 2]
    if result.flips is not None:
        ax.plot(result.levels, result.flips, marker="o", color=color, label="role flips")
    ax.set(xlabel="observation noise s (U(-s, s))", ylabel="fraction of steps with a role flip", ylim=(-0.02, 1.02))
    twin = ax.twinx()
    twin.plot(result.levels, result.noisy_returns, marker=".", ls="--", color="0.4", label="return")
    twin.set_ylabel("per-agent episode return (dashed)")
    ax.set_title("role flips under noise" if result.flips is not None else "role flips: skipped (team too large)", fontsize=9)
    fig.suptitle(f"{result.model} on {result.scenario} ({Path(result.run).name}): typing diagnosis", fontsize=10)
    return save_figure(fig, out)
