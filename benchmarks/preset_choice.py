"""Which preset learns a scenario soonest: learning per frame and per second, side by side.

    python benchmarks/preset_choice.py SCENARIO [--model hetgppo|gppo] [--seed 0]
                                       [--variants fast paper ...] [--minutes 30] [--iterations N]
                                       [--success 0.9] [--set KEY=VALUE ...] [--out DIR] [--summary-only]

Each variant is a preset, optionally with a few config keys changed (``VARIANTS`` below): the
paper's batch (``paper``), the fast preset's (``fast``), each with the default model (width 128,
relu), and each with a narrow model (``-narrow``: width 48, tanh); ``fast-fp32`` is the fast
preset with its update in float32 where the default (auto) picks bf16. The variants train at the same
time, two at a time, one thread each, so that their wall times are measured under the same load. Each stops after ``--minutes`` of wall time
(an interrupt: the run checkpoints and stops cleanly), after ``--iterations``, or when its batch
success held ``--success`` for three iterations where the scenario has a success signal.

It prints, per variant: iterations, frames and training seconds (collection and updates, as the
run measured them); the iteration, frames and seconds at which the batch success first held
``--success`` for three iterations (``train.stop_at_success``'s rule); the batch return at common
frame and wall-time budgets; and the final policy's evaluation (mean actions, no noise, 200
episodes over the scenario's resets). It writes ``summary.md``, ``curves.csv`` and
``curves.png`` to ``--out``.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import signal
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import yaml

from curves import Curve, nanmean, plot_curves, read_hetmarl
from hetmarl.envs.registry import spec_for
from hetmarl.machine import describe
from hetmarl.paper.preset_comparison import WINDOW, first_held
from vs_peer import evaluate_run

ROOT = Path(__file__).resolve().parent.parent

VARIANTS: dict[str, tuple[str, list[str]]] = {
    "fast": ("fast", []),
    "paper": ("paper", []),
    "fast-narrow": ("fast", ["model.hidden=48", "model.activation=tanh"]),
    "paper-narrow": ("paper", ["model.hidden=48", "model.activation=tanh"]),
    "fast-fp32": ("fast", ["train.precision=fp32"]),
}
"""Name: (preset, config keys on top)."""


def described(run_dir: Path) -> str:
    """A run's batch and model, read from its own config.yaml (what it trained, whatever the
    variant's name meant when it ran)."""
    cfg = yaml.safe_load((run_dir / "config.yaml").read_text())
    ppo, model = cfg["ppo"], cfg["model"]
    return (
        f"{cfg.get('preset', '?')}: batch {ppo['batch_size']:,}, {ppo['epochs']} × {ppo['minibatch_size']:,}, "
        f"lr {ppo['lr']:g}; width {model['hidden']}, {model['activation']}; update in {cfg['train'].get('precision', 'fp32')}"
    )


def train_variant(args, name: str, out: Path) -> Curve:
    """One variant's training, stopped by time, iterations or success; its per-iteration record."""
    preset, keys = VARIANTS[name]
    run_dir = out / name
    overrides = [*keys, *args.set, f"train.seed={args.seed}", "train.update_threads=1", "train.threads=1", "train.device=cpu"]
    if args.success is not None and spec_for(args.scenario).success:
        overrides.append(f"train.stop_at_success={args.success}")
    cmd = [sys.executable, "-m", "hetmarl", "train", args.scenario, "--model", args.model, "--preset", preset]
    cmd += ["--iterations", str(args.iterations), "--out", str(run_dir), "--overwrite", "--no-progress"]
    for o in overrides:
        cmd += ["--set", o]
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    with (out / f"{name}.log").open("w") as log:
        proc = subprocess.Popen(cmd, env=env, stdout=log, stderr=subprocess.STDOUT)
        try:
            proc.wait(timeout=args.minutes * 60)
        except subprocess.TimeoutExpired:
            proc.send_signal(signal.SIGINT)  # hetmarl checkpoints the last iteration and stops
            proc.wait()
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
    if proc.returncode not in (0, 130):
        raise SystemExit(f"{name}: training failed with exit status {proc.returncode}; see {out / name}.log")
    evaluate_run(run_dir, out / f"{name}.eval.json", env)
    return read_hetmarl(run_dir)


def mean_before(curve: Curve, axis: list[float], budget: float, width: int = WINDOW) -> float:
    """Mean batch return of the ``width`` iterations up to the last one within ``budget``."""
    last = max((i for i, x in enumerate(axis) if x <= budget), default=None)
    return math.nan if last is None else nanmean(curve.reward[max(0, last - width + 1) : last + 1])


def summarise(args, curves: dict[str, Curve], out: Path) -> str:
    has_success = not all(math.isnan(s) for c in curves.values() for s in c.success)
    lines = [
        f"# Presets side by side: `{args.model}` on {args.scenario}, seed {args.seed}",
        "",
        f"Command: `python benchmarks/preset_choice.py {' '.join(a for a in sys.argv[1:] if a != '--summary-only')}`",
        f"Machine: {describe()}. Variants trained two at a time, one thread each; seconds are the runs' own "
        "training time (collection and updates).",
        "",
        "| variant | preset: batch, passes × minibatch, lr; model | iterations | frames | seconds |"
        + (f" success ≥ {args.success} {WINDOW} iterations in a row, by (iteration, frames, seconds) |" if has_success else "")
        + " final evaluation |",
        "|---|---|---|---|---|" + ("---|" if has_success else "") + "---|",
    ]
    for name, c in curves.items():
        row = f"| {name} | {described(out / name)} | {len(c.reward)} | {c.frames[-1]:,} | {c.elapsed[-1]:.0f} |"
        if has_success:
            at = first_held(c.success, args.success) if args.success is not None else None
            row += " not reached |" if at is None else f" {at + 1}, {c.frames[at]:,}, {c.elapsed[at]:.0f} |"
        path = out / f"{name}.eval.json"
        if path.exists():
            e = json.loads(path.read_text())
            success = "" if e.get("success") is None else f", success {e['success']:.2f}"
            row += f" return {e['reward_mean']:.3f}{success} |"
        else:
            row += " – |"
        lines.append(row)
    for label, axis_of, budgets in (
        ("frames", lambda c: [float(f) for f in c.frames], frame_budgets(curves)),
        ("seconds", lambda c: c.elapsed, time_budgets(curves)),
    ):
        lines += ["", f"Batch return per agent (mean of the {WINDOW} iterations up to each budget of {label}):", ""]
        lines.append(f"| {label} | " + " | ".join(curves) + " |")
        lines.append("|---|" + "---|" * len(curves))
        for b in budgets:
            values = " | ".join(f"{mean_before(c, axis_of(c), b):.3f}" for c in curves.values())
            lines.append(f"| {b:,.0f} | {values} |")
    text = "\n".join(lines) + "\n"
    (out / "summary.md").write_text(text)
    with (out / "curves.csv").open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["variant", "iteration", "frames", "reward_mean", "success", "elapsed_s"])
        for name, c in curves.items():
            for i in range(len(c.reward)):
                w.writerow([name, i + 1, c.frames[i], c.reward[i], c.success[i], f"{c.elapsed[i]:.2f}"])
    plot(args, curves, out)
    return text


def frame_budgets(curves: dict[str, Curve]) -> list[float]:
    """Five budgets up to the frames every variant reached."""
    common = min(c.frames[-1] for c in curves.values())
    return [common * k / 5 for k in range(1, 6)]


def time_budgets(curves: dict[str, Curve]) -> list[float]:
    """Five budgets up to the training seconds every variant reached."""
    common = min(c.elapsed[-1] for c in curves.values())
    return [common * k / 5 for k in range(1, 6)]


def plot(args, curves: dict[str, Curve], out: Path) -> None:
    lines = [(name, None, c) for name, c in curves.items()]
    plot_curves(
        lines,
        "training time (min, one thread each)",
        "batch return per agent",
        f"{args.scenario}: {args.model}, presets side by side",
        out / "curves.png",
    )


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scenario")
    parser.add_argument("--model", default="hetgppo", choices=("hetgppo", "gppo"))
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--variants", nargs="+", default=["fast", "paper"], help=f"{', '.join(VARIANTS)}; with --summary-only, any run under --out"
    )
    parser.add_argument("--minutes", type=float, default=30.0, help="wall time each variant may train")
    parser.add_argument("--iterations", type=int, default=300)
    parser.add_argument("--success", type=float, default=0.9, help="stop a run once its batch success held this")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="a config key for every variant")
    parser.add_argument("--out", type=Path, default=None, help="default: runs/preset_choice/SCENARIO-MODEL-TIME")
    parser.add_argument("--parallel", type=int, default=2, help="variants trained at once (one core each)")
    parser.add_argument("--summary-only", action="store_true", help="summarise the runs already in --out")
    args = parser.parse_args()
    out = args.out or ROOT / "runs" / "preset_choice" / f"{args.scenario}-{args.model}-{time.strftime('%Y%m%d-%H%M%S')}"
    out.mkdir(parents=True, exist_ok=True)
    unknown = [v for v in args.variants if v not in VARIANTS]
    if unknown and not args.summary_only:
        parser.error(f"--variants {unknown[0]!r} is not a variant; choose from {', '.join(VARIANTS)}")
    if args.summary_only:
        curves = {v: read_hetmarl(out / v) for v in args.variants}
    else:
        with ThreadPoolExecutor(args.parallel) as pool:
            futures = {v: pool.submit(train_variant, args, v, out) for v in args.variants}
            curves = {v: f.result() for v, f in futures.items()}
    print(summarise(args, curves, out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
