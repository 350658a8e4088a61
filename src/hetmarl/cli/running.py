"""``hetmarl train | eval | render | scenarios``: running a team."""

from __future__ import annotations

import json
import math
import sys

from hetmarl.errors import HetmarlError


def _train(args) -> int:
    from hetmarl.presets import resolve_config
    from hetmarl.training import TrainingInterrupted, train

    if args.resume:
        if args.scenario or args.config or args.set or args.model:
            raise HetmarlError("--resume continues a run with its own config.yaml; give only --iterations with it")
        cfg = None
    else:
        if not args.scenario:
            raise HetmarlError("train needs a SCENARIO (see `hetmarl scenarios`) or --resume RUN_DIR")
        overrides = list(args.set or [])
        overrides.append(f"model.name={args.model or 'hetgppo'}")
        for key, value in (("train.seed", args.seed), ("train.device", args.device), ("train.iterations", args.iterations)):
            if value is not None:
                overrides.append(f"{key}={value}")
        cfg = resolve_config(args.scenario, args.preset, args.config, overrides)
    try:
        result = train(
            cfg,
            out=args.out,
            overwrite=args.overwrite,
            resume=args.resume,
            progress=not args.no_progress,
            iterations=args.iterations if args.resume else None,
        )
    except TrainingInterrupted as stop:
        print(f"hetmarl: {stop}; continue with: hetmarl train --resume {stop.run_dir}", file=sys.stderr)
        return 130
    print(f"run directory: {result.run_dir}")
    if result.metrics:
        print(_summary(result))
    return 0


def _summary(result) -> str:
    """The run's last figures. With ``ppo.rollout_steps`` episode metrics exist only where a round of
    episodes ends, so a run stopped inside one reports the last round's, and says where it ended."""
    from hetmarl.rundir import RunDir

    m, where = result.metrics, ""
    if math.isnan(m["rollout/reward_mean"]):
        ended = [row for row in RunDir(result.run_dir).metrics() if not math.isnan(row["rollout/reward_mean"])]
        if not ended:
            return f"iterations {result.iterations}  frames {result.frames}  no episode has ended yet  wall {m['time/elapsed_s']:.0f} s"
        where = f" (episodes ending at iteration {ended[-1]['iteration']:.0f})"
        m = {**ended[-1], "time/elapsed_s": m["time/elapsed_s"]}
    success = "" if math.isnan(m["rollout/success"]) else f"  success {m['rollout/success']:.2f}"
    return (
        f"iterations {result.iterations}  frames {result.frames}  "
        f"reward {m['rollout/reward_mean']:.3f} ± {m['rollout/reward_std']:.3f}{success}{where}  "
        f"wall {m['time/elapsed_s']:.0f} s"
    )


def _eval(args) -> int:
    from hetmarl.evaluate import evaluate

    r = evaluate(args.run_dir, args.episodes, args.obs_noise, args.deterministic, args.checkpoint, device=args.device)
    if args.json:
        print(json.dumps(r))
    else:
        success = "n/a (the scenario defines none)" if r["success"] is None else f"{r['success']:.3f}"
        print(
            f"{r['scenario']}/{r['model']} iteration {r['iteration']} ({r['checkpoint']}), {r['episodes']} episodes, "
            f"obs noise {r['obs_noise']}: reward {r['reward_mean']:.3f} ± {r['reward_std']:.3f}, success {success}"
        )
    return 0


def _render(args) -> int:
    from hetmarl.render import render

    path = render(args.run_dir, args.out, args.checkpoint, args.obs_noise, args.deterministic, args.steps)
    print(f"wrote {path}")
    return 0


def _scenarios(args) -> int:
    from hetmarl.envs import SCENARIOS

    # "fast it.": the scenario's training budget under the fast preset, the iterations that
    # `hetmarl train` and the quick scale of `hetmarl reproduce` run.
    print(f"{'scenario':<20} {'steps':>5}  {'obs noise':>9}  {'fast it.':>8}  {'success':<12} kwargs / paper")
    for s in SCENARIOS.values():
        kwargs = ", ".join(f"{k}={v}" for k, v in s.kwargs.items()) or "-"
        budget = s.fast.get("train.iterations", "-")
        print(f"{s.name:<20} {s.max_steps:>5}  {s.obs_noise:>9}  {budget:>8}  {s.success or '-':<12} {kwargs}")
        print(f"{'':<62}{s.paper}")
        for line in s.departures:
            print(f"{'':<62}- {line}")
    print("\nAny other VMAS scenario trains too (episode length 200 unless env.max_steps is set).")
    return 0


def add_commands(sub) -> None:
    from hetmarl.models import MODELS
    from hetmarl.presets import PRESETS

    t = sub.add_parser("train", help="train a team on a scenario")
    t.add_argument("scenario", nargs="?", help="VMAS scenario name (see `hetmarl scenarios`)")
    t.add_argument("--model", choices=list(MODELS), help="model family (default hetgppo)")
    t.add_argument("--preset", choices=list(PRESETS), default="fast", help="fast (laptop wall-clock) or paper (appendix A)")
    t.add_argument("--seed", type=int)
    t.add_argument("--iterations", type=int)
    t.add_argument("--out", help="run directory (default runs/SCENARIO-MODEL-sSEED-TIME)")
    t.add_argument("--config", help="YAML file of config keys")
    t.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a config key (repeatable)")
    t.add_argument("--device", choices=["auto", "cpu", "cuda"])
    t.add_argument("--resume", metavar="RUN_DIR", help="continue a run from its last checkpoint")
    t.add_argument("--overwrite", action="store_true", help="replace an existing run directory")
    t.add_argument("--no-progress", action="store_true", help="no progress bar")
    t.set_defaults(func=_train)

    e = sub.add_parser("eval", help="evaluate a trained run")
    e.add_argument("run_dir")
    e.add_argument("--episodes", type=int, default=100)
    e.add_argument("--obs-noise", type=float, default=0.0, help="deployment noise U(-sigma, sigma) on observations")
    e.add_argument("--deterministic", dest="deterministic", action="store_true", default=True, help="mean action (default)")
    e.add_argument("--stochastic", dest="deterministic", action="store_false", help="sample actions")
    e.add_argument("--checkpoint", default="last", help="last, best or a checkpoint file")
    e.add_argument("--device", default="cpu", choices=["cpu", "cuda"])
    e.add_argument("--json", action="store_true", help="one JSON object on stdout")
    e.set_defaults(func=_eval)

    r = sub.add_parser("render", help="write a rollout video (headless)")
    r.add_argument("run_dir")
    r.add_argument("--out", required=True, help="FILE.gif or FILE.mp4")
    r.add_argument("--checkpoint", default="last")
    r.add_argument("--obs-noise", type=float, default=0.0)
    r.add_argument("--steps", type=int, help="steps to render (default: one episode)")
    r.add_argument("--stochastic", dest="deterministic", action="store_false", default=True)
    r.set_defaults(func=_render)

    s = sub.add_parser("scenarios", help="list scenarios with their paper defaults")
    s.set_defaults(func=_scenarios)
