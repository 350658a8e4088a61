"""Iteration time with and without ``train.collect_ahead``, in alternating rounds.

    python benchmarks/bench_ahead.py [--scenario give_way] [--preset fast] [--iterations 10]
                                     [--rounds 2] [--set key=value ...]

A trainer collecting ahead keeps a worker busy between its iterations, so its iterations cannot
alternate with another trainer's as ``bench_speed.py --compare`` alternates them (the worker would
take a core from the other trainer). Here each round builds the default trainer, runs one
untimed iteration and ``--iterations`` timed ones, closes it, then does the same with
``train.collect_ahead=true``; rounds repeat, so that both settings see the machine's changing
speed. Each trainer takes the update threads a run would (``collection.update_threads_for``).
Prints per round the wall time per iteration, the median wait for the batch (``time/collect_s``)
and the median update, and the ratio ahead / default of every round.
"""

from __future__ import annotations

import argparse
import statistics
import time

from hetmarl.collection import update_threads_for
from hetmarl.machine import describe
from hetmarl.presets import resolve_config
from hetmarl.threads import usable_cores
from hetmarl.train import Trainer


def seconds_per_iteration(scenario: str, preset: str, overrides: list[str], iterations: int) -> tuple[float, float, float, int]:
    """(wall s per iteration, median batch wait, median update, update threads) of one trainer."""
    cfg = resolve_config(scenario, preset, overrides=overrides)
    cfg.train.update_threads = update_threads_for(cfg, usable_cores())
    trainer = Trainer(cfg)
    try:
        trainer.run_iteration()  # untimed: with collect_ahead it also starts the pipeline
        waits, updates = [], []
        t = time.perf_counter()
        for _ in range(iterations):
            metrics = trainer.run_iteration()
            waits.append(metrics["time/collect_s"])
            updates.append(metrics["time/update_s"])
        wall = (time.perf_counter() - t) / iterations
    finally:
        trainer.close()
    return wall, statistics.median(waits), statistics.median(updates), trainer.update_threads


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--scenario", default="give_way")
    ap.add_argument("--preset", default="fast")
    ap.add_argument("--iterations", type=int, default=10)
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--set", nargs="*", default=[], help="config overrides of both settings")
    args = ap.parse_args()
    print(f"machine: {describe()}")
    print(f"{args.scenario} ({args.preset} preset) {' '.join(args.set)}: {args.iterations} timed iterations per trainer")
    settings = {"default": [], "collect_ahead": ["train.collect_ahead=true"]}
    walls: dict[str, list[float]] = {name: [] for name in settings}
    for r in range(args.rounds):
        for name, extra in settings.items():
            wall, wait, update, threads = seconds_per_iteration(args.scenario, args.preset, [*args.set, *extra], args.iterations)
            walls[name].append(wall)
            parts = f"batch wait {wait:4.2f} s, update {update:4.2f} s on {threads} thread(s)"
            print(f"  round {r} {name:13s} {wall:5.2f} s an iteration ({parts})")
    ratios = [a / d for a, d in zip(walls["collect_ahead"], walls["default"])]
    print(f"  collect_ahead / default, per round: {', '.join(f'{x:.2f}' for x in ratios)}; median {statistics.median(ratios):.2f}")


if __name__ == "__main__":
    main()
