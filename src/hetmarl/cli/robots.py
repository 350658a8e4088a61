"""``hetmarl robot``, ``sim-plant`` and ``deploy-local``: an export run as separate robot processes
(docs/deployment.md)."""

from __future__ import annotations

from pathlib import Path


def _robot(args) -> int:
    from hetmarl.deploy.robot_process import run_robot, settings_from

    return run_robot(settings_from(args))


def _sim_plant(args) -> int:
    from hetmarl.deploy.plant import run_plant, settings_from

    return run_plant(settings_from(args))


def _deploy_local(args) -> int:
    from hetmarl.deploy.local import LocalSettings, deploy_local
    from hetmarl.deploy.world import check_conditions

    check_conditions(args.delay, args.vel_noise, args.obs_noise, args.drop)  # before exporting anything
    plant = ["--delay", str(args.delay), "--vel-noise", repr(args.vel_noise), "--obs-noise", repr(args.obs_noise)]
    plant += ["--drop", repr(args.drop)]
    if args.seed is not None:
        plant += ["--seed", str(args.seed)]
    if args.steps is not None:
        plant += ["--steps", str(args.steps)]
    if args.log is not None:
        plant += ["--log", str(args.log)]
    if args.quiet:
        plant.append("--quiet")
    settings = LocalSettings(
        run=args.run_dir,
        export=args.export,
        checkpoint=args.checkpoint,
        plant_args=plant,
        rate=args.rate,
        lockstep=args.lockstep,
        timeout=args.timeout,
        team=args.team,
        port=args.port,
    )
    return deploy_local(settings)


def add_commands(sub) -> None:
    from hetmarl.deploy.plant import add_condition_arguments, add_plant_arguments
    from hetmarl.deploy.robot_process import add_robot_arguments

    r = sub.add_parser("robot", help="run one robot's exported policy as its own process, over zenoh")
    add_robot_arguments(r)
    r.set_defaults(func=_robot)

    p = sub.add_parser("sim-plant", help="step VMAS in real time as the robots' world: observations out, actions in")
    add_plant_arguments(p)
    p.set_defaults(func=_sim_plant)

    d = sub.add_parser("deploy-local", help="the sim-plant and one process per robot on this machine (Fig. 8 from separate processes)")
    d.add_argument("run_dir", metavar="RUN")
    d.add_argument("--export", type=Path, metavar="DIR", help="an export of RUN to use (default: export RUN now, to a temporary directory)")
    d.add_argument("--checkpoint", default="last", help="without --export: last, best or a checkpoint file")
    d.add_argument("--steps", type=int, help="ticks to run (default: the scenario's episode length)")
    d.add_argument("--rate", type=float, default=20.0, metavar="HZ", help="ticks per second (default 20)")
    add_condition_arguments(d)
    d.add_argument("--seed", type=int, help="seeds the world, its noise and the drops (default: hetmarl eval's seed)")
    d.add_argument("--lockstep", action="store_true", help="no real time: every tick waits for every live robot (reproducible)")
    d.add_argument("--timeout", type=float, default=10.0, metavar="S", help="--lockstep: seconds to wait for a robot (default 10)")
    d.add_argument("--log", type=Path, metavar="FILE.jsonl", help="the plant's log of every tick")
    d.add_argument("--quiet", action="store_true", help="no completion line every second")
    d.add_argument("--team", help="the team's name on the network (default: one of its own)")
    d.add_argument("--port", type=int, help="the plant's loopback port (default: a free one)")
    d.set_defaults(func=_deploy_local)
