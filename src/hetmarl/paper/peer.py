"""The peer's result on a report's tasks: what ``benchmarks/vs_peer.py`` measured beside hetmarl.

A claim whose premise fails (the team never solved the task) cannot tell a hard task from a weak
trainer. When a side-by-side run of the same scenario is on disk (``OUT/vs_peer/SCENARIO-*``, as
``vs_peer.py --out`` wrote it: ``curves.csv`` with both sides' per-iteration returns), the report
shows both sides' last returns and success, so a reader sees which of the two is at fault.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

LAST = 5
"""Iterations averaged for a side's final return: one batch's return is noisy."""


@dataclass(frozen=True)
class SideBySide:
    """Both sides of one ``vs_peer.py`` comparison, at the last iteration both reached."""

    name: str
    seeds: int
    iterations: int
    frames: int
    returns: dict[str, float]
    """``{"hetmarl" | "peer": mean return per agent over the last LAST iterations and the seeds}``."""
    success: dict[str, float]
    """Same, of the success rate (NaN where the scenario has none)."""


def read_side_by_side(folder: Path) -> SideBySide | None:
    """The comparison in ``folder`` (None: no readable curves.csv)."""
    try:
        with (folder / "curves.csv").open() as f:
            rows = list(csv.DictReader(f))
    except (OSError, csv.Error):
        return None
    curves: dict[tuple[str, str], list[dict]] = {}
    for row in rows:
        curves.setdefault((row["side"], row["seed"]), []).append(row)
    if not rows or {side for side, _ in curves} != {"hetmarl", "peer"}:
        return None
    n = min(len(c) for c in curves.values())

    def last(side: str, field: str) -> float:
        values = [float(r[field]) for (s, _), c in curves.items() if s == side for r in c[n - LAST if n > LAST else 0 : n]]
        kept = [v for v in values if not math.isnan(v)]
        return sum(kept) / len(kept) if kept else math.nan

    frames = int(float(next(iter(curves.values()))[n - 1]["frames"]))
    seeds = len({seed for _, seed in curves})
    sides = ("hetmarl", "peer")
    return SideBySide(folder.name, seeds, n, frames, {s: last(s, "reward_mean") for s in sides}, {s: last(s, "success") for s in sides})


def peer_lines(out_root: Path, scenarios: list[str]) -> list[str]:
    """One line per comparison of a report's scenarios found under ``out_root/vs_peer``."""
    lines = []
    for scenario in scenarios:
        for folder in sorted((out_root / "vs_peer").glob(f"{scenario}-*")):
            found = read_side_by_side(folder)
            if found is None:
                continue
            success = ""
            if not math.isnan(found.success["hetmarl"]):
                success = f"; success hetmarl {found.success['hetmarl']:.2f}, peer {found.success['peer']:.2f}"
            lines.append(
                f"- `{found.name}` ({found.seeds} seed{'s' * (found.seeds != 1)}, {found.iterations} iterations = "
                f"{found.frames / 1e6:.2f} M frames): return of the last {LAST} iterations hetmarl {found.returns['hetmarl']:.2f}, "
                f"BenchMARL {found.returns['peer']:.2f}{success} ([summary](../../vs_peer/{found.name}/summary.md))"
            )
    return lines
