"""Collection time of one batch against the rollout length (``ppo.rollout_steps``).

    python benchmarks/bench_segments.py [--scenario give_way] [--preset fast] [--steps 500 100 50]
                                        [--model hetgppo] [--repeats 2]
                                        [--segment-episodes 1] [--physics exact unmodified]

For each T the same number of frames (the preset's batch) is collected from ``batch / T``
environments running T steps, as the trainer does with ``ppo.rollout_steps=T`` (T = the episode
length is the default, whole episodes), by the trainer's own collector. Every T is measured in
turn in one process, so the ratios are side by side.
Prints the median collection time and its ratio to the first setup, and for T shorter than an
episode the warm-up that starts each segment staggered (``staggered_start``, once per
``segment_episodes * episode / T`` iterations) and the collection time per iteration with it
amortised. ``--physics exact unmodified`` times each setup also with VMAS's step as VMAS ships
it, without the exact speed-ups every TeamEnv applies (envs/physics.py).
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch

from hetmarl.machine import describe
from hetmarl.presets import resolve_config
from hetmarl.training import Trainer


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--scenario", default="give_way")
    ap.add_argument("--preset", default="fast")
    ap.add_argument("--model", default="hetgppo")
    ap.add_argument("--steps", type=int, nargs="+", default=[500, 100, 50], help="rollout lengths T to compare")
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--segment-episodes", type=int, default=1, help="ppo.segment_episodes: episodes per warm-up")
    ap.add_argument("--physics", nargs="+", choices=["exact", "unmodified"], default=["exact"], help="with or without envs/physics.py")
    args = ap.parse_args()
    torch.set_num_threads(1)
    cfg = resolve_config(args.scenario, args.preset, overrides=[f"model.name={args.model}"])
    episode, batch = cfg.env.episode_steps, cfg.ppo.batch_size
    print(f"machine: {describe()}; 1 thread")
    print(f"{args.scenario} ({args.preset} preset), {args.model}: {batch} frames per batch, episodes of {episode} steps")
    setups = {}
    for steps in args.steps:
        for physics in args.physics:
            extra = [f"model.name={args.model}", f"ppo.segment_episodes={args.segment_episodes}"]
            if steps < episode:
                extra.append(f"ppo.rollout_steps={steps}")
            trainer = Trainer(resolve_config(args.scenario, args.preset, overrides=extra))
            if physics == "unmodified":  # drop the world's override: World.step calls VMAS's own method again
                vars(trainer.env.env.world).pop("_apply_friction_force")
            setups[steps, physics] = (trainer, [], [])
    for r in range(args.repeats):
        for (steps, _), (trainer, times, warmups) in setups.items():  # in turn: every setup sees the same load
            collector, model, segment = trainer.collector, trainer.model.eval(), steps < episode
            collector.load_state_dict({}, model)  # at the start of a segment
            trainer.env.seed(r)
            sampler = torch.Generator().manual_seed(r)
            t = time.perf_counter()  # from a seeded reset: the warm-up (if any) and a first rollout
            collector.collect(model, sampler, r)
            first_rollout = time.perf_counter() - t
            if segment:  # a rollout that goes on from the last one, as the segment's others do
                t = time.perf_counter()
                collector.collect(model, sampler, r)
                times.append(time.perf_counter() - t)
                warmups.append(first_rollout - times[-1])
            else:
                times.append(first_rollout)
    first = statistics.median(next(iter(setups.values()))[1])
    for (steps, physics), (trainer, times, warmups) in setups.items():
        t = statistics.median(times)
        envs = trainer.env.num_envs
        label = "" if args.physics == ["exact"] else f", {physics:10s}"
        line = f"  T = {steps:4d}{label}: {envs:5d} envs, collection {t:6.2f} s, ratio {t / first:.2f}"
        if steps < episode:
            w = statistics.median(warmups)
            per_iteration = t + w / (args.segment_episodes * episode // steps)
            line += f"; warm-up {w:5.1f} s per segment, with it {per_iteration:5.2f} s an iteration, ratio {per_iteration / first:.2f}"
        print(line)


if __name__ == "__main__":
    main()
