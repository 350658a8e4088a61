"""``hetmarl deploy-local RUN``: the sim-plant and one process per robot on this machine (Fig. 8 from
separate processes).

It exports the run (or takes ``--export DIR``), starts ``python -m hetmarl.deploy.plant`` and one
``python -m hetmarl.deploy.robot_process`` per robot (the code of ``hetmarl sim-plant`` and
``hetmarl robot``, started without the rest of the CLI, so that a robot is up in well under a
second), joined by zenoh on a free loopback port under a team name of their own, and passes their
output through: the plant prints the task completion every second and what was lost at the end.

Each child runs in its own session, so a Ctrl-C in the terminal reaches deploy-local alone, which
forwards it to every child, waits for them to finish their tick and close their sessions, and
exits with 130. The children start with the two stop signals blocked (``stopping.signals_blocked``),
so a forwarded Ctrl-C that finds one still importing waits for its handler instead of raising
there. When the plant ends the run, the robots end too. When deploy-local itself is killed, its
children see their parent gone and stop (``stopping.watch_parent``). The temporary export is
removed as soon as every robot has loaded its networks (a robot reads its files once), so not even
a ``kill -9`` leaves it behind after that.

Exit statuses: ``EXIT_OK`` when the run ended with every robot, 2 for bad input (here, or reported
by the plant), ``EXIT_ROBOT_DIED`` when the run ended but a robot died or failed during it,
``EXIT_PLANT_DIED`` when the plant died or failed (the robots are stopped), 130 on Ctrl-C (143 on
SIGTERM).
"""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO

from hetmarl.deploy.runtime import read_manifest
from hetmarl.deploy.stopping import PARENT_ENV, SCRATCH_ENV, Stop, signals_blocked, stop_on_signals
from hetmarl.deploy.transport import check_team
from hetmarl.errors import HetmarlError
from hetmarl.rundir import RunDir

GRACE = 10.0  # seconds a child gets to stop after a signal before it is killed
START_GRACE = 60.0  # the same for a child still starting (importing torch, building its world)
POLL = 0.1

EXIT_OK = 0
EXIT_BAD_INPUT = 2
EXIT_ROBOT_DIED = 3
"""The plant ended the run, but at least one robot died or failed during it."""
EXIT_PLANT_DIED = 4
"""The plant died (killed by a signal) or failed; the robots were stopped."""


@dataclass
class LocalSettings:
    run: Path
    export: Path | None = None
    checkpoint: str = "last"
    plant_args: list[str] = field(default_factory=list)
    """Passed to the plant as they are: --steps, --rate, --delay, --vel-noise, --drop, --log, ..."""
    rate: float = 20.0
    lockstep: bool = False
    timeout: float = 10.0
    team: str | None = None
    port: int | None = None


def free_port() -> int:
    """A TCP port on the loopback that is free now (the plant binds it a moment later)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def ended(code: int) -> str:
    """An exit status in words: "exited with status 2", "was killed by SIGKILL"."""
    if code < 0:
        try:
            return f"was killed by {signal.Signals(-code).name}"
        except ValueError:
            return f"was killed by signal {-code}"
    return f"exited with status {code}"


class Child:
    """One child process whose output lines are passed through as they come."""

    def __init__(self, name: str, argv: list[str], out_lock: threading.Lock, scratch: Path | None):
        self.name = name
        env = {**os.environ, "PYTHONUNBUFFERED": "1", PARENT_ENV: str(os.getpid())}
        if scratch is not None:
            env[SCRATCH_ENV] = str(scratch)
        # own session: a terminal's Ctrl-C reaches deploy-local only, which forwards it once
        with signals_blocked():
            self.proc = subprocess.Popen(
                argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, bufsize=1, start_new_session=True, env=env
            )
        self.loaded = threading.Event()
        """Set at the child's first line of output, which a robot prints once its networks are loaded."""
        self.readers = [
            threading.Thread(target=self._pass, args=(stream, target, out_lock, loaded), daemon=True)
            for stream, target, loaded in ((self.proc.stdout, sys.stdout, self.loaded), (self.proc.stderr, sys.stderr, None))
        ]
        for r in self.readers:
            r.start()
        self.reported = False

    @staticmethod
    def _pass(stream: IO[str] | None, target: IO[str], lock: threading.Lock, loaded: threading.Event | None) -> None:
        for line in stream or ():
            if loaded is not None:
                loaded.set()
            with lock:
                target.write(line)
                target.flush()

    @property
    def code(self) -> int | None:
        return self.proc.poll()

    def signal(self, signum: int) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signum)

    def finish(self, seconds: float | None = None) -> int:
        """Wait up to ``seconds`` (default: ``GRACE``, or ``START_GRACE`` before its first line),
        then kill; returns the exit status (negative: killed by a signal)."""
        if seconds is None:
            seconds = GRACE if self.loaded.is_set() else START_GRACE
        try:
            self.proc.wait(seconds)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        for r in self.readers:
            r.join(1.0)
        return self.proc.returncode


def commands(s: LocalSettings, export: Path, n: int, endpoint: str, team: str) -> list[tuple[str, list[str]]]:
    python = [sys.executable, "-m"]
    net = ["--team", team]
    plant = [*python, "hetmarl.deploy.plant", str(s.run), "--listen", endpoint, "--rate", f"{s.rate:g}", *net, *s.plant_args]
    if s.lockstep:
        plant += ["--lockstep", "--timeout", f"{s.timeout:g}"]
    out = [("plant", plant)]
    for i in range(n):
        robot = [*python, "hetmarl.deploy.robot_process", str(export), "--agent", str(i), "--connect", endpoint, "--rate", f"{s.rate:g}"]
        if s.lockstep:  # wait for every neighbour as the plant waits for every action: bit-for-bit reproducible
            robot += ["--deadline", f"{s.timeout:g}"]
        out.append((f"robot {i}", [*robot, *net]))
    return out


def say(line: str) -> None:
    print(f"deploy-local: {line}", flush=True)


def supervise(children: list[Child], stop: Stop, when_loaded=None) -> int:
    """Until the plant exits (then the robots, which it told to end) or a stop; returns the exit
    status. ``when_loaded()`` is called once every robot has loaded its networks."""
    plant, robots = children[0], children[1:]
    while plant.code is None and not stop.requested:
        for r in robots:
            if r.code is not None and r.code != 0 and not r.reported:
                r.reported = True
                say(f"{r.name} (pid {r.proc.pid}) {ended(r.code)} during the run; the others go on without it")
        if when_loaded is not None and all(r.loaded.is_set() for r in robots):
            when_loaded()
            when_loaded = None
        stop.wait(POLL)
    if stop.requested:
        for c in children:
            c.signal(signal.SIGINT)
        codes = [c.finish() for c in children]
        say("stopped; " + ", ".join(f"{c.name} exited with {code}" for c, code in zip(children, codes)))
        return stop.exit_code
    code = plant.finish(0)
    if code != 0:  # the plant failed or died: the robots would wait for it forever
        for r in robots:
            r.signal(signal.SIGINT)
        codes = [r.finish() for r in robots]
        if code == EXIT_BAD_INPUT:  # its one line (robots not ready, a bad value) is printed above
            return EXIT_BAD_INPUT
        stopped = ", ".join(f"{r.name} exited with {c}" for r, c in zip(robots, codes))
        say(f"the plant (pid {plant.proc.pid}) {ended(code)}; the run did not end; robots stopped ({stopped})")
        return EXIT_PLANT_DIED
    lost = []
    for r in robots:
        status = r.finish()
        if status != 0:
            lost.append(f"{r.name} {ended(status)}")
    if lost:
        say(f"the run ended, but not with every robot: {'; '.join(lost)}")
        return EXIT_ROBOT_DIED
    return EXIT_OK


def deploy_local(s: LocalSettings) -> int:
    run = RunDir(s.run)
    cfg = run.config
    team = check_team(s.team or f"local-{os.getpid()}")
    # Not a TemporaryDirectory: it may be gone (removed once the robots have loaded, or by an
    # orphaned child) before the end of the block.
    scratch = Path(tempfile.mkdtemp(prefix="hetmarl-deploy-local-")) if s.export is None else None
    try:
        export = s.export
        if scratch is not None:
            from hetmarl.deploy.export import export_run

            export = export_run(s.run, scratch / "export", s.checkpoint).out
        assert export is not None
        manifest = read_manifest(export)
        if manifest["scenario"] != cfg.env.scenario:
            raise HetmarlError(f"--export {str(export)!r} is a {manifest['scenario']} team; the run {run.name!r} is {cfg.env.scenario}")
        endpoint = f"tcp/127.0.0.1:{s.port or free_port()}"
        lock = threading.Lock()
        with stop_on_signals() as stop:
            children: list[Child] = []
            try:
                for name, argv in commands(s, Path(export), manifest["n_agents"], endpoint, team):
                    children.append(Child(name, argv, lock, scratch))
                pids = ", ".join(f"{c.name} pid {c.proc.pid}" for c in children)
                say(f"{manifest['n_agents']} robots and the plant on {endpoint}, team {team!r} ({pids})")
                remove = None if scratch is None else lambda: shutil.rmtree(scratch, ignore_errors=True)
                return supervise(children, stop, remove)
            finally:
                for c in children:  # whatever went wrong above, leave no process behind
                    if c.code is None:
                        c.signal(signal.SIGINT)
                        c.finish()
    finally:
        if scratch is not None:
            shutil.rmtree(scratch, ignore_errors=True)
