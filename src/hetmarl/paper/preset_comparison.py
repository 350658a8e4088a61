"""Other presets on a report's tasks: what ``benchmarks/preset_choice.py`` measured.

A report trains with one preset. Whether a claim about iterations or frames fails because of
the task, the trainer or the preset's batch shows when the same scenario was also trained with
the other presets side by side (``OUT/presets/SCENARIO-*``, as ``preset_choice.py --out`` wrote
it: ``curves.csv`` with each variant's per-iteration record). The report then lists, per variant,
when its batch success first held the threshold and at what cost in frames and seconds.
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
    at = first_held([_number(r["success"]) for r in rows])
    last = rows[-1]
    return VariantRecord(
        variant=name,
        iterations=int(last["iteration"]),
        frames=int(float(last["frames"])),
        seconds=float(last["elapsed_s"]),
        solved_at=None if at is None else int(rows[at]["iteration"]),
        solved_frames=None if at is None else int(float(rows[at]["frames"])),
        solved_seconds=None if at is None else float(rows[at]["elapsed_s"]),
    )


def preset_lines(out_root: Path, scenarios: list[str]) -> list[str]:
    """One line per comparison of a report's scenarios found under ``out_root/presets``."""
    lines = []
    for scenario in scenarios:
        for folder in sorted((out_root / "presets").glob(f"{scenario}-*")):
            records = read_comparison(folder)
            if not records:
                continue
            parts = []
            for r in records:
                if r.solved_at is None or r.solved_frames is None or r.solved_seconds is None:
                    parts.append(f"{r.variant} not within {r.iterations} iterations ({r.frames / 1e6:.2f} M frames, {r.seconds:.0f} s)")
                else:
                    parts.append(f"{r.variant} at iteration {r.solved_at} ({r.solved_frames / 1e6:.2f} M frames, {r.solved_seconds:.0f} s)")
            lines.append(
                f"- `{folder.name}`, success ≥ {THRESHOLD} for {WINDOW} iterations in a row: "
                + "; ".join(parts)
                + f" ([summary](../../presets/{folder.name}/summary.md))"
            )
    return lines
