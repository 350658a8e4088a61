"""Learning curves of hetmarl and peer trainings: reading, summary statistics and plots.

Shared by the benchmarks that put trainings side by side (``vs_peer.py``, ``preset_choice.py``):
a ``Curve`` is one training's per-iteration frames, return, success, wall time and entropy, read
from hetmarl's ``metrics.csv`` or from the CSV that ``peer_benchmarl.py`` writes.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path


@dataclass
class Curve:
    """One training's per-iteration record."""

    frames: list[int]
    reward: list[float]
    success: list[float]
    wall_s: list[float]
    entropy: list[float]
    """The policy's Gaussian before the tanh (NaN where a peer's CSV predates the column)."""

    @property
    def elapsed(self) -> list[float]:
        total, out = 0.0, []
        for w in self.wall_s:
            total += w
            out.append(total)
        return out


def number(text: str) -> float:
    return float(text) if text not in ("", "nan") else math.nan


def read_hetmarl(run: Path) -> Curve:
    with (run / "metrics.csv").open() as f:
        rows = list(csv.DictReader(f))
    return Curve(
        frames=[int(float(r["time/frames"])) for r in rows],
        reward=[number(r["rollout/reward_mean"]) for r in rows],
        success=[number(r["rollout/success"]) for r in rows],
        wall_s=[float(r["time/collect_s"]) + float(r["time/update_s"]) for r in rows],
        entropy=[number(r["train/entropy"]) for r in rows],
    )


def read_peer(path: Path) -> Curve:
    with path.open() as f:
        rows = list(csv.DictReader(f))
    return Curve(
        frames=[int(r["frames"]) for r in rows],
        reward=[number(r["reward_mean"]) for r in rows],
        success=[number(r["success"]) for r in rows],
        wall_s=[float(r["wall_s"]) for r in rows],
        entropy=[number(r.get("entropy", "")) for r in rows],
    )


def nanmean(values: list[float]) -> float:
    kept = [v for v in values if not math.isnan(v)]
    return sum(kept) / len(kept) if kept else math.nan


def median(values: list[float]) -> float:
    s = sorted(values)
    return (s[len(s) // 2] + s[(len(s) - 1) // 2]) / 2 if s else math.nan


def time_to(curve: Curve, target: float, window: int = 3) -> float:
    """Wall seconds until the mean return of ``window`` consecutive iterations first reaches
    ``target`` (NaN: never)."""
    elapsed = curve.elapsed
    for i in range(window - 1, len(curve.reward)):
        if nanmean(curve.reward[i - window + 1 : i + 1]) >= target:
            return elapsed[i]
    return math.nan


def plot_curves(lines: list[tuple[str | None, str | None, Curve]], time_label: str, y_label: str, title: str, path: Path) -> None:
    """Return against frames (left) and against wall time (right), one line per (label, colour, curve)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for label, color, c in lines:
        axes[0].plot([f / 1e6 for f in c.frames], c.reward, color=color, alpha=0.8, label=label)
        axes[1].plot([t / 60 for t in c.elapsed], c.reward, color=color, alpha=0.8, label=label)
    axes[0].set_xlabel("frames (M)")
    axes[1].set_xlabel(time_label)
    for ax in axes:
        ax.set_ylabel(y_label)
        ax.legend()
        ax.grid(alpha=0.3)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
