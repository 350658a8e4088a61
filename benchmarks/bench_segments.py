"""Collection time of one batch against the rollout length (``ppo.rollout_steps``).

    python benchmarks/bench_segments.py [--scenario give_way] [--preset fast] [--steps 500 100 50]
                                        [--model hetgppo] [--repeats 2] [--segment-episodes 1]

For each T the same number of frames (the preset's batch) is collected from ``batch / T``
environments running T steps, as the trainer does with ``ppo.rollout_steps=T`` (T = the episode
length is the default, whole episodes). The lengths are measured in turn in one process, so the
ratios are side by side. Prints the median collection time and its ratio to the first T, and for
T shorter than an episode the warm-up that starts each segment staggered (``staggered_start``,
once per ``segment_episodes * episode / T`` iterations) and the collection time per iteration
with it amortised.
"""

from __future__ import annotations

import argparse
import platform
import statistics
import time

import torch

from hetmarl.envs import TeamEnv
from hetmarl.models import build_model
from hetmarl.ppo import collect_segment, staggered_start
from hetmarl.presets import resolve_config


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--scenario", default="give_way")
    ap.add_argument("--preset", default="fast")
    ap.add_argument("--model", default="hetgppo")
    ap.add_argument("--steps", type=int, nargs="+", default=[500, 100, 50], help="rollout lengths T to compare")
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--segment-episodes", type=int, default=1, help="ppo.segment_episodes: episodes per warm-up")
    args = ap.parse_args()
    torch.set_num_threads(1)
    cfg = resolve_config(args.scenario, args.preset, overrides=[f"model.name={args.model}"])
    episode, batch = cfg.env.episode_steps, cfg.ppo.batch_size
    print(f"machine: {platform.processor() or platform.machine()}, torch {torch.__version__}, 1 thread")
    print(f"{args.scenario} ({args.preset} preset), {args.model}: {batch} frames per batch, episodes of {episode} steps")
    setups = {}
    for steps in args.steps:
        env = TeamEnv(cfg.env, max(1, batch // steps))
        setups[steps] = (env, build_model(cfg.model, env).eval(), [], [])
    for _ in range(args.repeats):
        for steps, (env, model, times, warmups) in setups.items():  # in turn: every T sees the same load
            sampler = torch.Generator().manual_seed(0)
            t = time.perf_counter()
            carry = staggered_start(env, model, steps, episode // steps, sampler) if steps < episode else None
            warmups.append(time.perf_counter() - t)
            t = time.perf_counter()
            collect_segment(env, model, steps, sampler, carry=carry, time_limit=episode, continues=steps < episode)
            times.append(time.perf_counter() - t)
    first = statistics.median(setups[args.steps[0]][2])
    for steps, (env, _, times, warmups) in setups.items():
        t, w = statistics.median(times), statistics.median(warmups)
        line = f"  T = {steps:4d}: {env.num_envs:5d} envs, collection {t:6.1f} s, ratio {t / first:.2f}"
        if steps < episode:
            per_iteration = t + w / (args.segment_episodes * episode // steps)
            line += f"; warm-up {w:5.1f} s per segment, with it {per_iteration:5.1f} s an iteration, ratio {per_iteration / first:.2f}"
        print(line)


if __name__ == "__main__":
    main()
