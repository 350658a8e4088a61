"""Other presets on a report's tasks: what ``benchmarks/preset_choice.py`` measured.

A report trains with one preset. Whether a claim about iterations or frames fails because of
the task, the trainer or the preset's batch shows when the same scenario was also trained with
the other presets side by side (``OUT/presets/SCENARIO-*``, as ``preset_choice.py --out`` wrote
it: ``curves.csv`` with each variant's per-iteration record). The report then lists, per variant,
when its batch success first held the threshold and at what cost in frames and seconds; for a
scenario without a success signal (no variant's batch ever had one), its batch return over the
last ``WINDOW`` iterations, frames and seconds instead.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

from hetmarl.training import STOP_WINDOW

THRESHOLD = 0.9
WINDOW = STOP_WINDOW
"""Iterations in a row whose batch success must reach ``THRESHOLD`` (``train.stop_at_success``'s rule)."""


@dataclass(frozen=True)
class VariantRecord:
    """One variant's training in a ``preset_choice.py`` comparison."""

    variant: str
    iterations: int
    frames: int
    seconds: float
    solved_at: int | None
    """The iteration ending the first ``WINDOW`` in a row of success >= ``THRESHOLD`` (None: never)."""
    solved_frames: int | None
    solved_seconds: float | None
    has_success: bool
    """Some iteration's batch had a success rate (a scenario without a success signal has none)."""
    last_return: float
    """The mean batch return per agent of the last ``WINDOW`` iterations."""


def _number(text: str) -> float:
    return float(text) if text not in ("", "nan") else math.nan


def read_comparison(folder: Path) -> list[VariantRecord]:
    """The variants in ``folder`` (empty: no readable curves.csv)."""
    try:
        with (folder / "curves.csv").open() as f:
            rows = list(csv.DictReader(f))
        by_variant: dict[str, list[dict]] = {}
        for row in rows:
            by_variant.setdefault(row["variant"], []).append(row)
        return [_record(name, rs) for name, rs in by_variant.items()]
    except (OSError, csv.Error, KeyError, ValueError):
        return []


def first_held(success: list[float], threshold: float = THRESHOLD) -> int | None:
    """Index of the iteration ending the first ``WINDOW`` in a row of success >= ``threshold``
    (NaN, no episode ended, breaks a run; None: never)."""
    for i in range(WINDOW - 1, len(success)):
        if all(not math.isnan(s) and s >= threshold for s in success[i - WINDOW + 1 : i + 1]):
            return i
    return None


def _record(name: str, rows: list[dict]) -> VariantRecord:
    success = [_number(r["success"]) for r in rows]
    at = first_held(success)
    last = rows[-1]
    returns = [_number(r["reward_mean"]) for r in rows[-WINDOW:]]
    return VariantRecord(
        variant=name,
        iterations=int(last["iteration"]),
        frames=int(float(last["frames"])),
        seconds=float(last["elapsed_s"]),
        solved_at=None if at is None else int(rows[at]["iteration"]),
        solved_frames=None if at is None else int(float(rows[at]["frames"])),
        solved_seconds=None if at is None else float(rows[at]["elapsed_s"]),
        has_success=any(not math.isnan(x) for x in success),
        last_return=sum(returns) / len(returns),
    )


def preset_lines(out_root: Path, scenarios: list[str]) -> list[str]:
    """One line per comparison of a report's scenarios found under ``out_root/presets``."""
    lines = []
    for scenario in scenarios:
        for folder in sorted((out_root / "presets").glob(f"{scenario}-*")):
            records = read_comparison(folder)
            if not records:
                continue
            if any(r.has_success for r in records):
                heading = f"success ≥ {THRESHOLD} for {WINDOW} iterations in a row"
                parts = [_when_solved(r) for r in records]
            else:
                heading = f"no success signal; batch return of the last {WINDOW} iterations"
                parts = [f"{r.variant} {r.last_return:.2f} at iteration {r.iterations} ({_cost(r)})" for r in records]
            lines.append(f"- `{folder.name}`, {heading}: " + "; ".join(parts) + f" ([summary](../../presets/{folder.name}/summary.md))")
    return lines


def _when_solved(r: VariantRecord) -> str:
    if r.solved_at is None or r.solved_frames is None or r.solved_seconds is None:
        return f"{r.variant} not within {r.iterations} iterations ({_cost(r)})"
    return f"{r.variant} at iteration {r.solved_at} ({r.solved_frames / 1e6:.2f} M frames, {r.solved_seconds:.0f} s)"


def _cost(r: VariantRecord) -> str:
    return f"{r.frames / 1e6:.2f} M frames, {r.seconds:.0f} s"
