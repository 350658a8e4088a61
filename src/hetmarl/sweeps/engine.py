"""Running a sweep: every unfinished run on a backend, outcomes reported as they arrive, and the
sweep's record (``sweep.yaml``) and ``summary.csv`` in its output directory."""

from __future__ import annotations

import contextlib
import csv
import io
import json
import math
import os
from collections.abc import Callable, Iterable
from pathlib import Path

import yaml

from hetmarl.checkpoint import atomic_write_text
from hetmarl.errors import HetmarlError
from hetmarl.sweeps import backends
from hetmarl.sweeps.spec import RunOutcome, SweepSpec, default_out_dir, expand, finished_outcome, load_sweep


def run_sweep(
    spec: SweepSpec | str | Path | dict,
    out_dir: str | Path | None = None,
    workers: int | None = None,
    ray: str | None = None,
    report: Callable[[RunOutcome], None] | None = None,
) -> list[RunOutcome]:
    """Train every unfinished run of the sweep; outcomes in expansion order.

    ``workers``: parallel runs (default: the usable cores, at most the number of runs).
    ``ray``: None for local worker processes; ``local`` (start Ray here), ``auto`` or an address
    (join a cluster). ``report`` is called with each outcome as it arrives, skipped ones first.
    """
    spec = spec if isinstance(spec, SweepSpec) else load_sweep(spec)
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int) or workers < 1):
        raise HetmarlError(f"--workers {workers!r} is out of range; it must be an integer >= 1")
    if ray is not None and (not isinstance(ray, str) or not ray):
        raise HetmarlError(f"--ray {ray!r} is not valid; give local, auto or a cluster address (host:port)")
    runs = expand(spec)
    if ray is not None:
        backends.import_ray()  # a missing Ray fails before any file is written
    out = Path(out_dir if out_dir is not None else default_out_dir(spec)).resolve()  # workers may not share our cwd
    outcomes: dict[str, RunOutcome] = {}
    for run in runs:
        done = finished_outcome(run, out / run.run_id)
        if done is not None:
            outcomes[run.run_id] = done
    out.mkdir(parents=True, exist_ok=True)
    record = {**spec.to_dict(), "runs": [{"run_id": r.run_id, "params": r.params, "seed": r.seed} for r in runs]}
    atomic_write_text(out / "sweep.yaml", yaml.safe_dump(record, sort_keys=False))
    report = report or (lambda outcome: None)
    for outcome in outcomes.values():
        report(outcome)
    pending = [r for r in runs if r.run_id not in outcomes]
    if pending:
        stream = backends.run_local(pending, out, workers) if ray is None else backends.run_ray(pending, out, workers, ray)
        with contextlib.closing(stream):  # on an error here (a Ctrl-C), the backend stops its runs now
            for outcome in stream:
                outcomes[outcome.run_id] = outcome
                report(outcome)
    ordered = [outcomes[r.run_id] for r in runs]
    atomic_write_text(out / "summary.csv", summary_csv(spec, ordered, out))
    return ordered


SUMMARY_METRICS = ("rollout/reward_mean", "rollout/reward_std", "rollout/success", "time/elapsed_s")


def summary_csv(spec: SweepSpec, outcomes: Iterable[RunOutcome], out: Path | None = None) -> str:
    """One row per run. ``status`` is the run's state, done or failed: a run an earlier sweep
    finished (skipped now) is done. ``run_dir`` is relative to ``out``, the folder the summary is
    written to, so that a summary names no machine's paths and stays right when the folder moves."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    metric_columns = [m.split("/")[1] for m in SUMMARY_METRICS]
    w.writerow(["run_id", "status", "seed", *spec.grid, "iterations", "frames", *metric_columns, "error", "run_dir"])
    for o in outcomes:
        metrics = ["" if math.isnan(o.metrics.get(m, math.nan)) else o.metrics[m] for m in SUMMARY_METRICS]
        params = [json.dumps(v) if not isinstance(v, str) else v for v in o.run.params.values()]
        run_dir = os.path.relpath(o.run_dir, out) if out is not None else o.run_dir
        status = "done" if o.status == "skipped" else o.status
        w.writerow([o.run_id, status, o.run.seed, *params, o.iterations, o.frames, *metrics, o.error or "", run_dir])
    return buf.getvalue()
