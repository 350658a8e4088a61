"""``hetmarl deploy-local RUN``: the sim-plant and one process per robot on this machine (Fig. 8 from
separate processes).

It exports the run (or takes ``--export DIR``), starts ``python -m hetmarl.deploy.plant`` and one
``python -m hetmarl.deploy.robot_process`` per robot (the code of ``hetmarl sim-plant`` and
``hetmarl robot``, started without the rest of the CLI, so that a robot is up in well under a
second), joined by zenoh on a free loopback port under a team name of their own, and passes their
output through: the plant prints the task completion every second and what was lost at the end.

Each child runs in its own session, so a Ctrl-C in the terminal reaches deploy-local alone, which
forwards it to every child, waits for them to finish their tick and close their sessions, and
exits with 130. When the plant ends the run, the robots end too.
"""

from __future__ import annotations

import os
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
from hetmarl.deploy.stopping import Stop, stop_on_signals
from hetmarl.deploy.transport import check_team
from hetmarl.errors import HetmarlError
from hetmarl.rundir import RunDir

GRACE = 10.0  # seconds a child gets to stop after a signal before it is killed
POLL = 0.1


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


class Child:
    """One child process whose output lines are passed through as they come."""

    def __init__(self, name: str, argv: list[str], out_lock: threading.Lock):
        self.name = name
        env = {**os.environ, "PYTHONUNBUFFERED": "1"}
        # own session: a terminal's Ctrl-C reaches deploy-local only, which forwards it once
        self.proc = subprocess.Popen(
            argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, bufsize=1, start_new_session=True, env=env
        )
        self.readers = [
            threading.Thread(target=self._pass, args=(stream, target, out_lock), daemon=True)
            for stream, target in ((self.proc.stdout, sys.stdout), (self.proc.stderr, sys.stderr))
        ]
        for r in self.readers:
            r.start()
        self.reported = False

    @staticmethod
    def _pass(stream: IO[str] | None, target: IO[str], lock: threading.Lock) -> None:
        for line in stream or ():
            with lock:
                target.write(line)
                target.flush()

    @property
    def code(self) -> int | None:
        return self.proc.poll()

    def signal(self, signum: int) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signum)

    def finish(self, seconds: float) -> int:
        """Wait up to ``seconds``, then kill; returns the exit status (negative: killed by a signal)."""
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


def supervise(children: list[Child], stop: Stop) -> int:
    """Until the plant exits (then the robots, which it told to end) or a stop; returns the exit status."""
    plant, robots = children[0], children[1:]
    while plant.code is None and not stop.requested:
        for r in robots:
            if r.code is not None and r.code != 0 and not r.reported:
                r.reported = True
                print(f"deploy-local: {r.name} exited with status {r.code}; the others go on without it", flush=True)
        stop.wait(POLL)
    if stop.requested:
        for c in children:
            c.signal(signal.SIGINT)
        codes = [c.finish(GRACE) for c in children]
        print("deploy-local: stopped; " + ", ".join(f"{c.name} exited with {code}" for c, code in zip(children, codes)), flush=True)
        return stop.exit_code
    code = plant.finish(0)
    for r in robots:
        if code != 0:  # the plant failed (its error is printed above): the robots would wait forever
            r.signal(signal.SIGINT)
        status = r.finish(GRACE)
        if status != 0 and not r.reported:
            print(f"deploy-local: {r.name} exited with status {status}", flush=True)
    return code


def deploy_local(s: LocalSettings) -> int:
    run = RunDir(s.run)
    cfg = run.config
    team = check_team(s.team or f"local-{os.getpid()}")
    with tempfile.TemporaryDirectory(prefix="hetmarl-deploy-local-") as scratch:
        export = s.export
        if export is None:
            from hetmarl.deploy.export import export_run

            export = export_run(s.run, Path(scratch) / "export", s.checkpoint).out
        manifest = read_manifest(export)
        if manifest["scenario"] != cfg.env.scenario:
            raise HetmarlError(f"--export {str(export)!r} is a {manifest['scenario']} team; the run {run.name!r} is {cfg.env.scenario}")
        endpoint = f"tcp/127.0.0.1:{s.port or free_port()}"
        lock = threading.Lock()
        with stop_on_signals() as stop:
            children: list[Child] = []
            try:
                for name, argv in commands(s, Path(export), manifest["n_agents"], endpoint, team):
                    children.append(Child(name, argv, lock))
                pids = ", ".join(f"{c.name} pid {c.proc.pid}" for c in children)
                print(f"deploy-local: {manifest['n_agents']} robots and the plant on {endpoint}, team {team!r} ({pids})", flush=True)
                return supervise(children, stop)
            finally:
                for c in children:  # whatever went wrong above, leave no process behind
                    if c.code is None:
                        c.signal(signal.SIGINT)
                        c.finish(GRACE)
