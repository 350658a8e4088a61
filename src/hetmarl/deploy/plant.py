"""``hetmarl sim-plant RUN_OR_SCENARIO``: the simulator in the loop, as the robots' world.

The plant is the team's clock. Each tick t it publishes every robot's observation (tagged t, with
the messages the drop model takes from that robot), collects the actions the robots send back for
t, steps the world with them (zero for a robot whose action is not in by the tick's end) and logs
the tick. In real time (the default) tick t starts at t / rate seconds and its actions must be in
by the next tick; ``--lockstep`` instead waits for every live robot's action (up to ``--timeout``)
and steps as fast as they answer, which makes a run reproducible to the last bit.

It waits for every robot to announce that it is ready before tick 0, and ends the run by telling
the robots so (they exit). Ctrl-C stops it after the current tick, without ending the robots'
run (a real deployment's robots outlive their simulator). World and conditions: ``deploy.world``.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from collections import defaultdict
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import IO, TYPE_CHECKING

from hetmarl.deploy import wire
from hetmarl.deploy.inbox import Inbox
from hetmarl.deploy.stopping import Stop, run_as_module, stop_on_signals
from hetmarl.deploy.transport import PLANT_LISTEN, Endpoints, Transport, add_transport_arguments, check_team, endpoints_from, open_transport
from hetmarl.errors import HetmarlError

if TYPE_CHECKING:
    from hetmarl.deploy.world import SimWorld

SLACK = 0.1  # share of a tick the plant may start it late before it shifts its clock


@dataclass
class PlantSettings:
    subject: str
    overrides: list[str] = field(default_factory=list)
    steps: int | None = None
    rate: float = 20.0
    delay: int = 0
    vel_noise: float = 0.0
    obs_noise: float = 0.0
    drop: float = 0.0
    seed: int | None = None
    """None: hetmarl eval's seed."""
    lockstep: bool = False
    timeout: float = 10.0
    wait: float = 60.0
    log: Path | None = None
    team: str = "default"
    endpoints: Endpoints = field(default_factory=lambda: Endpoints([PLANT_LISTEN], []))
    progress: bool = True

    def check(self) -> PlantSettings:
        if self.steps is not None and self.steps < 1:
            raise HetmarlError(f"--steps {self.steps} is out of range; it must be >= 1")
        for flag, value in (("--rate", self.rate), ("--timeout", self.timeout)):
            if not value > 0:
                raise HetmarlError(f"{flag} {value} is out of range; it must be > 0")
        if not self.wait >= 0:
            raise HetmarlError(f"--wait {self.wait} is out of range; it must be >= 0 (seconds)")
        check_team(self.team)
        return self


class ActionBox(Inbox):
    """The robots' actions and presence, as the zenoh callbacks deliver them."""

    def __init__(self, n: int):
        super().__init__(n)
        self.actions: dict[int, dict[int, tuple[wire.Action, float]]] = defaultdict(dict)
        self.alive: set[int] = set()
        self.ready: set[int] = set()
        self.collected = -1
        self.late = 0

    def on_act(self, _key: str, payload: bytes) -> None:
        a = self.decoded(wire.decode_act, payload)
        if a is None:
            return
        with self.cond:
            if a.tick <= self.collected:
                self.late += 1
            elif 0 <= a.robot < self.n:
                self.actions[a.tick][a.robot] = (a, time.perf_counter())
                self.cond.notify_all()

    def wait_ready(self, seconds: float, stop: Stop) -> list[int]:
        """Wait for every robot's ready token; returns those still missing."""
        until = time.perf_counter() + seconds
        with self.cond:
            self.wait_until(lambda: len(self.ready) >= self.n, until, stop)
            return sorted(set(range(self.n)) - self.ready)

    def collect(self, tick: int, until: float, stop: Stop) -> dict[int, tuple[wire.Action, float]]:
        """The actions for ``tick`` in by ``until``; sooner once every live robot has answered."""
        with self.cond:  # held from the wait to the cut-off, so an action is either collected or late
            self.wait_until(lambda: self.alive <= self.actions[tick].keys(), until, stop)
            got = dict(self.actions[tick])
            self.collected = tick
            for t in [t for t in self.actions if t <= tick]:
                del self.actions[t]
            return got


@dataclass
class Tally:
    """What the run lost, and how long the round trips took."""

    n: int
    ticks: int = 0
    actions: list[int] = field(default_factory=list)
    dropped: int = 0
    links: int = 0
    missing: int = 0
    rtt_ms: list[float] = field(default_factory=list)
    overruns: int = 0
    first_complete: float | None = None
    last_completion: float | None = None

    def __post_init__(self) -> None:
        self.actions = [0] * self.n


class Plant:
    def __init__(self, settings: PlantSettings, world: SimWorld, transport: Transport):
        self.s, self.world, self.transport = settings, world, transport
        self.n = world.n
        self.keys = wire.Keys(settings.team)
        self.box = ActionBox(self.n)
        transport.subscribe(self.keys.act("*"), self.box.on_act)
        transport.watch(self.keys.alive("*"), self.box.presence(self.box.alive))
        transport.watch(self.keys.ready("*"), self.box.presence(self.box.ready))
        self.tally = Tally(self.n)

    def wait_for_robots(self, stop: Stop) -> None:
        missing = self.box.wait_ready(self.s.wait, stop)
        if missing and not stop.requested:
            where = ", ".join(self.s.endpoints.listen)
            raise HetmarlError(
                f"robots {missing} of {self.n} were not ready within {self.s.wait:g} s (team {self.s.team!r}, plant listening on {where})"
            )

    def run(self, steps: int, stop: Stop, log: IO[str] | None) -> bool:
        """Play ``steps`` ticks; False if stopped before the end."""
        period = 1.0 / self.s.rate
        began = start = time.perf_counter()  # ``start`` moves when the plant shifts its clock; ``began`` does not
        for t in range(steps):
            due = start + t * period
            if not self.s.lockstep:
                if stop.wait(due - time.perf_counter()):
                    return False
                late = time.perf_counter() - due
                if late > SLACK * period:  # the plant itself ran late: shift its clock rather than cut the robots' time
                    self.tally.overruns += 1
                    start, due = start + late, due + late
            if stop.requested:
                return False
            obs, lost = self.world.observation(), self.world.draw_lost()
            sent = time.perf_counter()
            for i in range(self.n):
                self.transport.publish(self.keys.obs(i), wire.encode_obs(wire.Observation(t, i, obs[i], lost[i])))
            until = sent + self.s.timeout if self.s.lockstep else due + period
            got = self.box.collect(t, until, stop)
            if stop.requested:
                return False
            result = self.world.apply([got[i][0].action if i in got else None for i in range(self.n)])
            record = self.record(t, time.perf_counter() - began, obs, lost, got, sent, result)
            if log is not None:
                log.write(json.dumps(record) + "\n")
            if self.s.progress and (t + 1) % max(1, round(self.s.rate)) == 0:
                print(self.progress(t, result, got), flush=True)
        self.transport.publish(self.keys.control, wire.encode_end(steps))
        return True

    def record(self, t: int, elapsed: float, obs, lost, got, sent: float, result: dict) -> dict:
        tally = self.tally
        tally.ticks += 1
        robots: list[dict | None] = []
        for i in range(self.n):
            if i not in got:
                robots.append(None)
                continue
            a, arrived = got[i]
            tally.actions[i] += 1
            tally.missing += len(a.missing)
            tally.rtt_ms.append((arrived - sent) * 1e3)
            robots.append(
                {
                    "neighbours": a.neighbours,
                    "dropped": a.dropped,
                    "missing": a.missing,
                    "out_of_range": a.out_of_range,
                    "inference_us": a.inference_us,
                    "wait_us": a.wait_us,
                    "rtt_us": int((arrived - sent) * 1e6),
                }
            )
        tally.links += self.n * (self.n - 1)
        tally.dropped += sum(len(x) for x in lost)
        c = result["completion"]
        if c is not None:
            tally.last_completion = c
            if c >= 1.0 and tally.first_complete is None:
                tally.first_complete = (t + 1) / self.s.rate
        return {
            "tick": t,
            "time": round(elapsed, 6),
            "obs": obs.tolist(),
            "lost": lost,
            "actions": [got[i][0].action.tolist() if i in got else None for i in range(self.n)],
            "applied": result["applied"].tolist(),
            "reward": result["reward"],
            "completion": c,
            "success": result["success"],
            "robots": robots,
        }

    def progress(self, t: int, result: dict, got: dict) -> str:
        c, s = result["completion"], result["success"]
        task = f"completion {c:.2f}" if c is not None else f"reward {statistics.fmean(result['reward']):+.3f}"
        if s is not None:
            task += f"  success {int(s)}"
        return f"t {(t + 1) / self.s.rate:6.1f} s  tick {t + 1:5d}  {task}  actions in {len(got)}/{self.n}"

    def summary(self, finished: bool) -> list[str]:
        """The report of what the run did and what it lost, one line each."""
        s, k = self.tally, self.tally.ticks
        mode = "lock-step" if self.s.lockstep else f"real time, {self.s.rate:g} Hz"
        lines = [f"plant: {k} ticks ({mode}){'' if finished else ', stopped before the end'}"]
        if s.last_completion is not None:
            done = f"first 1.00 at {s.first_complete:.2f} s" if s.first_complete is not None else "never 1.00"
            lines.append(f"completion: {s.last_completion:.2f} at the end ({done})")
        per = ", ".join(f"robot {i} {a}" for i, a in enumerate(s.actions))
        lines.append(f"actions in time: {sum(s.actions)} of {k * self.n} ({per}); a missing action is applied as zero")
        share = f" ({100 * s.dropped / s.links:.1f} %)" if s.links else ""
        lines.append(
            f"robot-to-robot messages: {s.dropped} of {s.links} dropped by --drop {self.s.drop:g}{share}; "
            f"{s.missing} more missing (late, lost in transport, or from a robot gone); {self.box.late} late actions"
        )
        if s.rtt_ms:
            rtt = sorted(s.rtt_ms)
            p95 = rtt[min(len(rtt) - 1, int(0.95 * len(rtt)))]
            lines.append(f"round trip (observation out, action in): median {statistics.median(rtt):.2f} ms, p95 {p95:.2f} ms")
        if s.overruns:
            lines.append(f"the plant started {s.overruns} ticks late by over {SLACK:.0%} of a tick and shifted its clock (a busy machine)")
        return lines

    def summary_record(self) -> dict:
        rtt = self.tally.rtt_ms
        median = statistics.median(rtt) if rtt else None
        return {"summary": {**asdict(self.tally), "rtt_ms": None, "rtt_median_ms": median, "late_actions": self.box.late}}


def run_plant(settings: PlantSettings) -> int:
    """The whole process: 0 at the end of the run, 130 on Ctrl-C (143 on SIGTERM)."""
    # torch and VMAS only here: ``hetmarl --help`` and the robots' processes never import them
    from hetmarl.deploy.world import SimWorld, world_config
    from hetmarl.evaluate import EVAL_SEED
    from hetmarl.threads import torch_threads

    settings.check()
    if settings.seed is None:
        settings.seed = EVAL_SEED
    cfg, what = world_config(settings.subject, settings.overrides)
    steps = settings.steps or cfg.env.episode_steps
    with stop_on_signals() as stop, torch_threads(1):  # one world: more threads only cost
        world = SimWorld(cfg, settings.seed, settings.delay, settings.vel_noise, settings.obs_noise, settings.drop)
        log = open(settings.log, "w") if settings.log is not None else None  # closed in the finally below
        try:
            with open_transport(settings.endpoints) as transport:
                plant = Plant(settings, world, transport)
                if log is not None:
                    header = {k: str(v) if isinstance(v, Path) else v for k, v in asdict(settings).items()}
                    log.write(json.dumps({"plant": {**header, "scenario": cfg.env.scenario, "n_agents": world.n, "steps": steps}}) + "\n")
                print(f"plant: {what}, {world.n} robots, {steps} ticks, team {settings.team!r}; waiting for the robots", flush=True)
                plant.wait_for_robots(stop)
                if not stop.requested:
                    print(f"plant: all {world.n} robots ready; tick 0", flush=True)
                finished = not stop.requested and plant.run(steps, stop, log)
                for line in plant.summary(finished):
                    print(line, flush=True)
                if log is not None:
                    log.write(json.dumps(plant.summary_record()) + "\n")
                    print(f"wrote {settings.log}", flush=True)
        finally:
            if log is not None:
                log.close()
    return stop.exit_code if stop.requested else 0


def add_plant_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("subject", metavar="RUN_OR_SCENARIO", help="a run directory (its world), or a scenario as hetmarl train sets it up")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE", help="override, e.g. env.kwargs.n_agents=3")
    add_world_arguments(p)
    p.add_argument("--wait", type=float, default=60.0, metavar="S", help="seconds to wait for the robots before tick 0 (default 60)")
    add_transport_arguments(p, PLANT_LISTEN, None)


def add_world_arguments(p: argparse.ArgumentParser) -> None:
    """The run of the simulated world, which ``sim-plant`` and ``deploy-local`` share."""
    p.add_argument("--steps", type=int, help="ticks to run (default: the scenario's episode length)")
    p.add_argument("--rate", type=float, default=20.0, metavar="HZ", help="ticks per second in real time (default 20: give_way's 50 ms)")
    add_condition_arguments(p)
    p.add_argument("--seed", type=int, help="seeds the world, its noise and the drops (default: hetmarl eval's seed)")
    p.add_argument("--lockstep", action="store_true", help="wait for every live robot's action instead of keeping real time (reproducible)")
    p.add_argument("--timeout", type=float, default=10.0, metavar="S", help="--lockstep: seconds to wait for an action (default 10)")
    p.add_argument("--log", type=Path, metavar="FILE.jsonl", help="write every tick (observations, actions, what was lost) as JSON lines")
    p.add_argument("--quiet", action="store_true", help="no completion line every second")


def add_condition_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--delay", type=int, default=0, metavar="STEPS", help="apply each action STEPS ticks late (default 0)")
    p.add_argument("--vel-noise", type=float, default=0.0, metavar="S", help="U(-S, S) noise on the observed velocities (default 0)")
    p.add_argument("--obs-noise", type=float, default=0.0, metavar="S", help="U(-S, S) noise on every observed value (default 0)")
    p.add_argument("--drop", type=float, default=0.0, metavar="P", help="each robot loses each robot-to-robot message with probability P")


def settings_from(args) -> PlantSettings:
    return PlantSettings(
        subject=args.subject,
        overrides=args.overrides,
        steps=args.steps,
        rate=args.rate,
        delay=args.delay,
        vel_noise=args.vel_noise,
        obs_noise=args.obs_noise,
        drop=args.drop,
        seed=args.seed,
        lockstep=args.lockstep,
        timeout=args.timeout,
        wait=args.wait,
        log=args.log,
        team=args.team,
        endpoints=endpoints_from(args, PLANT_LISTEN, None),
        progress=not args.quiet,
    )


def main(argv: list[str] | None = None) -> int:
    """``python -m hetmarl.deploy.plant``: ``hetmarl sim-plant`` without the CLI's other imports."""
    return run_as_module("hetmarl sim-plant", add_plant_arguments, settings_from, run_plant, argv)


if __name__ == "__main__":
    sys.exit(main())
