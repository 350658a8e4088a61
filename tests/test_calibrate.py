"""``hetmarl calibrate``: robots simulated with known parameters, plus measurement noise, are
recovered from their logs (a CSV file and a real ROS 2 bag written with rosbags), the replay it
fits with is the scenario itself, the printed lines train the fitted robot, and bad input is one
line.

Everything runs the real VMAS give_way; the logs are real files. Two robots: the example log's
(docs/examples/robot_log.csv) and a weaker, more frictional one with a longer delay.
"""

import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch
from rosbags import rosbag1, rosbag2
from rosbags.typesys import Stores, get_typestore

from hetmarl.calibration.fit import calibrate, calibration_drive, fit, simulate_logs
from hetmarl.calibration.log import read_csv, read_log, write_csv
from hetmarl.calibration.replay import Candidates, Replay
from hetmarl.cli import main
from hetmarl.config import EnvConfig
from hetmarl.envs import TeamEnv
from hetmarl.envs.free_robot import free_robot
from hetmarl.envs.physical_attributes import physical_attributes
from hetmarl.presets import resolve_config

EXAMPLE = Path(__file__).resolve().parents[1] / "docs" / "examples" / "robot_log.csv"
# (a_range, linear_friction, dt_delay) of the two robots; the first is the example log's.
ROBOTS = ((0.9, 0.15, 2), (0.65, 0.3, 4))
NOISE = (0.003, 0.01)  # measurement noise: m on positions, m/s on velocities (docs/calibration.md)
MAX_DELAY = ["--max-delay", "6"]  # the search's delays, short of the default 10 to keep the tests quick
YAW = 0.6  # the bag's robot is turned by this (rad), so its body frame is not the world's
TOPICS = ["--cmd-topic", "/robot1/cmd_vel", "--odom-topic", "/robot1/odom"]


@pytest.fixture(scope="module")
def replay():
    return Replay("give_way")


@pytest.fixture(scope="module")
def logs(replay):
    """Both robots' logs from one batched replay of the calibration drive, with noise."""
    a, mu, d = (np.array(v, dtype=float) for v in zip(*ROBOTS))
    drive = calibration_drive(replay.dt, replay.u_range)
    return simulate_logs(replay, Candidates(a, mu, d.astype(int)), drive, *NOISE, seed=0, start=(-2.0, 0.0))


@pytest.fixture(scope="module")
def example_fit():
    return calibrate(EXAMPLE, "give_way", max_delay=6)


@pytest.fixture(scope="module")
def bag(logs, tmp_path_factory):
    return write_bag(logs[1], tmp_path_factory.mktemp("bag") / "robot1")


def write_bag(log, path):
    """A ROS 2 bag (a ROS 1 bag for a path ending in .bag) as a robot would record it: TwistStamped
    commands sent just before each step, and Odometry with the twist in the body frame of a robot
    turned by YAW, stamped in epoch time."""
    store = get_typestore(Stores.ROS2_HUMBLE)
    ros1 = Path(path).suffix == ".bag"
    serialize = store.serialize_ros1 if ros1 else store.serialize_cdr
    T = store.types
    epoch = 1_700_000_000.0
    c, s = math.cos(-YAW), math.sin(-YAW)  # world -> body

    def body(x, y):
        return T["geometry_msgs/msg/Vector3"](x=c * x - s * y, y=s * x + c * y, z=0.0)

    def header(t, frame):
        sec = math.floor(t)
        return T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=sec, nanosec=round((t - sec) * 1e9)), frame_id=frame)

    zero = T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0)
    with rosbag1.Writer(path) if ros1 else rosbag2.Writer(path, version=9) as writer:
        cmd = writer.add_connection("/robot1/cmd_vel", "geometry_msgs/msg/TwistStamped", typestore=store)
        odom = writer.add_connection("/robot1/odom", "nav_msgs/msg/Odometry", typestore=store)
        for k, t in enumerate(log.t + epoch):
            sent = t - 0.004
            twist = T["geometry_msgs/msg/Twist"](linear=body(*log.cmd[k]), angular=zero)
            msg = T["geometry_msgs/msg/TwistStamped"](header=header(sent, "base_link"), twist=twist)
            writer.write(cmd, int(sent * 1e9), serialize(msg, msg.__msgtype__))
            pose = T["geometry_msgs/msg/Pose"](
                position=T["geometry_msgs/msg/Point"](x=log.pos[k, 0], y=log.pos[k, 1], z=0.0),
                orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=math.sin(YAW / 2), w=math.cos(YAW / 2)),
            )
            msg = T["nav_msgs/msg/Odometry"](
                header=header(t, "odom"),
                child_frame_id="base_link",
                pose=T["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=np.zeros(36)),
                twist=T["geometry_msgs/msg/TwistWithCovariance"](
                    twist=T["geometry_msgs/msg/Twist"](linear=body(*log.vel[k]), angular=zero), covariance=np.zeros(36)
                ),
            )
            writer.write(odom, int((t + 0.002) * 1e9), serialize(msg, msg.__msgtype__))
    return path


def run_cli(capsys, *argv):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def assert_recovered(found: dict, robot):
    a, mu, delay = robot
    assert found["dt_delay"]["value"] == delay
    assert found["a_range"]["value"] == pytest.approx(a, rel=0.05)
    assert found["linear_friction"]["value"] == pytest.approx(mu, rel=0.05)
    # The reported standard errors cover the truth (3 sigma).
    assert abs(found["a_range"]["value"] - a) < 3 * found["a_range"]["se"]
    assert abs(found["linear_friction"]["value"] - mu) < 3 * found["linear_friction"]["se"]


# --------------------------------------------------------------------------- the replay is the scenario


def scenario_rollout(scenario, kwargs, drive, in_map):
    """Positions (from the start) and velocities of agent 0 of ``scenario`` built with ``kwargs``
    (on top of its registry defaults), driven by ``drive``: in its own map, or moved to free space
    with its own mass and friction."""
    env = TeamEnv(EnvConfig(scenario, kwargs={**resolve_config(scenario).env.kwargs, **kwargs}, obs_noise=0.0), num_envs=1)
    obs = env.reset()
    if not in_map:
        robot = physical_attributes(env)[0]
        one = torch.ones(1, 1)
        free_robot(env, one * robot["mass"], one * robot["linear_friction"], one, torch.zeros(1, 2), far=50.0)
    start = env.true_positions()[0, 0].clone()
    pos, vel = [], []
    action = torch.zeros(1, env.n_agents, 2)
    for command in drive:
        action[0, 0] = torch.as_tensor(command / float(env.u_range[0, 0]))
        obs, *_ = env.step(action)
        pos.append((env.true_positions()[0, 0] - start).numpy())
        vel.append(env.velocities(obs)[0, 0].numpy())
    return np.array(pos), np.array(vel)


# Along the corridor from give_way's spawn point, clear of every wall and of the other robot.
CORRIDOR_DRIVE = np.concatenate([np.zeros((8, 2)), np.tile([0.5, 0.0], (30, 1)), np.zeros((10, 2)), np.tile([-0.3, 0.0], (20, 1))])


def test_batched_replay_matches_the_scenario_built_with_each_candidates_own_kwargs(replay):
    a, mu, delay = 1.7, 0.23, 3  # none of them give_way's defaults
    ref_pos, ref_vel = scenario_rollout("give_way", {"a_range": a, "linear_friction": mu, "dt_delay": delay}, CORRIDOR_DRIVE, in_map=True)
    cands = Candidates(np.array([1.0, a, 0.6]), np.array([0.1, mu, 0.4]), np.array([0, delay, 1]))
    pos, vel = replay.run(cands, CORRIDOR_DRIVE, np.zeros(2))
    assert np.abs(vel[1] - ref_vel).max() < 1e-5
    assert np.abs(pos[1] - ref_pos).max() < 1e-4
    for other in (0, 2):  # the other candidates really are other robots
        assert np.abs(vel[other] - ref_vel).max() > 0.05


def test_give_way_paper_replay_is_its_scenario_with_drag_held_at_zero():
    paper = Replay("give_way_paper")
    assert paper.dt == pytest.approx(0.1) and paper.baseline.drag == pytest.approx(0.1)  # its own dt and drag
    drive = calibration_drive(paper.dt, paper.u_range)[:40]
    a, mu, delay = 3.0, 0.2, 1
    ref_pos, ref_vel = scenario_rollout(
        "give_way_paper", {"a_range": a, "linear_friction": mu, "dt_delay": delay, "drag": 0.0}, drive, in_map=False
    )
    pos, vel = paper.run(Candidates(np.array([2.0, a]), np.array([0.0, mu]), np.array([0, delay])), drive, np.zeros(2))
    assert np.abs(vel[1] - ref_vel).max() < 1e-5 and np.abs(pos[1] - ref_pos).max() < 1e-4
    assert np.abs(vel[0] - ref_vel).max() > 0.05


def test_example_log_is_the_simulated_robot_it_says_it_is(logs):
    example = read_csv(EXAMPLE)
    log = logs[0]
    assert len(example.state_t) == len(log.t)
    for got, made in ((example.state_t, log.t), (example.cmd, log.cmd), (example.pos, log.pos), (example.vel, log.vel)):
        assert np.abs(got - made).max() < 2e-6  # the file's six decimals
    assert "a_range 0.9, linear_friction 0.15 and dt_delay 2" in EXAMPLE.read_text()


# --------------------------------------------------------------------------- recovery


def test_calibrate_recovers_the_example_robot_from_its_csv_log(example_fit):
    assert_recovered(example_fit.to_dict(), ROBOTS[0])
    assert example_fit.a_range_lower is None
    assert example_fit.vel_rms == pytest.approx(NOISE[1], rel=0.2)  # the residual is the noise


def test_calibrate_recovers_another_robot_from_a_ros2_bag(bag, capsys):
    code, out, err = run_cli(capsys, "calibrate", bag, "--scenario", "give_way", *TOPICS, *MAX_DELAY, "--json")
    assert code == 0, err
    found = json.loads(out)
    assert_recovered(found, ROBOTS[1])
    assert found["source"] == str(bag)


def test_bag_commands_and_twists_are_turned_into_the_world_frame_by_the_robots_yaw(bag, logs, replay):
    log = logs[1]
    world = read_log(bag, replay.dt, "/robot1/cmd_vel", "/robot1/odom", "body")
    assert len(world.t) == len(log.t)
    assert np.abs(world.cmd - log.cmd).max() < 1e-9
    assert np.abs(world.vel - log.vel).max() < 1e-6
    assert np.abs(world.pos - log.pos).max() < 1e-6
    raw = read_log(bag, replay.dt, "/robot1/cmd_vel", "/robot1/odom", "world")
    assert np.abs(raw.cmd - log.cmd).max() > 0.1  # read as world-frame, the twists stay turned


def test_a_log_that_never_saturates_the_force_bounds_a_range_from_below_only(replay):
    # Gentle commands: the PID never asks for more than a fraction of give_way's force limit.
    drive = np.concatenate([np.zeros((5, 2)), np.tile([0.15, 0.0], (20, 1)), np.tile([0.3, 0.0], (20, 1)), np.zeros((15, 2))])
    log = simulate_logs(replay, Candidates(np.array([1.0]), np.array([0.1]), np.array([1])), drive, *NOISE, seed=3)[0]
    found = fit(log, replay, max_delay=2)
    assert found.a_range_lower is not None and found.a_range_se is None
    assert found.a_range_lower < 1.0  # the true robot is above its bound
    assert abs(found.friction - 0.1) < 3 * found.friction_se  # friction is still determined
    assert "a_range" not in found.fitted_kwargs()  # give_way's own 1.0 is above it: nothing to change
    assert ">= " in found.report() and "never reached its limit" in found.report()


# --------------------------------------------------------------------------- what it prints


def test_printed_set_lines_and_yaml_train_the_fitted_robot(example_fit, tmp_path):
    kwargs = example_fit.fitted_kwargs()
    assert set(kwargs) == {"linear_friction", "a_range", "dt_delay"}  # give_way has no drag kwarg
    from_set = resolve_config("give_way", overrides=example_fit.set_lines())
    (tmp_path / "robot.yaml").write_text(example_fit.yaml_block())
    from_yaml = resolve_config("give_way", file=tmp_path / "robot.yaml")
    for cfg in (from_set, from_yaml):
        env = TeamEnv(cfg.env, num_envs=1)  # what hetmarl train builds; it checks every kwarg
        env.reset()
        robot = physical_attributes(env)[0]
        assert robot["linear_friction"] == pytest.approx(kwargs["linear_friction"], rel=1e-5)
        assert robot["f_range"] == pytest.approx(kwargs["a_range"] + kwargs["linear_friction"], rel=1e-5)
        assert env.scenario_param("dt_delay") == 2


def test_report_gives_each_value_with_its_error_then_the_train_command(example_fit):
    text = example_fit.report()
    lines = text.splitlines()
    assert lines[0].startswith(f"calibrate give_way from {EXAMPLE}: 125 steps of dt 0.05 s")
    assert any(line.split()[:1] == ["linear_friction"] and "+-" in line for line in lines)
    assert any(line.split()[:1] == ["a_range"] and "+-" in line for line in lines)
    assert "dt_delay        2 steps = 0.1 s" in text
    assert "fixed by give_way (no drag kwarg)" in text
    train = next(line for line in lines if line.strip().startswith("hetmarl train give_way"))
    assert train.split("hetmarl train give_way ")[1] == " ".join(f"--set {s}" for s in example_fit.set_lines())


# --------------------------------------------------------------------------- bad input


def short_csv(path, rows):
    text = EXAMPLE.read_text().splitlines()
    body = [line for line in text if not line.startswith("#")]
    path.write_text("\n".join(body[: rows + 1]) + "\n")
    return path


def assert_one_line_error(code, err, *words):
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    for w in words:
        assert w in lines[0], lines[0]


def test_a_log_without_a_column_names_it_and_the_columns_a_log_has(tmp_path, capsys):
    path = tmp_path / "log.csv"
    lines = [",".join(line.split(",")[:6]) for line in short_csv(tmp_path / "full.csv", 60).read_text().splitlines()]
    path.write_text("\n".join(lines) + "\n")
    code, _, err = run_cli(capsys, "calibrate", path, "--scenario", "give_way")
    assert_one_line_error(code, err, "lacks column 'vel_y'", "t, cmd_x, cmd_y, pos_x, pos_y, vel_x, vel_y")


def test_a_non_numeric_value_names_its_line_and_column(tmp_path, capsys):
    path = short_csv(tmp_path / "log.csv", 60)
    lines = path.read_text().splitlines()
    lines[5] = lines[5].replace(lines[5].split(",")[3], "abc")
    path.write_text("\n".join(lines) + "\n")
    code, _, err = run_cli(capsys, "calibrate", path, "--scenario", "give_way")
    assert_one_line_error(code, err, "line 6", "'pos_x'", "'abc' is not a number")


def test_too_short_a_log_says_how_long_it_must_be(tmp_path, capsys):
    code, _, err = run_cli(capsys, "calibrate", short_csv(tmp_path / "log.csv", 20), "--scenario", "give_way")
    assert_one_line_error(code, err, "20 steps", "at least 40 steps (2 s)")


def test_an_unknown_scenario_lists_the_valid_ones(capsys):
    code, _, err = run_cli(capsys, "calibrate", EXAMPLE, "--scenario", "give_wya")
    assert_one_line_error(code, err, "unknown scenario 'give_wya'", "give_way")


def test_a_scenario_without_the_fitted_kwargs_names_those_that_have_them(capsys):
    code, _, err = run_cli(capsys, "calibrate", EXAMPLE, "--scenario", "het_mass")
    assert_one_line_error(code, err, "het_mass takes no linear_friction, a_range, dt_delay kwarg", "give_way, give_way_paper")


def test_a_missing_bag_topic_lists_the_bags_topics(bag, capsys):
    code, _, err = run_cli(capsys, "calibrate", bag, "--scenario", "give_way", "--cmd-topic", "/cmd_vel", "--odom-topic", "/robot1/odom")
    assert_one_line_error(code, err, "no topic '/cmd_vel' (--cmd-topic)", "/robot1/cmd_vel (geometry_msgs/msg/TwistStamped)")
    code, _, err = run_cli(capsys, "calibrate", bag, "--scenario", "give_way")
    assert_one_line_error(code, err, "--cmd-topic and --odom-topic", "/robot1/odom (nav_msgs/msg/Odometry)")


def test_a_topic_of_the_wrong_type_names_the_type_it_needs(bag, capsys):
    code, _, err = run_cli(
        capsys, "calibrate", bag, "--scenario", "give_way", "--cmd-topic", "/robot1/odom", "--odom-topic", "/robot1/odom"
    )
    assert_one_line_error(code, err, "'/robot1/odom' is nav_msgs/msg/Odometry", "geometry_msgs/msg/Twist or geometry_msgs/msg/TwistStamped")


def test_time_that_runs_backwards_names_the_row(tmp_path, capsys):
    path = short_csv(tmp_path / "log.csv", 60)
    lines = path.read_text().splitlines()
    fields = lines[10].split(",")
    fields[0] = "0.1"
    lines[10] = ",".join(fields)
    path.write_text("\n".join(lines) + "\n")
    code, _, err = run_cli(capsys, "calibrate", path, "--scenario", "give_way")
    assert_one_line_error(code, err, "time 0.1 s does not come after 0.4")


def test_a_log_written_as_csv_reads_back_to_six_decimals(logs, tmp_path):
    write_csv(logs[1], tmp_path / "log.csv", comments=("a comment",))
    back = read_csv(tmp_path / "log.csv")
    assert np.abs(back.vel - logs[1].vel).max() < 1e-6 and np.abs(back.cmd - logs[1].cmd).max() < 1e-6
