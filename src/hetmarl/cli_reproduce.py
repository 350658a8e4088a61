"""``hetmarl reproduce``, ``hetmarl deploy`` and ``hetmarl plot-training-noise``."""

from __future__ import annotations

from pathlib import Path


def _reproduce(args) -> int:
    from hetmarl.reproduce import reproduce

    report = reproduce(args.name, args.scale, args.out, args.workers, args.ray)
    print(f"wrote {report}")
    return 0


def _deploy(args) -> int:
    from hetmarl.analysis.deployment import IDEAL, STAND_IN, Conditions, deploy, plot_deployments

    real = Conditions("real-like", delay_steps=args.delay, vel_noise=args.vel_noise, obs_noise=args.obs_noise)
    results = [
        deploy(run, c, runs=args.runs, seconds=args.seconds, checkpoint=args.checkpoint) for c in (IDEAL, real) for run in args.run_dirs
    ]
    for d in results:
        done, total = d.completed_within(args.seconds), len(d.completed_at)
        print(f"{d.model} {d.run} {d.conditions.name}: {done}/{total} runs (separate resets) completed within {args.seconds:.0f} s")
    out = plot_deployments(results, args.out, args.seconds)
    print(f"completion: the authors' measure (x only, thresholds at ±2); real-like conditions: {STAND_IN}")
    print(f"wrote {out}")
    return 0


def _plot_training_noise(args) -> int:
    from hetmarl.analysis.training_noise import plot_success_by_noise, success_by_noise

    rows = success_by_noise(args.run_dirs, args.window)
    for r in rows:
        print(f"{r['model']:8s} noise {r['obs_noise']:.2f}: success {r['success_mean']:.2f} ± {r['success_std']:.2f} ({r['runs']} runs)")
    print(f"wrote {plot_success_by_noise(rows, args.out)}")
    return 0


def add_reproduce_commands(sub) -> None:
    from hetmarl.reproduce import FIGURES, SCALES

    r = sub.add_parser("reproduce", help="train, evaluate and plot one figure of the paper, with a report")
    r.add_argument("name", choices=list(FIGURES))
    r.add_argument("--scale", choices=SCALES, default="quick", help="smoke (seconds), quick (laptop), paper (full)")
    r.add_argument("--out", default="reproduce", help="output root (default reproduce/SCALE/NAME)")
    r.add_argument("--workers", type=int, help="local training processes (default: the usable cores)")
    r.add_argument("--ray", help="local | auto | ADDRESS: train on Ray instead of local processes")
    r.set_defaults(func=_reproduce)

    d = sub.add_parser("deploy", help="give_way under real-world-like conditions vs ideal (paper Fig. 8)")
    d.add_argument("run_dirs", nargs="+")
    d.add_argument("--runs", type=int, default=10)
    d.add_argument("--seconds", type=float, default=60.0)
    d.add_argument("--delay", type=int, default=2, help="control delay in 50 ms steps")
    d.add_argument("--vel-noise", type=float, default=0.15, help="U(-s, s) noise on velocity estimates")
    d.add_argument("--obs-noise", type=float, default=0.0)
    d.add_argument("--checkpoint", default="last")
    d.add_argument("--out", default="deployment.png")
    d.set_defaults(func=_deploy)

    t = sub.add_parser("plot-training-noise", help="success after training against training noise (paper Fig. 7)")
    t.add_argument("run_dirs", nargs="+", type=Path)
    t.add_argument("--window", type=int, default=5, help="last iterations averaged")
    t.add_argument("--out", default="training_noise.png")
    t.set_defaults(func=_plot_training_noise)
