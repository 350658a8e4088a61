"""Per-iteration metrics: ``metrics.csv`` (one row per iteration) and TensorBoard events."""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path

from hetmarl.checkpoint import atomic_write_text


def read_metrics(path: str | Path) -> list[dict[str, float]]:
    """Rows of a metrics.csv as dicts of floats (empty cells become NaN)."""
    with open(path, newline="") as f:
        return [{k: (float(v) if v != "" else math.nan) for k, v in row.items()} for row in csv.DictReader(f)]


class MetricsLogger:
    def __init__(self, run_dir: Path, resume_iteration: int | None = None, tensorboard: bool = True):
        self.path = Path(run_dir) / "metrics.csv"
        self.columns: list[str] | None = None
        if resume_iteration is not None and self.path.is_file():
            # Keep exactly the rows the checkpoint knows about; later ones are recomputed.
            rows = [r for r in read_metrics(self.path) if r["iteration"] <= resume_iteration]
            self.columns = list(rows[0]) if rows else None
            atomic_write_text(self.path, self._render(rows) if rows else "")
        elif resume_iteration is None:
            atomic_write_text(self.path, "")
        self.writer = None
        if tensorboard:
            from torch.utils.tensorboard import SummaryWriter

            purge = resume_iteration + 1 if resume_iteration is not None else None
            self.writer = SummaryWriter(log_dir=str(Path(run_dir) / "tensorboard"), purge_step=purge)

    def _render(self, rows: list[dict]) -> str:
        buf = io.StringIO()
        w = csv.DictWriter(buf, fieldnames=self.columns, extrasaction="ignore", lineterminator="\n")
        w.writeheader()
        for r in rows:
            r = {**r, "iteration": int(r["iteration"])}
            w.writerow({k: _fmt(r.get(k, math.nan)) for k in self.columns})
        return buf.getvalue()

    def log(self, iteration: int, metrics: dict[str, float]) -> None:
        row = {"iteration": iteration, **metrics}
        new_file = self.columns is None
        if new_file:
            self.columns = list(row)
        with open(self.path, "a", newline="") as f:
            w = csv.DictWriter(f, fieldnames=self.columns, extrasaction="ignore", lineterminator="\n")
            if new_file:
                w.writeheader()
            w.writerow({k: _fmt(row.get(k, math.nan)) for k in self.columns})
        if self.writer is not None:
            for k, v in metrics.items():
                if isinstance(v, (int, float)) and math.isfinite(v):
                    self.writer.add_scalar(k, v, iteration)
            self.writer.flush()

    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()


def _fmt(v) -> str:
    if isinstance(v, float):
        return "" if math.isnan(v) else repr(v)
    return str(v)
