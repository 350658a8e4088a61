"""``hetmarl vector-field | noise-sweep | plot-training | deploy | plot-training-noise``: studying
trained runs (the paper's §6-§7 evidence).

The work is done by ``hetmarl.analysis`` (the data) and ``hetmarl.plots`` (the figures); these
handlers check the output path first (so a typo fails before minutes of evaluation), call them
and report.
"""

from __future__ import annotations

import json
from pathlib import Path


def _vector_field(args) -> int:
    from hetmarl.analysis import vector_fields
    from hetmarl.plots import check_figure_path, plot_vector_fields

    out = check_figure_path(args.out)
    results = vector_fields(args.run_dirs, noise=args.noise, grid=args.grid, vmax=args.vmax, checkpoint=args.checkpoint)
    plot_vector_fields(results, out, args.noise)
    if args.json:
        print(json.dumps({"out": str(out), "runs": [r.summary() for r in results]}))
        return 0
    for r in results:
        returns = ", ".join(f"noise {t.noise:g}: {t.reward:.2f}" for t in r.traces)
        print(f"{r.model} {r.run}: asymmetry {r.asymmetry:.4f} (0 = symmetric about v1 = v2), rollout return {returns}")
    print(f"wrote {out}")
    return 0


def _noise_sweep(args) -> int:
    from hetmarl.analysis.noise_sweep import model_curves, noise_sweep, parse_levels, write_csv
    from hetmarl.plots import check_figure_path, plot_noise_sweep

    out = check_figure_path(args.out)
    levels = parse_levels(args.levels)
    sweep = noise_sweep(
        args.run_dirs,
        levels,
        args.episodes,
        args.checkpoint,
        device=args.device,
        progress=not args.no_progress,
        deterministic=args.deterministic,
    )
    csv_path = write_csv(sweep, out.with_suffix(".csv"))
    plot_noise_sweep(sweep, out)
    print(
        f"{sweep.scenario}: r_random {sweep.r_random:.3f} (normalised 0, uniform-random team), r_ref {sweep.r_ref:.3f} "
        f"(normalised 1, {sweep.reference}); policy actions {sweep.actions}"
    )
    for model, (x, mean, std) in model_curves(sweep).items():
        print(f"{model}: normalised {mean[0]:.3f} ± {std[0]:.3f} at noise {x[0]:g}, {mean[-1]:.3f} ± {std[-1]:.3f} at noise {x[-1]:g}")
    print(f"wrote {out} and {csv_path}")
    return 0


def _plot_training(args) -> int:
    from hetmarl.analysis import run_config
    from hetmarl.analysis.training_curves import training_curves
    from hetmarl.plots import check_figure_path, plot_training

    out = check_figure_path(args.out)
    curves = training_curves(args.run_dirs, args.metric, args.x)
    plot_training(curves, out, args.metric, args.x, run_config(args.run_dirs[0]).env.scenario)
    for model, c in curves.items():
        print(f"{model}: {len(c.runs)} run(s), {len(c.x)} common iterations, last {args.metric} {c.mean[-1]:.3f} ± {c.std[-1]:.3f}")
    print(f"wrote {out}")
    return 0


def _deploy(args) -> int:
    from hetmarl.analysis.deployment import IDEAL, STAND_IN, Conditions, deploy
    from hetmarl.plots import plot_deployments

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
    from hetmarl.analysis.training_noise import success_by_noise
    from hetmarl.plots import plot_success_by_noise

    rows = success_by_noise(args.run_dirs, args.window)
    for r in rows:
        print(f"{r['model']:8s} noise {r['obs_noise']:.2f}: success {r['success_mean']:.2f} ± {r['success_std']:.2f} ({r['runs']} runs)")
    print(f"wrote {plot_success_by_noise(rows, args.out)}")
    return 0


def add_commands(sub) -> None:
    v = sub.add_parser("vector-field", help="policy of a 2-agent team as a vector field over (v1, v2) (paper Fig. 3)")
    v.add_argument("run_dirs", nargs="+", metavar="RUN_DIR", help="2-agent runs of one scenario (e.g. het_mass)")
    v.add_argument("--noise", type=float, default=0.3, help="deployment noise of the second row's rollout (default 0.3)")
    v.add_argument("--grid", type=int, default=21, help="grid points per velocity axis (default 21)")
    v.add_argument("--vmax", type=float, help="grid spans [-vmax, vmax] (default: what the rollouts reach)")
    v.add_argument("--checkpoint", default="last", help="last, best or a checkpoint file")
    v.add_argument("--out", default="vector_field.png", help="figure file (.png, .pdf, .svg)")
    v.add_argument("--json", action="store_true", help="one JSON object on stdout")
    v.set_defaults(func=_vector_field)

    n = sub.add_parser("noise-sweep", help="normalised reward against deployment noise, per model (paper Fig. 5)")
    n.add_argument("run_dirs", nargs="+", metavar="RUN_DIR", help="runs of one scenario")
    n.add_argument("--levels", required=True, metavar="START:STOP:N", help="N noise levels from START to STOP, e.g. 0:2:50")
    n.add_argument("--episodes", type=int, default=100, help="evaluation episodes per run and level (default 100)")
    n.add_argument("--checkpoint", default="last", help="last, best or a checkpoint file")
    n.add_argument("--device", default="cpu", choices=["cpu", "cuda"])
    n.add_argument("--out", default="noise_sweep.png", help="figure file; the CSV is written next to it (same name, .csv)")
    n.add_argument(
        "--deterministic", action="store_true", help="play the policies' mean actions (default: sample them, as the authors did)"
    )
    n.add_argument("--no-progress", action="store_true", help="no progress bar")
    n.set_defaults(func=_noise_sweep)

    t = sub.add_parser("plot-training", help="training curves, mean ± std across runs per model (paper Fig. 4b, 6b)")
    t.add_argument("run_dirs", nargs="+", metavar="RUN_DIR", help="runs of one scenario")
    t.add_argument("--metric", choices=["reward", "success"], default="reward")
    t.add_argument("--x", choices=["iterations", "frames"], default="iterations")
    t.add_argument("--out", default="training.png", help="figure file (.png, .pdf, .svg)")
    t.set_defaults(func=_plot_training)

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
