"""``hetmarl calibrate``: fit the simulator's friction, acceleration and delay to a robot's log."""

from __future__ import annotations

import json


def _calibrate(args) -> int:
    from hetmarl.calibration import calibrate

    result = calibrate(
        args.log,
        args.scenario,
        overrides=args.set,
        cmd_topic=args.cmd_topic,
        odom_topic=args.odom_topic,
        twist_frame=args.twist_frame,
        cmd_scale=args.cmd_scale,
        max_delay=args.max_delay,
    )
    print(json.dumps(result.to_dict(), indent=2) if args.json else result.report())
    return 0


def add_commands(sub) -> None:
    c = sub.add_parser(
        "calibrate",
        help="fit a scenario's friction, maximum acceleration and control delay to one robot's log (docs/calibration.md)",
    )
    c.add_argument("log", help="a CSV file (t, cmd_x, cmd_y, pos_x, pos_y, vel_x, vel_y) or a ROS 2 bag directory")
    c.add_argument("--scenario", required=True, help="the scenario to calibrate (give_way, give_way_paper)")
    c.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="a setting the robot is trained with besides the fitted ones (as for hetmarl train), e.g. env.kwargs.v_range=0.4",
    )
    c.add_argument("--cmd-topic", help="bag: the commands, geometry_msgs/Twist or TwistStamped")
    c.add_argument("--odom-topic", help="bag: the robot's odometry, nav_msgs/Odometry")
    c.add_argument(
        "--twist-frame",
        choices=("body", "world"),
        default="body",
        help="bag: the frame of the commands and the odometry twist (body: ROS convention, turned by the robot's yaw)",
    )
    c.add_argument(
        "--cmd-scale",
        type=float,
        default=1.0,
        help="multiply the logged commands by this to get the scenario's action units (give_way: m/s); "
        "for logged policy outputs in [-1, 1] give the speed range u_range",
    )
    c.add_argument("--max-delay", type=int, default=10, help="the longest control delay searched, in simulator steps (default 10)")
    c.add_argument("--json", action="store_true", help="print one JSON object")
    c.set_defaults(func=_calibrate)
