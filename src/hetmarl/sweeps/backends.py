"""Where sweep runs execute: ``run_one`` (one run, in a worker) and the two backends that call it.

``run_local`` uses a pool of spawned worker processes on this machine; ``run_ray`` sends each
run as a Ray task (``num_cpus=1``) to a local Ray instance or a cluster. Both yield a
``RunOutcome`` per run as it completes, and a failing run never stops the others.
"""

from __future__ import annotations

import contextlib
import json
import logging
import math
import multiprocessing
import os
import signal
import socket
import threading
import time
from collections.abc import Generator
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path
from typing import Any

from hetmarl.errors import HetmarlError
from hetmarl.sweeps.spec import RESULT_FILE, RunOutcome, RunSpec, config_difference, finished_outcome
from hetmarl.threads import sigint_armed, usable_cores


def error_line(err: BaseException) -> str:
    text = str(err).strip().splitlines()
    if isinstance(err, HetmarlError):
        return text[0] if text else type(err).__name__
    return f"{type(err).__name__}: {text[0]}" if text else type(err).__name__


# --------------------------------------------------------------------------- one run
_in_run: list[bool] = [False]  # set while ``run_one`` runs in this process: Ctrl-C then stops it
_stopping: list[bool] = [False]  # set by the Ctrl-C that stops the run: a second one must not cut its save short


def run_one(run: RunSpec, out: str) -> RunOutcome:
    """Train one run to completion in ``out/run_id``: resume it if it has a checkpoint, else start it.

    Never raises for a bad run: the error comes back as a failed outcome, and so does a Ctrl-C
    before its training loop has started (nothing to save yet).
    """
    _in_run[0], _stopping[0] = True, False
    try:
        return _run_one(run, out)
    finally:
        _in_run[0] = False


def _run_one(run: RunSpec, out: str) -> RunOutcome:
    run_dir = Path(out) / run.run_id
    start = time.monotonic()
    worker = f"{socket.gethostname()}:{os.getpid()}"
    resumed = False
    try:
        from hetmarl.checkpoint import CheckpointDir, atomic_write_text
        from hetmarl.logger import read_metrics
        from hetmarl.training import TrainingInterrupted, train

        done = finished_outcome(run, run_dir)
        if done is not None:  # finished by another sweep process meanwhile
            return done
        cfg = run.config()
        # A checkpoint of another config (the sweep file or a default changed) is neither continued
        # nor overwritten: its training would be lost.
        checkpointed = CheckpointDir(run_dir, keep=1).latest() is not None
        diff = config_difference(run_dir, cfg) if checkpointed else None
        if diff is not None:
            error = f"{run_dir} holds a checkpointed run unlike the sweep's: {diff}; give another --out or delete that directory"
            return _failed(run, run_dir, error, start, worker)
        resumed = checkpointed
        try:
            if resumed:
                result = train(resume=run_dir, progress=False, iterations=cfg.train.iterations)
            else:
                result = train(cfg, out=run_dir, overwrite=True, progress=False)
        except TrainingInterrupted as stop:
            return _failed(run, run_dir, f"interrupted after iteration {stop.iteration}; rerun the sweep to continue", start, worker)
        # A run resumed at its last iteration trains nothing more; its metrics are on disk.
        metrics = result.metrics or read_metrics(run_dir / "metrics.csv")[-1]
        metrics = {k: v for k, v in metrics.items() if k != "iteration"}
        record = {
            "run_id": run.run_id,
            "scenario": run.scenario,
            "preset": run.preset,
            "params": run.params,
            "seed": run.seed,
            "overrides": run.overrides,
            "iterations": result.iterations,
            "frames": result.frames,
            "metrics": {k: (None if math.isnan(v) else v) for k, v in metrics.items()},  # strict JSON has no NaN
            "resumed": resumed,
            "wall_s": time.monotonic() - start,
            "worker": worker,
            "finished": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        }
        atomic_write_text(run_dir / RESULT_FILE, json.dumps(record, indent=2) + "\n")
        return RunOutcome(run, "done", run_dir, None, resumed, result.iterations, result.frames, metrics, time.monotonic() - start, worker)
    except KeyboardInterrupt:  # while the run was being set up, before train() handles Ctrl-C itself
        return _failed(run, run_dir, "interrupted before its first iteration; rerun the sweep to continue", start, worker, resumed)
    except Exception as err:  # noqa: BLE001 - any error of one run is reported, the sweep goes on
        return _failed(run, run_dir, error_line(err), start, worker, resumed)


def _failed(run: RunSpec, run_dir: Path, error: str, start: float, worker: str = "", resumed: bool = False) -> RunOutcome:
    return RunOutcome(run, "failed", run_dir, error, resumed, wall_s=time.monotonic() - start, worker=worker)


# --------------------------------------------------------------------------- local processes
def _sigint_in_worker(signum: int, frame) -> None:
    """An idle worker lets Ctrl-C pass (no traceback per process); a worker with a run in flight
    stops it at once, whether the run is still being set up or already training (train() then
    saves its last iteration and reports itself interrupted). A Ctrl-C can arrive twice, from the
    terminal and forwarded by the sweep: only the first stops the run."""
    if _in_run[0] and not _stopping[0]:
        _stopping[0] = True
        raise KeyboardInterrupt


def _init_worker(parent_pid: int) -> None:
    signal.signal(signal.SIGINT, _sigint_in_worker)

    # A worker orphaned by a killed sweep would keep writing into a run directory that the
    # rerun is about to resume: exit as soon as the parent is gone.
    def watch() -> None:
        while os.getppid() == parent_pid:
            time.sleep(0.5)
        os._exit(1)

    threading.Thread(target=watch, daemon=True).start()


def run_local(runs: list[RunSpec], out: Path, workers: int | None) -> Generator[RunOutcome, None, None]:
    n = max(1, min(workers or usable_cores(), len(runs)))
    # spawn, not fork: a fresh interpreter per worker shares no torch threads or locks with us.
    ctx = multiprocessing.get_context("spawn")
    pool = ProcessPoolExecutor(n, mp_context=ctx, initializer=_init_worker, initargs=(os.getpid(),))
    # No more runs submitted than there are workers: the pool hands queued runs to its workers
    # even after a Ctrl-C, which stops only the runs in flight.
    queue, in_flight = list(runs), dict[Any, RunSpec]()
    try:
        with sigint_armed():  # a sweep started with & by a script still stops on kill -INT
            while queue or in_flight:
                while queue and len(in_flight) < n:
                    run = queue.pop(0)
                    try:
                        in_flight[pool.submit(run_one, run, str(out))] = run
                    except BrokenProcessPool as err:
                        yield _worker_died(run, out, err)
                if not in_flight:
                    continue
                done, _ = wait(in_flight, return_when=FIRST_COMPLETED)
                for future in done:
                    run = in_flight.pop(future)
                    try:
                        yield future.result()
                    except Exception as err:  # BrokenProcessPool: a worker was killed (e.g. out of memory)
                        yield _worker_died(run, out, err)
    except (KeyboardInterrupt, GeneratorExit):  # GeneratorExit: the caller stopped reading outcomes (its own Ctrl-C)
        # A terminal's Ctrl-C reaches the workers too, but a SIGINT sent to the sweep alone does
        # not: pass it on, so the runs in flight save and stop instead of training to the end.
        for worker in multiprocessing.active_children():
            if worker.pid is not None:
                with contextlib.suppress(ProcessLookupError):
                    os.kill(worker.pid, signal.SIGINT)
        raise
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


def _worker_died(run: RunSpec, out: Path, err: BaseException) -> RunOutcome:
    return RunOutcome(run, "failed", out / run.run_id, f"worker process died ({error_line(err)}); rerun the sweep to resume")


# --------------------------------------------------------------------------- Ray
def import_ray():
    try:
        import ray
    except ImportError:
        raise HetmarlError("--ray needs Ray, which is not installed: pip install 'hetmarl[ray]'") from None
    return ray


def run_ray(runs: list[RunSpec], out: Path, workers: int | None, address: str) -> Generator[RunOutcome, None, None]:
    ray = import_ray()
    started = not ray.is_initialized()
    if started:
        try:
            if address == "local":
                ray.init(num_cpus=workers or usable_cores(), include_dashboard=False, logging_level=logging.WARNING)
            else:  # "auto" (the cluster this machine belongs to) or host:port / ray://host:port
                ray.init(address=address, logging_level=logging.WARNING)
        except (ConnectionError, ValueError, RuntimeError) as err:
            raise HetmarlError(f"--ray {address}: cannot start or reach Ray ({error_line(err)})") from None
    try:
        task = ray.remote(num_cpus=1)(run_one)
        # On a cluster, --workers caps the runs in flight; otherwise Ray schedules by free CPUs.
        limit = workers or len(runs)
        queue, in_flight = list(runs), dict[Any, RunSpec]()
        while queue or in_flight:
            while queue and len(in_flight) < limit:
                run = queue.pop(0)
                in_flight[task.remote(run, str(out))] = run
            ready, _ = ray.wait(list(in_flight), num_returns=1)
            for ref in ready:
                run = in_flight.pop(ref)
                try:
                    yield ray.get(ref)
                except Exception as err:  # the task's worker or node died (Ray already retried it)
                    yield RunOutcome(run, "failed", out / run.run_id, f"Ray task failed ({error_line(err)}); rerun the sweep to resume")
    finally:
        if started:
            ray.shutdown()
