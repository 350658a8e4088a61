"""``hetmarl sweep | reproduce``: experiments, grids of trainings (``hetmarl.sweeps``) and the paper's figures
(``hetmarl.paper``)."""

from __future__ import annotations

import math
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # the sweeps package imports torch: only a sweep should wait for it
    from hetmarl.sweeps import RunOutcome


def add_commands(sub) -> None:
    p = sub.add_parser("sweep", help="train a grid of runs, resumably, on local worker processes or Ray")
    p.add_argument("file", help="sweep YAML: name, scenario, preset, set, grid, seeds (see docs/sweeps.md)")
    p.add_argument("--out", help="output directory (default runs/sweeps/NAME)")
    p.add_argument("--workers", type=int, help="runs in parallel (default: usable cores)")
    p.add_argument("--ray", metavar="local|auto|ADDRESS", help="run on Ray: start it here (local) or join a cluster")
    p.set_defaults(func=_sweep)

    from hetmarl.paper.settings import FIGURE_SCENARIOS, SCALE_NAMES  # light: no torch for --help

    r = sub.add_parser("reproduce", help="train, evaluate and plot one figure of the paper, with a report")
    r.add_argument("name", choices=list(FIGURE_SCENARIOS))
    r.add_argument(
        "--scale",
        default="quick",
        metavar="|".join(SCALE_NAMES) + "|FILE.yaml",
        help="smoke (seconds), quick (laptop), cpu (hours on 2 cores, resumable), paper (full) or a scale file",
    )
    r.add_argument("--out", default="reproduce", help="output root (default reproduce/SCALE/NAME)")
    r.add_argument("--workers", type=int, help="local training processes (default: the usable cores)")
    r.add_argument("--ray", help="local | auto | ADDRESS: train on Ray instead of local processes")
    r.set_defaults(func=_reproduce)


def _sweep(args) -> int:
    from hetmarl.sweeps import default_out_dir, expand, load_sweep, run_sweep

    spec = load_sweep(args.file)
    runs = expand(spec)  # bad input fails here, before the first line of output
    out = Path(args.out) if args.out else default_out_dir(spec)
    start = time.monotonic()
    seen: list[RunOutcome] = []
    print(f"sweep {spec.name}: {len(runs)} runs in {out}", flush=True)

    def report(o: RunOutcome) -> None:
        seen.append(o)
        print(f"[{len(seen)}] {describe(o)}", flush=True)

    try:
        outcomes = run_sweep(spec, out, args.workers, args.ray, report=report)
    except KeyboardInterrupt:
        print("hetmarl: sweep interrupted; runs in flight saved their last iteration; rerun the same command to continue", file=sys.stderr)
        return 130
    counts = {s: sum(o.status == s for o in outcomes) for s in ("done", "skipped", "failed")}
    print(
        f"sweep {spec.name}: {counts['done']} done, {counts['skipped']} skipped, {counts['failed']} failed "
        f"of {len(outcomes)} runs in {time.monotonic() - start:.0f} s; summary: {out / 'summary.csv'}"
    )
    return 1 if counts["failed"] else 0


def describe(o: RunOutcome) -> str:
    if o.status == "failed":
        return f"failed   {o.run_id}: {o.error}"
    m = o.metrics
    reward = f"reward {m['rollout/reward_mean']:.3f}" if "rollout/reward_mean" in m else "no metrics"
    success = "" if math.isnan(m.get("rollout/success", math.nan)) else f"  success {m['rollout/success']:.2f}"
    tail = "(finished earlier)" if o.status == "skipped" else f"{o.wall_s:.1f} s" + (" (resumed)" if o.resumed else "")
    return f"{o.status:<8} {o.run_id}  {reward}{success}  {tail}"


def _reproduce(args) -> int:
    from hetmarl.paper import reproduce

    report = reproduce(args.name, args.scale, args.out, args.workers, args.ray)
    print(f"wrote {report}")
    return 0
