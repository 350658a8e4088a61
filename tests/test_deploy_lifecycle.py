"""``hetmarl deploy-local`` when something dies: the launcher, the plant, a robot, or a Ctrl-C at
any moment. Every process of a team is found by its pid (its command line carries the team's
name, unique to the test), and none may be left once deploy-local is gone; nor may the temporary
export (deploy-local's TMPDIR is the test's own directory, where other libraries may leave files
of their own: only deploy-local's count)."""

import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from conftest import exported_runs
from hetmarl.deploy.local import EXIT_PLANT_DIED, EXIT_ROBOT_DIED

CASES = {"hetgppo": ("give_way", "hetgppo", [])}
SLOW = 120.0  # seconds: a busy 2-core machine takes tens of seconds to start torch in three processes


@pytest.fixture(scope="module")
def teams(tmp_path_factory):
    return exported_runs(tmp_path_factory, CASES)


def team_pids(team: str) -> list[int]:
    """The pids of the live processes whose command line names ``--team team``."""
    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            args = (entry / "cmdline").read_bytes().split(b"\0")
            state = (entry / "stat").read_text().rsplit(")", 1)[1].split()[0]
        except OSError:  # gone meanwhile
            continue
        if state != "Z" and any(a == b"--team" and b == team.encode() for a, b in zip(args, args[1:])):
            found.append(int(entry.name))
    return found


def wait_until(done, seconds=SLOW, every=0.05) -> bool:
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        if done():
            return True
        time.sleep(every)
    return bool(done())


class Launch:
    """``hetmarl deploy-local`` as a user starts it, with its output collected line by line."""

    def __init__(self, tmp: Path, run: Path, *extra: str):
        self.team = f"life-{os.getpid()}-{time.monotonic_ns()}"
        self.scratch = tmp / "scratch"
        self.scratch.mkdir()
        argv = [sys.executable, "-m", "hetmarl", "deploy-local", str(run), "--team", self.team, *extra]
        env = {**os.environ, "TMPDIR": str(self.scratch)}
        # Started as a shell starts a command: SIGINT and SIGTERM at their defaults and unblocked,
        # whatever this test process's earlier tests left in its own signal state.
        self.proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, preexec_fn=_as_from_a_shell)
        self.out: list[str] = []
        self.err: list[str] = []
        streams = ((self.proc.stdout, self.out), (self.proc.stderr, self.err))
        self.readers = [threading.Thread(target=self._read, args=(s, lines), daemon=True) for s, lines in streams]
        for r in self.readers:
            r.start()

    @staticmethod
    def _read(stream, lines):
        for line in stream:
            lines.append(line)

    def leftovers(self) -> list[str]:
        """deploy-local's temporary directories still on disk."""
        return [p.name for p in self.scratch.iterdir() if p.name.startswith("hetmarl-deploy-local-")]

    def saw(self, text: str) -> bool:
        return any(text in line for line in list(self.out))

    def pids(self) -> dict[str, int]:
        """The children's pids from deploy-local's first line: {"plant": ..., "robot 0": ...}."""
        first = next(line for line in self.out if "robots and the plant on" in line)
        return {name: int(pid) for name, pid in re.findall(r"(plant|robot \d+) pid (\d+)", first)}

    def finish(self, seconds=SLOW) -> int:
        try:
            code = self.proc.wait(seconds)
        finally:
            if self.proc.poll() is None:
                self.proc.kill()
                self.proc.wait()
        for r in self.readers:
            r.join(5)
        return code

    def text(self) -> str:
        return "".join(self.out) + "".join(self.err)

    def cleanup(self) -> None:
        """Whatever a failing test left: killed, so that no later test shares the machine with it."""
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()
        for pid in team_pids(self.team):
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass


@pytest.fixture
def launch(tmp_path):
    started: list[Launch] = []

    def start(run, *extra):
        started.append(Launch(tmp_path, run, *extra))
        return started[-1]

    yield start
    for s in started:
        s.cleanup()


def test_kill_9_of_deploy_local_leaves_no_robot_nor_its_temporary_export(teams, launch):
    run, _ = teams("hetgppo")
    d = launch(run, "--steps", "100000", "--quiet")
    assert wait_until(lambda: d.saw("tick 0")), d.text()
    assert len(set(team_pids(d.team)) - {d.proc.pid}) == 3  # the plant and two robots
    assert wait_until(lambda: d.leftovers() == [], seconds=5)  # the export is removed once the robots have loaded it
    d.proc.kill()
    d.finish()
    assert wait_until(lambda: not team_pids(d.team), seconds=15), f"left running: {team_pids(d.team)}"
    assert d.leftovers() == []


def test_kill_9_of_deploy_local_while_the_children_start_leaves_nothing(teams, launch):
    run, _ = teams("hetgppo")
    d = launch(run, "--steps", "100000", "--quiet")
    assert wait_until(lambda: d.saw("robots and the plant on")), d.text()
    d.proc.kill()  # the export is still on disk and the plant is importing torch
    d.finish()
    assert wait_until(lambda: not team_pids(d.team), seconds=SLOW), f"left running: {team_pids(d.team)}"
    assert wait_until(lambda: d.leftovers() == [], seconds=5), d.leftovers()


def test_a_killed_plant_is_reported_in_one_line_with_its_own_exit_status(teams, launch):
    _, export = teams("hetgppo")
    run = export.parent / "run"
    d = launch(run, "--export", str(export), "--steps", "100000")
    assert wait_until(lambda: d.saw("tick    20")), d.text()
    os.kill(d.pids()["plant"], signal.SIGKILL)
    assert d.finish() == EXIT_PLANT_DIED, d.text()
    said = [line for line in d.out if line.startswith("deploy-local: the plant")]
    assert len(said) == 1 and "was killed by SIGKILL" in said[0], d.text()
    assert "Traceback" not in d.text()
    assert not team_pids(d.team)


def test_a_robot_that_died_during_the_run_is_in_the_summary_and_the_exit_status(teams, launch):
    run, export = teams("hetgppo")
    d = launch(run, "--export", str(export), "--steps", "400", "--quiet")  # 20 s in real time
    assert wait_until(lambda: d.saw("tick 0")), d.text()
    os.kill(d.pids()["robot 1"], signal.SIGKILL)
    assert d.finish() == EXIT_ROBOT_DIED, d.text()
    assert "robot 1" in d.out[-1] and "was killed by SIGKILL" in d.out[-1] and "the run ended" in d.out[-1], d.out[-1]
    assert not team_pids(d.team)


def maps_mention(pid: int, word: str) -> bool:
    try:
        return word in Path(f"/proc/{pid}/maps").read_text()
    except OSError:
        return False


def _as_from_a_shell() -> None:
    """Start deploy-local with SIGINT and SIGTERM as an interactive shell's foreground job has
    them. A test run started in the background by a non-interactive shell (``pytest &``, as CI
    harnesses often do) inherits SIGINT ignored, and so would every child it starts: a Ctrl-C
    sent before deploy-local installs its own handlers would then be lost."""
    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, signal.SIG_DFL)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT, signal.SIGTERM})


MOMENTS = {
    # the parser is importing torch (its shared library is being mapped)
    "imports": lambda d: maps_mention(d.proc.pid, "libtorch"),
    # the temporary export directory exists: the export is under way
    "export": lambda d: bool(d.leftovers()),
    # the children have just been started (they are still importing)
    "children": lambda d: d.saw("robots and the plant on"),
}


@pytest.mark.parametrize("moment", list(MOMENTS))
def test_ctrl_c_at_any_moment_is_exit_130_without_a_traceback_and_leaves_nothing(teams, launch, moment):
    run, _ = teams("hetgppo")
    d = launch(run, "--steps", "100000", "--quiet")
    assert wait_until(lambda: MOMENTS[moment](d), every=0.005), d.text()
    d.proc.send_signal(signal.SIGINT)
    assert d.finish() == 130, d.text()
    assert "Traceback" not in d.text() and "KeyboardInterrupt" not in d.text(), d.text()
    assert not team_pids(d.team), team_pids(d.team)
    assert d.leftovers() == []
    if moment == "children":
        assert "plant exited with 130, robot 0 exited with 130, robot 1 exited with 130" in d.text(), d.text()
