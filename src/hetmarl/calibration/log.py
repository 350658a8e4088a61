"""A robot's log for ``hetmarl calibrate``: read from a CSV file or a ROS 2 bag, resampled to dt.

A log is what one robot was told and what it did: the command sent at each time, held until the
next one, and the measured position and velocity, in the scenario's world frame and units
(docs/calibration.md describes the format and shows an example). Both sources become a
``Recording`` (commands and states on their own clocks), then a ``RobotLog`` on the simulator's
time grid: commands held (zero-order hold, as a robot applies them), states interpolated.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from hetmarl.errors import HetmarlError, first_line

CSV_COLUMNS = ("t", "cmd_x", "cmd_y", "pos_x", "pos_y", "vel_x", "vel_y")
CMD_TYPES = ("geometry_msgs/msg/Twist", "geometry_msgs/msg/TwistStamped")
ODOM_TYPE = "nav_msgs/msg/Odometry"
TWIST_FRAMES = ("body", "world")
# Fewer steps than this cannot show a start, a stop and a plateau at the robot's speeds.
MIN_STEPS = 40
# Interpolating the states across a longer gap (in simulator steps) would invent the motion.
MAX_GAP_STEPS = 3.0


@dataclass(frozen=True)
class Recording:
    """Commands and measured states, each on its own clock (s), in the world frame."""

    cmd_t: np.ndarray
    cmd: np.ndarray
    state_t: np.ndarray
    pos: np.ndarray
    vel: np.ndarray
    source: str


@dataclass(frozen=True)
class RobotLog:
    """One robot's log on the simulator's time grid: row k at ``t[k] = t[0] + k * dt``."""

    t: np.ndarray
    """[N] time (s)."""
    cmd: np.ndarray
    """[N, 2] the command sent at ``t[k]`` and held until ``t[k + 1]``, in the scenario's action units."""
    pos: np.ndarray
    """[N, 2] measured position at ``t[k]`` (m)."""
    vel: np.ndarray
    """[N, 2] measured velocity at ``t[k]`` (m/s)."""
    source: str


def read_log(
    path: str | Path, dt: float, cmd_topic: str | None = None, odom_topic: str | None = None, twist_frame: str = "body"
) -> RobotLog:
    """A CSV file, or a ROS 2 bag (a directory, or a ROS 1 ``.bag``) read with the two topics."""
    path = Path(path)
    if not path.exists():
        raise HetmarlError(f"robot log {str(path)!r} does not exist (a CSV file or a ROS 2 bag directory)")
    if path.is_dir() or path.suffix == ".bag":
        if not cmd_topic or not odom_topic:
            raise HetmarlError(f"{str(path)!r} is a bag: name its topics with --cmd-topic and --odom-topic; it has {_topic_list(path)}")
        recording = read_bag(path, cmd_topic, odom_topic, twist_frame)
    else:
        if cmd_topic or odom_topic:
            raise HetmarlError(f"--cmd-topic and --odom-topic are for bags; {str(path)!r} is read as a CSV file")
        recording = read_csv(path)
    return resample(recording, dt)


# --------------------------------------------------------------------------- CSV


def read_csv(path: str | Path) -> Recording:
    """Columns ``t, cmd_x, cmd_y, pos_x, pos_y, vel_x, vel_y`` in any order; ``#`` lines are comments."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8-sig")  # -sig: a byte-order mark some spreadsheets write
    except UnicodeDecodeError:
        raise HetmarlError(f"robot log {str(path)!r} is not a text file (not valid UTF-8)") from None
    numbered = [(i, line) for i, line in enumerate(text.splitlines(), start=1) if line.strip() and not line.lstrip().startswith("#")]
    if not numbered:
        raise HetmarlError(f"robot log {str(path)!r} is empty; it needs a header {','.join(CSV_COLUMNS)} and one row per sample")
    rows = list(csv.reader(line for _, line in numbered))
    header = [h.strip() for h in rows[0]]
    missing = [c for c in CSV_COLUMNS if c not in header]
    if missing:
        raise HetmarlError(
            f"robot log {str(path)!r} lacks column {missing[0]!r}; a robot log has the columns "
            f"{', '.join(CSV_COLUMNS)} (found: {', '.join(header)})"
        )
    index = [header.index(c) for c in CSV_COLUMNS]
    values = np.empty((len(rows) - 1, len(CSV_COLUMNS)))
    for r, (row, (line_no, _)) in enumerate(zip(rows[1:], numbered[1:])):
        if len(row) != len(header):
            raise HetmarlError(f"robot log {str(path)!r} line {line_no} has {len(row)} fields; the header has {len(header)}")
        for c, i in enumerate(index):
            values[r, c] = _number(row[i], f"robot log {str(path)!r} line {line_no}, column {CSV_COLUMNS[c]!r}")
    t = values[:, 0]
    return Recording(t, values[:, 1:3], t, values[:, 3:5], values[:, 5:7], source=str(path))


def write_csv(log: RobotLog, path: str | Path, comments: tuple[str, ...] = ()) -> None:
    """``log`` as a robot-log CSV (the format ``read_csv`` reads), with ``#`` comment lines first."""
    lines = [f"# {c}" for c in comments] + [",".join(CSV_COLUMNS)]
    for k in range(len(log.t)):
        numbers = (log.t[k], *log.cmd[k], *log.pos[k], *log.vel[k])
        lines.append(",".join(f"{x:.6f}" for x in numbers))
    Path(path).write_text("\n".join(lines) + "\n", encoding="utf-8")


def _number(text: str, where: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise HetmarlError(f"{where}: {text.strip()!r} is not a number") from None
    if not math.isfinite(value):
        raise HetmarlError(f"{where}: {text.strip()!r} is not a finite number")
    return value


# --------------------------------------------------------------------------- ROS 2 bags


def read_bag(path: str | Path, cmd_topic: str, odom_topic: str, twist_frame: str = "body") -> Recording:
    """Commands (Twist or TwistStamped) and odometry (nav_msgs/Odometry) from a bag.

    Odometry poses are in the world (odom) frame and, by ROS convention (REP 105), its twist is in
    the robot's body frame (``child_frame_id``), as is a Twist sent to the robot's base; with
    ``twist_frame="body"`` both are turned into the world frame by the robot's yaw (the command
    by the yaw of the last odometry before it). Times: the header stamps when both topics carry
    headers, else the bag's record times for both, so that the two share one clock.
    """
    if twist_frame not in TWIST_FRAMES:
        raise HetmarlError(f"--twist-frame {twist_frame!r} is not one of: {', '.join(TWIST_FRAMES)}")
    topics = _topics(path)
    for flag, topic, valid in (("--cmd-topic", cmd_topic, CMD_TYPES), ("--odom-topic", odom_topic, (ODOM_TYPE,))):
        if topic not in topics:
            raise HetmarlError(f"bag {str(path)!r} has no topic {topic!r} ({flag}); it has {_topic_list(path)}")
        if topics[topic] not in valid:
            raise HetmarlError(f"topic {topic!r} is {topics[topic]}; {flag} needs {' or '.join(valid)}")
    stamped = topics[cmd_topic].endswith("TwistStamped")
    cmd_rows: list[tuple[float, float, float]] = []
    odom_rows: list[tuple[float, ...]] = []
    for topic, recorded, msg in _messages(path, (cmd_topic, odom_topic)):
        if topic == cmd_topic:
            twist = msg.twist if stamped else msg
            t = _stamp(msg.header) if stamped else recorded * 1e-9
            cmd_rows.append((t, twist.linear.x, twist.linear.y))
        else:
            p, q, v = msg.pose.pose.position, msg.pose.pose.orientation, msg.twist.twist.linear
            t = _stamp(msg.header) if stamped else recorded * 1e-9
            yaw = math.atan2(2 * (q.w * q.z + q.x * q.y), 1 - 2 * (q.y * q.y + q.z * q.z))
            odom_rows.append((t, p.x, p.y, v.x, v.y, yaw))
    for topic, got in ((cmd_topic, cmd_rows), (odom_topic, odom_rows)):
        if len(got) < 2:
            raise HetmarlError(f"bag {str(path)!r} holds {len(got)} message(s) on {topic!r}; calibrate needs a trajectory")
    cmd = np.array(sorted(cmd_rows))
    odom = np.array(sorted(odom_rows))
    vel, cmd_xy = odom[:, 3:5], cmd[:, 1:3]
    if twist_frame == "body":
        vel = _rotate(vel, odom[:, 5])
        last = np.clip(np.searchsorted(odom[:, 0], cmd[:, 0], side="right") - 1, 0, len(odom) - 1)
        cmd_xy = _rotate(cmd_xy, odom[last, 5])
    return Recording(cmd[:, 0], cmd_xy, odom[:, 0], odom[:, 1:3], vel, source=str(path))


def _any_reader():
    """rosbags' reader for ROS 1 and ROS 2 bags, with the standard ROS 2 messages for bags that
    carry no message definitions (those recorded by ROS 2 Humble and earlier)."""
    try:
        from rosbags.highlevel import AnyReader
        from rosbags.typesys import Stores, get_typestore
    except ImportError as err:
        raise HetmarlError(f"reading bags needs the deploy extra: pip install 'hetmarl[deploy]' (no module {err.name!r})") from None
    store = get_typestore(Stores.ROS2_HUMBLE)
    return lambda paths: AnyReader(paths, default_typestore=store)


@contextmanager
def _readable(path: str | Path) -> Iterator[None]:
    """Turn any error of rosbags reading the bag into one line naming it and what calibrate reads.

    rosbags raises its own errors for most damage, but others from deeper down for some (a
    UnicodeDecodeError for a .bag or a metadata.yaml of random bytes), so every Exception from
    inside this block is taken as a damaged bag.
    """
    try:
        yield
    except Exception as err:
        kind = "ROS 2 bag" if Path(path).is_dir() else "ROS 1 bag"
        raise HetmarlError(
            f"robot log {str(path)!r} is not a readable {kind} ({first_line(err)}); calibrate reads a ROS 2 bag "
            "directory (with its metadata.yaml), a ROS 1 .bag file or a CSV file"
        ) from None


def _topics(path: str | Path) -> dict[str, str]:
    """Each topic of the bag and its message type."""
    reader_cls = _any_reader()
    with _readable(path), reader_cls([Path(path)]) as reader:
        return {c.topic: c.msgtype for c in reader.connections}


def _messages(path: str | Path, topics: tuple[str, ...]) -> Iterator[tuple[str, int, Any]]:
    """(topic, record time in ns, decoded message) of each message on ``topics``, in the bag's order.
    Only the reading is inside ``_readable``: an error of the caller's is not taken for a damaged bag."""
    reader_cls = _any_reader()
    with _readable(path), reader_cls([Path(path)]) as reader:
        wanted = [c for c in reader.connections if c.topic in topics]
        for connection, recorded, raw in reader.messages(connections=wanted):
            yield connection.topic, recorded, reader.deserialize(raw, connection.msgtype)


def _topic_list(path: str | Path) -> str:
    topics = _topics(path)
    return ", ".join(f"{t} ({m})" for t, m in sorted(topics.items())) or "no topics"


def _stamp(header) -> float:
    return header.stamp.sec + header.stamp.nanosec * 1e-9


def _rotate(xy: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    return np.stack([c * xy[:, 0] - s * xy[:, 1], s * xy[:, 0] + c * xy[:, 1]], axis=-1)


# --------------------------------------------------------------------------- the simulator's grid


def resample(rec: Recording, dt: float) -> RobotLog:
    """The recording on the grid ``t0 + k * dt`` from the first command to the last state."""
    for name, t in (("command", rec.cmd_t), ("state", rec.state_t)):
        step = np.diff(t)
        if len(t) and np.any(step <= 0):
            k = int(np.argmax(step <= 0)) + 1
            raise HetmarlError(f"robot log {rec.source!r}: {name} time {t[k]:.6g} s does not come after {t[k - 1]:.6g} s")
    empty = not (len(rec.cmd_t) and len(rec.state_t))
    start = 0.0 if empty else max(rec.cmd_t[0], rec.state_t[0])
    end = 0.0 if empty else rec.state_t[-1]
    # A small tolerance so that a log already on the grid (times written to 6 decimals) maps onto itself.
    tol = 1e-3 * dt
    steps = 0 if empty or end < start else int(math.floor((end - start + tol) / dt)) + 1
    if steps < MIN_STEPS:
        raise HetmarlError(
            f"robot log {rec.source!r} covers {max(end - start, 0.0):.3g} s = {steps} steps of dt {dt:g} s; "
            f"calibrate needs at least {MIN_STEPS} steps ({MIN_STEPS * dt:g} s) of commands and states"
        )
    # The states that the grid interpolates between: from the last one at or before the start.
    used = rec.state_t[max(int(np.searchsorted(rec.state_t, start + tol, side="right")) - 1, 0) :]
    gaps = np.diff(used)
    if len(gaps) and gaps.max() > MAX_GAP_STEPS * dt:
        at = used[int(np.argmax(gaps))]
        raise HetmarlError(
            f"robot log {rec.source!r} has no state for {gaps.max():.3g} s after t={at:.6g} s; "
            f"calibrate needs one at least every {MAX_GAP_STEPS:g} steps ({MAX_GAP_STEPS * dt:g} s)"
        )
    grid = start + dt * np.arange(steps)
    held = np.searchsorted(rec.cmd_t, grid + tol, side="right") - 1
    cmd = rec.cmd[np.clip(held, 0, len(rec.cmd_t) - 1)]
    pos = np.stack([np.interp(grid, rec.state_t, rec.pos[:, i]) for i in range(2)], axis=-1)
    vel = np.stack([np.interp(grid, rec.state_t, rec.vel[:, i]) for i in range(2)], axis=-1)
    return RobotLog(grid, cmd, pos, vel, rec.source)
