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
    from hetmarl.deploy.plant import PlantSettings
    from hetmarl.deploy.world import check_conditions

    # Before exporting anything: what the plant would refuse, refused here.
    check_conditions(args.delay, args.vel_noise, args.obs_noise, args.drop)
    PlantSettings(str(args.run_dir), steps=args.steps, rate=args.rate, timeout=args.timeout, team=args.team or "default").check()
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
    from hetmarl.deploy.plant import add_plant_arguments, add_world_arguments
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
    add_world_arguments(d)
    d.add_argument("--team", help="the team's name on the network (default: one of its own)")
    d.add_argument("--port", type=int, help="the plant's loopback port (default: a free one)")
    d.set_defaults(func=_deploy_local)
