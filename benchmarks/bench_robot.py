"""Per-tick latency of the decentralised runtime: one robot's inference, and the round trip at 20 Hz.

    python benchmarks/bench_robot.py [--run RUN] [--ticks 400] [--repeats 5]

1. Inference: one robot's tick on its own (``Robot.message`` then ``Robot.act`` with the messages
   of all n-1 others), onnxruntime on one thread, timed over ``--ticks`` ticks.
2. Round trip: the plant (in this process, real time at 20 Hz, ``hetmarl sim-plant``'s code) and
   one ``hetmarl robot`` process per robot over zenoh on the loopback. The plant's log gives,
   per tick and robot, the round trip (observation published -> action received, the plant's
   clock), the robot's wait for its neighbours' messages (message sent -> last one heard) and the
   robot's inference inside its process.

Without ``--run`` it trains a 1-iteration HetGPPO give_way team (latency depends on the networks'
sizes, not on their weights). Prints the median over repeats of each repeat's median and p95.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from hetmarl.cli import main as cli
from hetmarl.deploy import load_export
from hetmarl.deploy.local import free_port
from hetmarl.deploy.plant import PlantSettings, run_plant
from hetmarl.deploy.transport import Endpoints
from hetmarl.deploy.world import SimWorld, world_config
from hetmarl.machine import describe
from hetmarl.presets import resolve_config
from hetmarl.training import train

TINY = ["train.iterations=1", "ppo.epochs=1", "ppo.batch_size=400", "ppo.minibatch_size=400", "train.update_threads=1"]


def quantiles(values: list[float]) -> tuple[float, float]:
    return float(np.median(values)), float(np.percentile(values, 95))


def inference(export: Path, run: Path, ticks: int) -> tuple[float, float]:
    manifest, robots = load_export(export)
    cfg, _ = world_config(str(run))
    obs = SimWorld(cfg, seed=0).observation()
    robot = robots[0]
    others = np.stack([robots[j].message(obs[j]) for j in range(1, len(robots))]) if manifest["communication"]["used"] else None
    times = []
    for _ in range(ticks):
        start = time.perf_counter()
        message = robot.message(obs[0])
        received = others if others is not None else np.zeros((0, len(message)), np.float32)
        robot.act(message, received)
        times.append((time.perf_counter() - start) * 1e3)
    return quantiles(times[10:])  # the first runs warm onnxruntime up


def round_trip(export: Path, run: Path, ticks: int, scratch: Path) -> dict[str, tuple[float, float]]:
    n = json.loads((export / "manifest.json").read_text())["n_agents"]
    endpoint, team = f"tcp/127.0.0.1:{free_port()}", f"bench-{os.getpid()}-{time.monotonic_ns()}"
    argv = [sys.executable, "-m", "hetmarl.deploy.robot_process", str(export), "--connect", endpoint, "--team", team]
    robots = [subprocess.Popen([*argv, "--agent", str(i)], stdout=subprocess.DEVNULL) for i in range(n)]
    log = scratch / f"{team}.jsonl"
    try:
        settings = PlantSettings(str(run), steps=ticks, rate=20.0, log=log, team=team, progress=False)
        settings.endpoints = Endpoints([endpoint], [])
        run_plant(settings)
        for p in robots:
            p.wait(30)
    finally:
        for p in robots:
            p.kill()
    rows = [json.loads(line) for line in log.read_text().splitlines()[1:-1]]
    answers = [r for row in rows[10:] for r in row["robots"] if r is not None]
    lost = sum(r is None for row in rows for r in row["robots"])
    out = {key: quantiles([r[key] / 1e3 for r in answers]) for key in ("rtt_us", "wait_us", "inference_us")}
    out["missed"] = (lost, len(rows) * n)
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--run", type=Path, help="a run directory (default: train a tiny give_way HetGPPO team)")
    p.add_argument("--ticks", type=int, default=400)
    p.add_argument("--repeats", type=int, default=5)
    args = p.parse_args()
    print(f"machine: {describe()}")
    with tempfile.TemporaryDirectory(prefix="bench-robot-") as tmp:
        scratch = Path(tmp)
        run = args.run
        if run is None:
            run = scratch / "run"
            train(resolve_config("give_way", "fast", overrides=["model.name=hetgppo", *TINY]), out=run, tensorboard=False, progress=False)
        export = scratch / "export"
        assert cli(["export", str(run), "--out", str(export)]) == 0
        infer = [inference(export, run, args.ticks) for _ in range(args.repeats)]
        trips = [round_trip(export, run, args.ticks, scratch) for _ in range(args.repeats)]
    print(f"\nmedian over {args.repeats} repeats of {args.ticks} ticks (each: median / p95, ms)")
    med, p95 = statistics.median(m for m, _ in infer), statistics.median(q for _, q in infer)
    print(f"{'inference, one robot, in process:':44s}{med:.3f} / {p95:.3f}")
    rows = (
        ("rtt_us", "round trip plant -> robot -> plant"),
        ("wait_us", "robot waits for its neighbours"),
        ("inference_us", "inference inside the robot process"),
    )
    for key, what in rows:
        med = statistics.median(t[key][0] for t in trips)
        p95 = statistics.median(t[key][1] for t in trips)
        print(f"{what + ', 20 Hz:':44s}{med:.3f} / {p95:.3f}")
    missed = [t["missed"] for t in trips]
    print(f"actions not in by the tick's end: {sum(m for m, _ in missed)} of {sum(k for _, k in missed)}")


if __name__ == "__main__":
    main()
