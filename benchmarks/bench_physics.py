"""The simulator's step with and without the exact speed-ups (envs/physics.py, envs/unpaid_collisions.py),
per scenario.

    python benchmarks/bench_physics.py [--scenarios give_way navigation ...] [--envs 120 300]
                                       [--steps 100] [--repeats 5] [--set key=value ...]

For every scenario and number of environments, two TeamEnvs of the same seed: one as VMAS ships
its step (``exact_speedups=False``), one as every TeamEnv of the trainer runs it. Random
in-range actions; the two alternate, ``--repeats`` rounds of ``--steps`` steps each, so that the
ratio is side by side. Prints the median milliseconds per step of each, their ratio, how many of
the world's entities can neither move nor rotate, and for how many of those VMAS computes a
friction force (the work that is skipped: only worlds with friction have any). The passage
scenarios also skip their contact distances when contacts cost nothing (joint_passage's default).
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch

from hetmarl.envs import SCENARIOS, TeamEnv
from hetmarl.machine import describe
from hetmarl.presets import resolve_config


def ms_per_step(env: TeamEnv, steps: int, generator: torch.Generator) -> float:
    actions = torch.empty(env.num_envs, env.n_agents, env.act_dim)
    t = time.perf_counter()
    for _ in range(steps):
        env.step(actions.uniform_(-1, 1, generator=generator))
    return 1000 * (time.perf_counter() - t) / steps


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--scenarios", nargs="+", default=list(SCENARIOS))
    ap.add_argument("--envs", type=int, nargs="+", default=[120, 300])
    ap.add_argument("--steps", type=int, default=100)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--set", nargs="*", default=[], help="config overrides (e.g. env.kwargs.n_agents=16)")
    args = ap.parse_args()
    torch.set_num_threads(1)
    print(f"machine: {describe()}; 1 thread")
    for name in args.scenarios:
        cfg = resolve_config(name, overrides=args.set).env
        for n in args.envs:
            envs = {speedups: TeamEnv(cfg, n, seed=0, exact_speedups=speedups) for speedups in (False, True)}
            world = envs[True].env.world
            fixed = [e for e in world.entities if not (e.movable or e.rotatable)]
            # VMAS computes friction only where the world or the entity has some: that work is what is skipped.
            rubbing = sum(
                e.linear_friction is not None or e.angular_friction is not None or world._linear_friction > 0 or world._angular_friction > 0
                for e in fixed
            )
            times: dict[bool, list[float]] = {False: [], True: []}
            for r in range(args.repeats + 1):  # the first round warms up
                for speedups, env in envs.items():
                    env.seed(r)
                    env.reset()
                    elapsed = ms_per_step(env, args.steps, torch.Generator().manual_seed(r))
                    if r > 0:
                        times[speedups].append(elapsed)
            plain, fast = statistics.median(times[False]), statistics.median(times[True])
            print(
                f"  {name:20s} {n:5d} envs, {len(fixed):3d} of {len(world.entities):3d} entities fixed ({rubbing} with friction): "
                f"unmodified {plain:6.2f} ms/step, exact speed-ups {fast:6.2f} ms/step, ratio {fast / plain:.2f}"
            )


if __name__ == "__main__":
    main()
