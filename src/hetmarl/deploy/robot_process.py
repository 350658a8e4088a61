"""``hetmarl robot DIR --agent I``: one robot's exported policy, run as its own process.

The plant is the clock. Each control tick t:

    1. robot i's observation for t arrives on ``obs/<i>`` (with the senders the plant's drop model
       takes from it this tick)
    2. m_i = agent_i_message(obs), published on ``msg/<i>`` at once
    3. it collects the neighbours' messages for t, until every robot it believes alive has sent
       one (a dropped sender is not waited for) or until the deadline, by default half a control
       period after the observation arrived; a message that comes later, or never, is out of range
       for that tick, so a slow or dead neighbour never holds the tick up
    4. a_i = agent_i_policy(m_i, the received messages within range, in ascending sender order),
       published on ``act/<i>`` (and, with --cmd-vel, as a ROS 2 Twist)

Before tick 0 each robot says hello on its message key until it has heard every other robot (so
every robot-to-robot route is known to work) and then announces that it is ready; the plant waits
for every robot to be ready. A robot runs until the plant ends the run or until Ctrl-C; it
needs only numpy, onnxruntime and zenoh (the package imports torch only for ``export``).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from collections import defaultdict
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from hetmarl.deploy import wire
from hetmarl.deploy.inbox import Inbox
from hetmarl.deploy.runtime import Robot, in_range, load_robot, stack_received
from hetmarl.deploy.stopping import Stop, run_as_module, stop_on_signals
from hetmarl.deploy.transport import (
    ROBOT_CONNECT,
    ROBOT_LISTEN,
    Endpoints,
    Transport,
    add_transport_arguments,
    check_team,
    endpoints_from,
    open_transport,
)
from hetmarl.errors import HetmarlError

HELLO_EVERY = 0.05  # seconds between hellos before tick 0
LOST_MEMORY = 20  # ticks for which a dropped sender's late message is still recognised as dropped


@dataclass
class RobotSettings:
    export: Path
    agent: int
    rate: float = 20.0
    deadline: float | None = None
    """Seconds from its observation to the last neighbour message it waits for (None: half a period)."""
    wait: float = 60.0
    """Seconds to wait for the other robots' hellos before going ahead without them."""
    team: str = "default"
    endpoints: Endpoints = field(default_factory=Endpoints)
    cmd_vel: str | None = None
    ros_domain: int = 0

    def check(self) -> RobotSettings:
        if not self.rate > 0:
            raise HetmarlError(f"--rate {self.rate} is out of range; it must be > 0 (Hz)")
        if self.deadline is not None and not self.deadline > 0:
            raise HetmarlError(f"--deadline {self.deadline} is out of range; it must be > 0 (seconds)")
        if not self.wait >= 0:
            raise HetmarlError(f"--wait {self.wait} is out of range; it must be >= 0 (seconds)")
        check_team(self.team)
        return self

    @property
    def neighbour_deadline(self) -> float:
        return self.deadline if self.deadline is not None else 0.5 / self.rate


def hello_or_message(payload: bytes) -> int | wire.Message:
    """A payload on a message key: a hello's sender, or a tick's message."""
    return wire.decode_hello(payload) if wire.kind_of(payload) == wire.HELLO else wire.decode_msg(payload)


class RobotInbox(Inbox):
    """What the zenoh callbacks (other threads) hand to the robot's loop, behind one condition."""

    def __init__(self, me: int, n: int):
        super().__init__(n)
        self.me = me
        self.obs: wire.Observation | None = None
        self.arrived = 0.0
        self.messages: dict[int, dict[int, np.ndarray]] = defaultdict(dict)
        self.alive: set[int] = set()
        self.heard: set[int] = set()
        self.acted = -1  # the last tick acted on
        self.lost_at: dict[int, set[int]] = {}  # recent ticks' dropped senders: their late messages are no news
        self.ended = False
        self.skipped = self.late = 0

    def on_obs(self, _key: str, payload: bytes) -> None:
        obs = self.decoded(wire.decode_obs, payload)
        if obs is None:
            return
        with self.cond:
            if obs.tick <= self.acted:
                if obs.tick != 0:
                    return
                # tick 0 again: a new run of a restarted plant; what was kept belongs to the old one
                self.acted = -1
                self.messages.clear()
                self.lost_at.clear()
            if self.obs is not None:
                self.skipped += 1  # a newer observation replaces one not yet acted on
            self.obs, self.arrived = obs, time.perf_counter()
            self.cond.notify_all()

    def on_msg(self, _key: str, payload: bytes) -> None:
        got = self.decoded(hello_or_message, payload)
        if got is None:
            return
        sender, tick, message = (got, None, None) if isinstance(got, int) else (got.robot, got.tick, got.message)
        if sender == self.me or not 0 <= sender < self.n:
            return
        with self.cond:
            self.heard.add(sender)
            if tick is not None and message is not None:
                if tick <= self.acted:
                    self.late += sender not in self.lost_at.get(tick, ())
                else:
                    self.messages[tick][sender] = message
            self.cond.notify_all()

    def on_control(self, _key: str, payload: bytes) -> None:
        if self.decoded(wire.decode_end, payload) is None:
            return
        with self.cond:
            self.ended = True
            self.cond.notify_all()

    def wait_for(self, done: Callable[[], bool], until: float, stop: Stop) -> None:
        """Sleep until ``done()`` (checked under the lock), the run ends, a stop, or ``until``."""
        self.wait_until(lambda: done() or self.ended, until, stop)

    def take_obs(self) -> tuple[wire.Observation, float] | None:
        with self.cond:
            obs, self.obs = self.obs, None
            return None if obs is None else (obs, self.arrived)

    def gather(self, tick: int, lost: set[int], until: float, stop: Stop) -> dict[int, np.ndarray]:
        """The messages for ``tick`` that came by ``until``: no longer waiting once every robot
        believed alive (and not dropped) has sent."""

        def complete() -> bool:
            expected = self.alive - lost - {self.me}
            return expected <= self.messages[tick].keys()

        self.wait_for(complete, until, stop)
        with self.cond:
            got = dict(self.messages[tick])
            self.acted = max(self.acted, tick)
            self.lost_at[tick] = lost
            for t in [t for t in self.lost_at if t < tick - LOST_MEMORY]:
                del self.lost_at[t]
            for t in [t for t in self.messages if t <= self.acted]:
                del self.messages[t]
            return got


class RobotLoop:
    """One robot: its ONNX pair, its inbox and its publications."""

    def __init__(self, settings: RobotSettings, manifest: dict, robot: Robot, transport: Transport):
        self.s, self.manifest, self.robot, self.transport = settings, manifest, robot, transport
        self.i, self.n = settings.agent, manifest["n_agents"]
        self.obs_dim = manifest["observation"]["obs_dim"]
        self.keys = wire.Keys(settings.team)
        self.inbox = RobotInbox(self.i, self.n)
        self.twist = None
        if settings.cmd_vel is not None:
            from hetmarl.deploy.ros2 import TwistPublisher

            self.twist = TwistPublisher(transport, settings.cmd_vel, settings.ros_domain)
        self.ticks = 0
        self.totals = {"neighbours": 0, "dropped": 0, "missing": 0, "out_of_range": 0}
        self.inference_ms: list[float] = []

    def start(self, stop: Stop) -> list[int]:
        """Subscribe, announce, say hello until every other robot is heard; returns those not heard."""
        t, inbox = self.transport, self.inbox
        t.subscribe(self.keys.obs(self.i), inbox.on_obs)
        t.subscribe(self.keys.msg("*"), inbox.on_msg)
        t.subscribe(self.keys.control, inbox.on_control)
        t.watch(self.keys.alive("*"), inbox.presence(inbox.alive))
        t.announce(self.keys.alive(self.i))  # after the subscriptions: a peer that sees it can reach us
        others = set(range(self.n)) - {self.i}
        give_up = time.perf_counter() + self.s.wait
        hello = wire.encode_hello(self.i)
        while not stop.requested and time.perf_counter() < give_up:
            t.publish(self.keys.msg(self.i), hello)
            # observations already coming: the team started without us (a restart); go ahead
            inbox.wait_for(lambda: others <= inbox.heard or inbox.obs is not None, time.perf_counter() + HELLO_EVERY, stop)
            with inbox.cond:
                if others <= inbox.heard or inbox.obs is not None or inbox.ended:
                    break
        t.announce(self.keys.ready(self.i))
        with inbox.cond:
            return sorted(others - inbox.heard)

    def run(self, stop: Stop) -> None:
        """Act on every observation until the plant ends the run or a stop is asked for."""
        inbox = self.inbox
        hello = wire.encode_hello(self.i)
        while not stop.requested and not inbox.ended:
            inbox.wait_for(lambda: inbox.obs is not None, time.perf_counter() + HELLO_EVERY, stop)
            taken = inbox.take_obs()
            if taken is None:
                if self.ticks == 0:  # keep saying hello until tick 0: a late robot must hear us
                    self.transport.publish(self.keys.msg(self.i), hello)
                continue
            self.tick(*taken, stop)

    def tick(self, obs: wire.Observation, arrived: float, stop: Stop) -> wire.Action:
        if obs.obs.shape != (self.obs_dim,):
            raise HetmarlError(
                f"robot {self.i}'s observation for tick {obs.tick} has {obs.obs.size} values; its export expects "
                f"{self.obs_dim} (is the plant running another scenario or layout?)"
            )
        start = time.perf_counter()
        message = self.robot.message(obs.obs)
        infer = time.perf_counter() - start
        self.transport.publish(self.keys.msg(self.i), wire.encode_msg(wire.Message(obs.tick, self.i, message)))
        sent = time.perf_counter()
        lost = set(obs.lost) - {self.i}
        got = self.inbox.gather(obs.tick, lost, arrived + self.s.neighbour_deadline, stop)
        waited = time.perf_counter() - sent
        others = {j: m for j, m in got.items() if j not in lost and 0 <= j < self.n and m.shape == message.shape}
        senders = in_range(message, others, self.manifest)
        start = time.perf_counter()
        action = self.robot.act(message, stack_received(message, others, senders))
        infer += time.perf_counter() - start
        everyone = set(range(self.n)) - {self.i}
        reply = wire.Action(
            obs.tick,
            self.i,
            action,
            neighbours=senders,
            dropped=sorted(lost & everyone),
            missing=sorted(everyone - lost - set(others)),
            out_of_range=sorted(set(others) - set(senders)),
            inference_us=int(infer * 1e6),
            wait_us=int(waited * 1e6),
        )
        self.transport.publish(self.keys.act(self.i), wire.encode_act(reply))
        if self.twist is not None:
            self.twist.publish(action)
        self.ticks += 1
        for key in self.totals:
            self.totals[key] += len(getattr(reply, key))
        self.inference_ms.append(infer * 1e3)
        return reply

    def summary(self, why: str) -> str:
        per = {k: v / max(self.ticks, 1) for k, v in self.totals.items()}
        ms = self.inference_ms
        timing = f"inference median {statistics.median(ms):.2f} ms, max {max(ms):.2f} ms" if ms else "no inference"
        extra = f"; {self.inbox.skipped} observations superseded, {self.inbox.late} messages late, {self.inbox.malformed} malformed"
        return (
            f"robot {self.i}: {self.ticks} ticks ({why}); per tick {per['neighbours']:.2f} neighbour messages used, "
            f"{per['dropped']:.2f} dropped, {per['missing']:.2f} missing, {per['out_of_range']:.2f} out of range; {timing}{extra}"
        )

    def close(self) -> None:
        if self.twist is not None:
            self.twist.close()  # a zero command: most drivers keep executing the last one they got


def run_robot(settings: RobotSettings) -> int:
    """The whole process: returns 0 when the plant ended the run, 130 on Ctrl-C (143 on SIGTERM, 129
    when deploy-local, its parent, is gone)."""
    settings.check()
    manifest, robot = load_robot(settings.export, settings.agent)
    with stop_on_signals() as stop, open_transport(settings.endpoints) as transport:
        loop = RobotLoop(settings, manifest, robot, transport)
        try:
            print(f"robot {settings.agent}: {manifest['scenario']}/{manifest['model']['family']}, team {settings.team!r}", flush=True)
            unheard = loop.start(stop)
            if unheard and not stop.requested:
                print(f"robot {settings.agent}: going ahead without hearing robots {unheard} (out of range until they speak)", flush=True)
            loop.run(stop)
        finally:
            loop.close()
        why = stop.why if stop.requested else "the plant ended the run"
        print(loop.summary(why), flush=True)
    return stop.exit_code if stop.requested else 0


def add_robot_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("export", metavar="DIR", help="an export directory (hetmarl export), or a robot's copy: the manifest and its two files")
    p.add_argument("--agent", type=int, required=True, metavar="I", help="which robot of the export this process runs")
    p.add_argument("--rate", type=float, default=20.0, metavar="HZ", help="the control rate (default 20): sets the default deadline")
    p.add_argument("--deadline", type=float, metavar="S", help="seconds to wait for neighbours after an observation (default: half a tick)")
    add_transport_arguments(p, ROBOT_LISTEN, ROBOT_CONNECT)
    p.add_argument("--wait", type=float, default=60.0, metavar="S", help="seconds to wait for the other robots before tick 0 (default 60)")
    p.add_argument("--cmd-vel", metavar="TOPIC", help="also publish each action as a ROS 2 geometry_msgs/Twist on TOPIC (rmw_zenoh)")
    p.add_argument("--ros-domain", type=int, default=0, metavar="N", help="ROS_DOMAIN_ID of --cmd-vel (default 0)")


def settings_from(args) -> RobotSettings:
    return RobotSettings(
        export=Path(args.export),
        agent=args.agent,
        rate=args.rate,
        deadline=args.deadline,
        wait=args.wait,
        team=args.team,
        endpoints=endpoints_from(args, ROBOT_LISTEN, ROBOT_CONNECT),
        cmd_vel=args.cmd_vel,
        ros_domain=args.ros_domain,
    )


def main(argv: list[str] | None = None) -> int:
    """``python -m hetmarl.deploy.robot_process``: ``hetmarl robot`` without the CLI's other imports."""
    return run_as_module("hetmarl robot", add_robot_arguments, settings_from, run_robot, argv)


if __name__ == "__main__":
    sys.exit(main())
