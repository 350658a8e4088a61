"""One share of an iteration's collection, and the worker process that collects a share.

``collect_share`` is what every share does each iteration: go on from its episodes in progress,
or start a segment (staggered or from a reset), and collect its rollout. The trainer's process
runs it for its own share; each other share runs in a ``Worker``, a process of its own that
keeps its own TeamEnv and episodes in progress (``hetmarl.collection`` plans the shares, seeds
them and joins their rollouts).

Messages travel as ``torch.save`` bytes over a socket and are read back with ``weights_only``: no
shared memory, nothing but tensors, numbers and strings. A worker ignores Ctrl-C (the trainer
saves and stops it) and exits when the trainer closes it. A worker whose trainer has gone, at any
moment of its life (starting, collecting, replying), exits quietly with status 0: it sees the
socket close, or a write to it fail, or (while it is busy collecting) that its parent process is
no longer the trainer that started it.
"""

from __future__ import annotations

import io
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from dataclasses import fields
from multiprocessing.connection import Connection
from pathlib import Path

import torch

from hetmarl.config import Config
from hetmarl.config_text import config_from_dict
from hetmarl.envs import TeamEnv
from hetmarl.errors import HetmarlError
from hetmarl.models import build_model
from hetmarl.ppo import Carry, EpisodeStats, NonFiniteError, Rollout, collect_segment, staggered_start


def collect_share(
    env: TeamEnv,
    model: torch.nn.Module,
    sampler: torch.Generator,
    carry: Carry | None,
    steps: int,
    limit: int,
    continues: bool,
    stagger: int,
) -> tuple[Rollout, EpisodeStats, Carry | None]:
    """One share's rollout: from ``carry``, or (``stagger`` > 1) from a staggered start whose
    episodes spread over ``stagger`` rollouts, or from a reset."""
    if stagger > 1:
        carry = staggered_start(env, model, steps, stagger, sampler)
    return collect_segment(env, model, steps, sampler, False, carry, limit, continues)


def pack(obj) -> bytes:
    buffer = io.BytesIO()
    torch.save(obj, buffer)
    return buffer.getvalue()


def unpack(data: bytes):
    return torch.load(io.BytesIO(data), weights_only=True)


class Worker:
    """One worker process and the trainer's end of its socket.

    The worker is a fresh interpreter running this module (``python -m hetmarl.collection_worker FD``),
    not a ``multiprocessing`` child: those re-run the user's main script on start-up, which fails
    in any script that builds a Trainer without an ``if __name__ == "__main__"`` guard."""

    def __init__(self, cfg: Config, num_envs: int, seed: int):
        ours, theirs = socket.socketpair()
        package_root = str(Path(__file__).resolve().parents[1])  # found by the worker as it is found here
        env = os.environ | {"PYTHONPATH": os.pathsep.join(filter(None, [package_root, os.environ.get("PYTHONPATH")]))}
        self.process = subprocess.Popen(
            [sys.executable, "-m", "hetmarl.collection_worker", str(theirs.fileno()), str(os.getpid())],
            pass_fds=[theirs.fileno()],
            env=env,
            start_new_session=True,
        )
        theirs.close()
        self.conn = Connection(ours.detach())
        self.send({"config": cfg.to_dict(), "num_envs": num_envs, "seed": seed})

    def wait_ready(self) -> None:
        raise_error(self.reply())

    def send(self, message: dict) -> None:
        """Send ``message``; a worker that has died is left to ``reply``, which reports it."""
        try:
            self.conn.send_bytes(pack(message))
        except OSError:
            pass

    def reply(self) -> dict:
        """The worker's answer to its last message; a worker that died answers with an error."""
        try:
            return unpack(self.conn.recv_bytes())
        except (EOFError, OSError):
            try:
                code: int | None = self.process.wait(timeout=5)  # its socket closed: it is exiting
            except subprocess.TimeoutExpired:
                code = None
            message = f"a collection worker (pid {self.process.pid}) ended unexpectedly (exit code {code})"
            return {"error": "HetmarlError", "message": message}

    def close(self) -> None:
        self.send({"close": True})
        # Closed before waiting: a worker still collecting (after Ctrl-C) then fails to send its
        # reply and exits, instead of waiting for it to be read.
        self.conn.close()
        try:
            self.process.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.process.kill()
            self.process.wait()


def raise_error(reply: dict) -> None:
    """A worker's error, raised here as the trainer's own (a NaN policy stays a NonFiniteError)."""
    if "error" in reply:
        kind = NonFiniteError if reply["error"] == "NonFiniteError" else HetmarlError
        raise kind(reply["message"])


def rollout_of(reply: dict) -> tuple[Rollout, EpisodeStats]:
    episodes = reply["episodes"]
    return Rollout(**reply["rollout"]), EpisodeStats(episodes["returns"], episodes["success"], episodes["extras"])


PARENT_WATCH = 0.5  # seconds between two looks at the trainer's pid


def watch_parent(parent: int) -> None:
    """Exit quietly once ``parent`` is no longer this process's parent (the trainer was killed):
    a worker in the middle of a collection would otherwise finish it for no one."""

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(PARENT_WATCH)
        os._exit(0)

    threading.Thread(target=watch, name="watch-trainer", daemon=True).start()


def serve(conn: Connection) -> None:
    """A worker's life: build its share's env and a model, then collect on request until closed;
    returns as soon as the trainer's end of the socket is gone."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the trainer's to handle
    try:
        _serve(conn)
    except (EOFError, OSError):  # the trainer has gone: a closed socket, a broken pipe
        return


def _serve(conn: Connection) -> None:
    setup = unpack(conn.recv_bytes())
    try:
        cfg = config_from_dict(setup["config"])
        torch.set_num_threads(cfg.train.threads)
        env = TeamEnv(cfg.env, setup["num_envs"], "cpu", seed=setup["seed"])
        model = build_model(cfg.model, env).eval()
    except Exception as err:  # e.g. a scenario that fails to build: the trainer reports it
        conn.send_bytes(pack({"error": type(err).__name__, "message": str(err)}))
        return
    conn.send_bytes(pack({"ready": True}))
    sampler, carry = torch.Generator(), None
    while True:
        job = unpack(conn.recv_bytes())
        if "close" in job:
            return
        try:
            model.load_state_dict(job["state"])
            env.seed(job["seed"])
            sampler.manual_seed(job["seed"])
            for name, value in job["overrides"].items():
                env.set_scenario_param(name, value)
            rollout, episodes, carry = collect_share(
                env, model, sampler, carry, job["steps"], job["limit"], job["continues"], job["stagger"]
            )
        except Exception as err:
            reply: dict[str, object] = {"error": type(err).__name__, "message": str(err)}
        else:
            stats = {"returns": episodes.returns, "success": episodes.success, "extras": episodes.extras}
            reply = {"rollout": {f.name: getattr(rollout, f.name) for f in fields(Rollout)}, "episodes": stats}
        conn.send_bytes(pack(reply))  # fails (OSError) if the trainer stopped during this collection


if __name__ == "__main__":  # a worker process (``Worker``): the socket's descriptor, the trainer's pid
    if len(sys.argv) > 2:
        watch_parent(int(sys.argv[2]))
    serve(Connection(int(sys.argv[1])))
