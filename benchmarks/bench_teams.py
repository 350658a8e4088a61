"""Iteration time against team size: the dense and the sparse neighbour form side by side.

    python benchmarks/bench_teams.py [--sizes 8 16 32 64] [--repeats 3] [--model hetgppo]
                                     [--envs 8] [--steps 20] [--comm-range 0.5] [--set key=value ...]

On navigation (``env.kwargs.n_agents`` = each size, ``env.comm_range`` 0.5, its registered spawn
density of 1 agent per m²), for each team size it builds one trainer per form
(``model.neighbours=dense`` and ``sparse``, K = ``model.max_neighbours``, 8 by default) from the
same seed, runs one untimed warm-up iteration of each, then ``--repeats`` iterations of each,
alternating, so that both see the same machine load. It prints the medians of the collection
and the update and their sum, and the ratio sparse / dense.

The iterations are deliberately small, so that the whole run fits in minutes on a shared 2-core
machine: ``--envs`` 8 environments of ``--steps`` 20-step episodes (160 team steps per iteration),
minibatches of half of that, 2 epochs (4 gradient steps), the update on ``--update-threads`` 1
thread and collection on 1. Collection is mostly VMAS's own time, the same for both forms (the
simulator step of navigation grows with the team: lidars and pairwise collisions); the update
is where the forms differ. With the same seed and no agent having more than K agents in range,
both forms compute the same numbers, so the two trainers see the same data; the line "in range"
says how many agents each one had in range at the first reset (mean and max).
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

import torch

from hetmarl.machine import describe
from hetmarl.models.gnn import neighbourhood
from hetmarl.presets import resolve_config
from hetmarl.training import Trainer

FORMS = ("dense", "sparse")


def trainer_for(size: int, form: str, args: argparse.Namespace) -> Trainer:
    overrides = [
        f"model.name={args.model}",
        f"model.neighbours={form}",
        f"env.kwargs.n_agents={size}",
        f"env.comm_range={args.comm_range}",
        f"env.max_steps={args.steps}",
        f"ppo.batch_size={args.envs * args.steps}",
        f"ppo.minibatch_size={args.envs * args.steps // 2}",
        "ppo.epochs=2",
        "train.threads=1",
        f"train.update_threads={args.update_threads}",
        *args.set,
    ]
    return Trainer(resolve_config("navigation", "fast", overrides=overrides))


def in_range(trainer: Trainer) -> tuple[float, int]:
    """Mean and max over agents and environments of the agents in range at the first reset."""
    env = trainer.env
    env.seed(trainer.cfg.train.seed)
    count = neighbourhood(env.positions(env.reset()), env.cfg.comm_range).sum(-1)
    return float(count.float().mean()), int(count.max())


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--sizes", nargs="+", type=int, default=[8, 16, 32, 64])
    ap.add_argument("--repeats", type=int, default=3, help="timed iterations per form and size")
    ap.add_argument("--model", default="hetgppo")
    ap.add_argument("--envs", type=int, default=8, help="environments per iteration")
    ap.add_argument("--steps", type=int, default=20, help="episode length (one episode per environment and iteration)")
    ap.add_argument("--comm-range", type=float, default=0.5)
    ap.add_argument("--update-threads", type=int, default=1)
    ap.add_argument("--set", nargs="*", default=[], help="config overrides of every measurement")
    args = ap.parse_args()
    torch.set_num_threads(1)
    print(f"machine: {describe()}, load average {os.getloadavg()[0]:.1f} at the start")
    first = trainer_for(args.sizes[0], "dense", args).cfg
    print(
        f"navigation, {args.model}, comm_range {args.comm_range}, K = model.max_neighbours = {first.model.max_neighbours}, "
        f"hidden {first.model.hidden}; per iteration {args.envs} envs x {args.steps} steps, minibatch "
        f"{first.ppo.minibatch_size}, {first.ppo.epochs} epochs; collection on 1 thread, update on {args.update_threads}; "
        f"medians of {args.repeats} iterations after 1 warm-up"
    )
    print("| agents | in range (mean / max) | dense: total (collection + update) | sparse: the same | sparse / dense (total, update) |")
    print("|---|---|---|---|---|")
    for size in args.sizes:
        t = time.perf_counter()
        trainers = {form: trainer_for(size, form, args) for form in FORMS}
        mean, most = in_range(trainers["dense"])
        for trainer in trainers.values():
            trainer.run_iteration()
        times: dict[str, list[tuple[float, float]]] = {form: [] for form in FORMS}
        for _ in range(args.repeats):
            for form, trainer in trainers.items():  # alternate, so both see the same load
                m = trainer.run_iteration()
                times[form].append((m["time/collect_s"], m["time/update_s"]))
        med = {form: [statistics.median(x) for x in zip(*times[form])] for form in FORMS}
        cells = [f"{sum(med[f]):.2f} s ({med[f][0]:.2f} + {med[f][1]:.2f})" for f in FORMS]
        total = sum(med["sparse"]) / sum(med["dense"])
        update = med["sparse"][1] / med["dense"][1]
        print(f"| {size} | {mean:.1f} / {most} | {cells[0]} | {cells[1]} | {total:.2f}, {update:.2f} |", flush=True)
        print(f"  ({size} agents measured in {time.perf_counter() - t:.0f} s)", flush=True)


if __name__ == "__main__":
    main()
