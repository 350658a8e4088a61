"""Iterations, frames and minutes (with seconds) until a run's batch success rate first reaches a threshold.

    python benchmarks/time_to_success.py RUN [RUN ...] [--success 0.9] [--window 10]

Reads each run's metrics.csv (nothing is trained). For each run it prints the model, the seed,
the first iteration whose ``rollout/success`` reaches ``--success`` with the frames and the
training wall time (``time/elapsed_s``: collection and updates) at that iteration, the best
success of the run, and the mean success of its last ``--window`` iterations, so a run that
reached the threshold once and fell back is visible as such. Then, per model, how many runs
reached it and the median iteration and minutes over all of its runs, a run that did not
reach it counting as slower than every run that did (so the median is "not reached" when half
or more did not), and the median over those that reached it.

Wall times are what the run measured while it trained, on whatever else shared the machine.
"""

from __future__ import annotations

import argparse
import math
import statistics
import sys

from hetmarl.errors import HetmarlError
from hetmarl.paper.figures import first_reaching
from hetmarl.rundir import RunDir, open_runs


def summary(run: RunDir, threshold: float, window: int) -> dict:
    rows = run.metrics()
    every = [r.get("rollout/success", math.nan) for r in rows]  # NaN: no episode ended
    at = first_reaching(range(len(rows)), every, threshold)
    hit = None if at is None else rows[at]
    success = [v for v in every if not math.isnan(v)]
    return {
        "run": str(run.path),
        "model": run.config.model.name,
        "seed": run.config.train.seed,
        "iterations": len(rows),
        "at": None if hit is None else int(hit["iteration"]),
        "frames": None if hit is None else hit["time/frames"],
        "minutes": None if hit is None else hit["time/elapsed_s"] / 60,
        "best": max(success) if success else math.nan,
        "last": statistics.fmean(success[-window:]) if success else math.nan,
    }


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("runs", nargs="+", help="run directories")
    parser.add_argument("--success", type=float, default=0.9, help="success threshold (default 0.9)")
    parser.add_argument("--window", type=int, default=10, help="iterations in the final mean (default 10)")
    args = parser.parse_args(argv)
    try:
        rows = [summary(run, args.success, args.window) for run in open_runs(args.runs)]
    except HetmarlError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2

    print(f"success >= {args.success}: first iteration, frames and training minutes; best; mean of the last {args.window}")
    for r in sorted(rows, key=lambda r: (r["model"], r["seed"])):
        reached = (
            f"iteration {r['at']:4d}  {r['frames'] / 1e6:5.2f} M frames  {r['minutes']:6.1f} min ({r['minutes'] * 60:4.0f} s)"
            if r["at"] is not None
            else f"not within {r['iterations']} iterations".ljust(44)
        )
        print(f"{r['model']:8s} seed {r['seed']:<3d} {reached}  best {r['best']:.2f}  last {r['last']:.2f}  {r['run']}")
    for model in sorted({r["model"] for r in rows}):
        mine = [r for r in rows if r["model"] == model]
        hits = [r for r in mine if r["at"] is not None]
        if hits:
            minutes = statistics.median(r["minutes"] for r in hits)
            print(
                f"{model}: {len(hits)} of {len(mine)} runs reached it; over all runs the median is "
                f"{median_over_all(mine)}; over those that reached it, iteration "
                f"{statistics.median(r['at'] for r in hits):.0f} and {minutes:.1f} min ({minutes * 60:.0f} s)"
            )
        else:
            print(f"{model}: 0 of {len(mine)} runs reached it")
    return 0


def median_over_all(runs: list[dict]) -> str:
    """The median run by time to reach the threshold, a run that never did ranking last; "not
    reached" when that median run did not (for an even count, the upper of the two middle runs)."""
    ranked = sorted(runs, key=lambda r: (r["at"] is None, r["minutes"] if r["at"] is not None else 0.0))
    middle = ranked[len(ranked) // 2]
    return (
        "not reached"
        if middle["at"] is None
        else f"iteration {middle['at']}, {middle['minutes']:.1f} min = {60 * middle['minutes']:.0f} s (seed {middle['seed']})"
    )


if __name__ == "__main__":
    raise SystemExit(main())
