"""What ``train.snd_every`` costs: one SND computation beside one training iteration.

    python benchmarks/bench_snd.py [--scenario het_mass] [--preset paper] [--models gppo hetgppo]
                                   [--repeats 7] [--iterations 1] [--set key=value ...]

For each model, at the preset's batch (paper: 60 000 frames), times one training iteration
(collection + update, ``Trainer.run_iteration``, its update on every core) and then, on that
iteration's rollout, one SND computation (``hetmarl.models.diversity.snd``) on the subsample training uses
(``train.SND_OBSERVATIONS`` team observations) and on the whole batch. Medians over repeats, on
``train.threads`` threads with the model in eval mode, as training measures it.
"""

from __future__ import annotations

import argparse
import platform
import statistics
import time

import torch

from hetmarl.machine import describe
from hetmarl.models.diversity import snd, spread_sample
from hetmarl.ppo import collect
from hetmarl.presets import resolve_config
from hetmarl.threads import torch_threads
from hetmarl.training import Trainer
from hetmarl.training.trainer import SND_OBSERVATIONS


def median_seconds(repeats: int, fn, *args) -> tuple[float, float]:
    """Median wall and CPU seconds of ``fn(*args)``. CPU time (all threads of the process) is the
    steadier figure on a shared machine, where wall time also counts waiting for a core."""
    wall, cpu = [], []
    for _ in range(repeats):
        t, c = time.perf_counter(), time.process_time()
        fn(*args)
        wall.append(time.perf_counter() - t)
        cpu.append(time.process_time() - c)
    return statistics.median(wall), statistics.median(cpu)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--scenario", default="het_mass")
    ap.add_argument("--preset", default="paper")
    ap.add_argument("--models", nargs="+", default=["gppo", "hetgppo"])
    ap.add_argument("--repeats", type=int, default=7, help="SND computations timed per size")
    ap.add_argument("--iterations", type=int, default=1, help="training iterations timed per model")
    ap.add_argument("--set", nargs="*", default=[], help="config overrides")
    args = ap.parse_args()
    print(f"machine: {describe()}")

    print(f"{platform.processor() or platform.machine()}, torch {torch.__version__}, {args.scenario}, preset {args.preset}")
    print("wall / CPU seconds; SND on the training subsample and on the whole batch, on train.threads threads")
    print(f"| model | iteration | SND, {SND_OBSERVATIONS} obs | SND / iteration (CPU) | SND, whole batch | batch obs |")
    print("|---|---|---|---|---|---|")
    for name in args.models:
        cfg = resolve_config(args.scenario, args.preset, overrides=[f"model.name={name}", *args.set])
        trainer = Trainer(cfg)
        iteration = median_seconds(args.iterations, trainer.run_iteration)
        trainer.model.eval()
        with torch_threads(cfg.train.threads):  # as training measures it
            rollout, _ = collect(trainer.env, trainer.model, cfg.env.episode_steps, trainer.sampler)
            obs = rollout.obs.flatten(0, 1)
            sample = spread_sample(obs, SND_OBSERVATIONS)
            snd(trainer.model, sample)  # warm-up: first calls pay one-off allocation costs
            small = median_seconds(args.repeats, snd, trainer.model, sample)
            whole = median_seconds(max(1, args.repeats // 2), snd, trainer.model, obs)
        print(
            f"| {name} | {iteration[0]:.1f} s / {iteration[1]:.1f} s | {small[0] * 1e3:.1f} ms / {small[1] * 1e3:.1f} ms "
            f"| {small[1] / iteration[1]:.3%} | {whole[0]:.2f} s / {whole[1]:.2f} s | {len(obs)} |"
        )


if __name__ == "__main__":
    main()
