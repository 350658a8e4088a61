"""Sweeps: expansion and validation, then real (tiny) trainings on worker processes and on Ray."""

import csv
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from hetmarl.cli import main
from hetmarl.errors import HetmarlError
from hetmarl.logger import read_metrics
from hetmarl.sweeps import run_sweep
from hetmarl.sweeps.spec import RESULT_FILE, _labels, expand, load_sweep

# ~1 s of training per run on het_mass; a checkpoint every iteration so that resumes have one.
TINY_SET = {"ppo.batch_size": 400, "ppo.minibatch_size": 200, "ppo.epochs": 1, "train.iterations": 2, "train.checkpoint_every": 1}


def sweep_dict(**changes) -> dict:
    spec = {"name": "tiny", "scenario": "het_mass", "preset": "fast", "set": dict(TINY_SET), "grid": {"model.name": ["gppo", "hetgppo"]}}
    spec.update(changes)
    return spec


def learned(metrics: dict) -> dict:
    """The metrics that depend on the training only (not on wall-clock); NaN as None, to compare."""
    return {k: (None if v != v else v) for k, v in metrics.items() if not k.startswith("time/")}


def result(run_dir: Path) -> dict:
    return json.loads((run_dir / RESULT_FILE).read_text())


# --------------------------------------------------------------------------- expansion
def test_expand_is_the_product_with_stable_safe_ids():
    spec = load_sweep(sweep_dict(grid={"model.name": ["gppo", "hetgppo"], "env.obs_noise": [0.0, 0.1, 0.2]}, seeds=[0, 1]))
    runs = expand(spec)
    assert len(runs) == 2 * 3 * 2
    assert runs[0].run_id == "name=gppo,obs_noise=0.0,seed=0"
    assert [r.seed for r in runs] == [0] * 6 + [1] * 6  # seeds outermost
    assert len({r.run_id for r in runs}) == len(runs)
    assert all(re.fullmatch(r"[A-Za-z0-9._=,-]+", r.run_id) for r in runs)
    assert [r.run_id for r in expand(spec)] == [r.run_id for r in runs]
    cfg = runs[-1].config()
    assert (cfg.model.name, cfg.env.obs_noise, cfg.train.seed, cfg.ppo.batch_size) == ("hetgppo", 0.2, 1, 400)
    # One update thread per run unless the sweep file says otherwise (runs share the cores).
    assert runs[-1].overrides == {"train.update_threads": 1, **TINY_SET, "model.name": "hetgppo", "env.obs_noise": 0.2, "train.seed": 1}
    assert cfg.train.update_threads == 1


def test_ids_of_awkward_values_stay_safe_and_distinct():
    runs = expand(load_sweep(sweep_dict(grid={"env.pos_slice": [[0, 2], [1, 3]]})))
    assert all(re.fullmatch(r"[A-Za-z0-9._=,-]+", r.run_id) for r in runs)
    assert runs[0].run_id != runs[1].run_id
    assert _labels(["model.name", "env.kwargs.name"]) == {"model.name": "model.name", "env.kwargs.name": "env.kwargs.name"}


def test_a_file_with_only_the_required_keys(tmp_path):
    path = tmp_path / "s.yaml"
    path.write_text("name: minimal\nscenario: het_mass\n")
    spec = load_sweep(path)
    assert (spec.preset, spec.set, spec.grid, spec.seeds) == ("fast", {}, {}, [0])
    assert [r.run_id for r in expand(spec)] == ["seed=0"]


@pytest.mark.parametrize(
    "changes, words",
    [
        ({"grd": {}}, ["'grd'", "grid", "seeds"]),
        ({"grid": {"model.nme": ["gppo"]}}, ["model.nme", "name, hidden"]),
        ({"grid": {"model.name": []}}, ["model.name", "non-empty list"]),
        ({"grid": {"model.name": "gppo"}}, ["model.name", "list"]),
        ({"grid": {"model.name": ["gppo", "gppo"]}}, ["'gppo' twice"]),
        ({"grid": {"model.name": ["gppo", "nope"]}}, ["name=nope", "'nope'", "hetgppo"]),
        ({"grid": {"env.kwargs.mass_nose": [1]}}, ["mass_nose", "mass_noise"]),
        ({"set": {"train.seed": 3}}, ["train.seed", "seeds"]),
        ({"set": {"ppo.lr": "fast"}}, ["ppo.lr", "'fast'"]),
        ({"seeds": [0, -1]}, ["seeds", "-1"]),
        ({"preset": "slow"}, ["'slow'", "paper, fast"]),
        ({"name": "a/b"}, ["'a/b'"]),
        ({"scenario": None}, ["scenario"]),
    ],
)
def test_bad_sweeps_are_refused_with_one_line(changes, words):
    with pytest.raises(HetmarlError) as err:
        expand(load_sweep(sweep_dict(**changes)))
    message = str(err.value)
    assert "\n" not in message
    for w in words:
        assert w in message


def test_cli_bad_input_is_exit_2_before_anything_runs(tmp_path, capsys):
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(sweep_dict(grid={"model.name": ["gppo", "nope"]})))
    assert main(["sweep", str(path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "nope" in err[0]
    assert not (tmp_path / "out").exists()
    path.write_text(yaml.safe_dump(sweep_dict()))
    assert main(["sweep", str(path), "--out", str(tmp_path / "out"), "--workers", "0"]) == 2
    assert "--workers" in capsys.readouterr().err


# --------------------------------------------------------------------------- local backend
@pytest.fixture(scope="module")
def local_sweep(tmp_path_factory):
    """gppo and hetgppo, seed 0, trained on 2 worker processes."""
    out = tmp_path_factory.mktemp("sweep") / "out"
    reported = []
    outcomes = run_sweep(load_sweep(sweep_dict()), out_dir=out, workers=2, report=reported.append)
    return out, outcomes, reported


def test_local_sweep_trains_every_run(local_sweep):
    out, outcomes, reported = local_sweep
    assert [o.status for o in outcomes] == ["done", "done"], [o.error for o in outcomes]
    assert sorted(o.run_id for o in reported) == sorted(o.run_id for o in outcomes)
    for o in outcomes:
        assert o.run_dir == out.resolve() / o.run_id
        cfg = yaml.safe_load((o.run_dir / "config.yaml").read_text())
        assert cfg["model"]["name"] == o.run.params["model.name"] and cfg["ppo"]["batch_size"] == 400
        assert not o.resumed and o.iterations == 2 and o.frames == 800
        assert int(o.worker.rsplit(":", 1)[1]) != os.getpid()  # trained in a worker process
        saved = result(o.run_dir)
        assert saved["iterations"] == 2 and saved["params"] == o.run.params and saved["metrics"]["rollout/success"] is None
        last_row = read_metrics(o.run_dir / "metrics.csv")[-1]
        assert saved["metrics"]["rollout/reward_mean"] == pytest.approx(last_row["rollout/reward_mean"])
    rows = (out / "summary.csv").read_text().splitlines()
    assert rows[0].startswith("run_id,status,seed,model.name,iterations") and len(rows) == 3
    assert all(",done,0," in r for r in rows[1:])
    parsed = list(csv.DictReader(rows))
    assert [r["run_dir"] for r in parsed] == [o.run_id for o in outcomes]  # relative to the summary: no machine paths
    assert load_sweep(out / "sweep.yaml") == load_sweep(sweep_dict())  # the record reads back as the sweep


def test_rerun_skips_finished_runs_untouched(local_sweep):
    out, outcomes, _ = local_sweep
    mtimes = [(o.run_dir / RESULT_FILE).stat().st_mtime_ns for o in outcomes]
    again = run_sweep(load_sweep(sweep_dict()), out_dir=out)
    assert [o.status for o in again] == ["skipped", "skipped"]
    assert [learned(o.metrics) for o in again] == [learned(o.metrics) for o in outcomes]
    assert [(o.run_dir / RESULT_FILE).stat().st_mtime_ns for o in outcomes] == mtimes
    # The rewritten summary still says what the runs are: finished.
    assert [r["status"] for r in csv.DictReader((out / "summary.csv").open())] == ["done", "done"]


def test_finished_runs_of_another_config_are_refused(local_sweep):
    out, _, _ = local_sweep
    changed = sweep_dict(set={**TINY_SET, "ppo.lr": 0.002})
    with pytest.raises(HetmarlError, match="ppo.lr is 0.001 there and 0.002 in the sweep"):
        run_sweep(load_sweep(changed), out_dir=out)
    shorter = sweep_dict(set={**TINY_SET, "train.iterations": 1})
    with pytest.raises(HetmarlError, match="train.iterations is 2 there and 1 in the sweep"):
        run_sweep(load_sweep(shorter), out_dir=out)


def test_precision_auto_is_what_each_run_resolved_when_it_started(local_sweep):
    out, outcomes, _ = local_sweep
    recorded = yaml.safe_load((outcomes[0].run_dir / "config.yaml").read_text())["train"]["precision"]
    assert recorded in ("fp32", "bf16")  # resolved for this machine, never "auto"
    assert [o.status for o in run_sweep(load_sweep(sweep_dict()), out_dir=out)] == ["skipped", "skipped"]
    other = "bf16" if recorded == "fp32" else "fp32"
    with pytest.raises(HetmarlError, match=f"train.precision is '{recorded}' there and '{other}' in the sweep"):
        run_sweep(load_sweep(sweep_dict(set={**TINY_SET, "train.precision": other})), out_dir=out)


def test_a_longer_sweep_extends_finished_runs(local_sweep, tmp_path):
    src, outcomes, _ = local_sweep
    out = tmp_path / "out"
    shutil.copytree(src, out)
    longer = sweep_dict(set={**TINY_SET, "train.iterations": 3})
    again = run_sweep(load_sweep(longer), out_dir=out)
    assert [(o.status, o.resumed, o.iterations) for o in again] == [("done", True, 3), ("done", True, 3)], [o.error for o in again]
    for before, after in zip(outcomes, again):
        rows = read_metrics(after.run_dir / "metrics.csv")
        assert [r["iteration"] for r in rows] == [1, 2, 3]
        # The first two iterations are the finished run's own, not trained again.
        assert learned(rows[1]) == learned(read_metrics(before.run_dir / "metrics.csv")[1])
        assert yaml.safe_load((after.run_dir / "config.yaml").read_text())["train"]["iterations"] == 3


def test_interrupted_runs_resume_and_others_restart(local_sweep, tmp_path):
    src, outcomes, _ = local_sweep
    out = tmp_path / "out"
    shutil.copytree(src, out)
    gppo, hetgppo = (out / o.run_id for o in outcomes)
    (gppo / RESULT_FILE).unlink()
    (gppo / "checkpoints" / "iter_000002.pt").unlink()  # killed during iteration 2
    (hetgppo / RESULT_FILE).unlink()
    shutil.rmtree(hetgppo / "checkpoints")  # killed before its first checkpoint
    again = run_sweep(load_sweep(sweep_dict()), out_dir=out, workers=2)
    assert [(o.status, o.resumed) for o in again] == [("done", True), ("done", False)], [o.error for o in again]
    assert [r["iteration"] for r in read_metrics(gppo / "metrics.csv")] == [1, 2]
    # Iterations are seeded from (seed, iteration): the resumed and restarted runs replay exactly.
    assert [learned(o.metrics) for o in again] == [learned(o.metrics) for o in outcomes]


def test_an_interrupted_run_of_another_config_is_left_as_it_is(local_sweep, tmp_path):
    """A checkpointed run that the changed sweep would train differently fails with one line, and
    its checkpoint and metrics stay: restarting it would throw its training away."""
    src, outcomes, _ = local_sweep
    out = tmp_path / "out"
    shutil.copytree(src, out)
    runs = [out / o.run_id for o in outcomes]

    def files() -> list[dict[str, bytes]]:
        return [{p.name: p.read_bytes() for p in [run / "metrics.csv", *sorted((run / "checkpoints").iterdir())]} for run in runs]

    for run in runs:
        (run / RESULT_FILE).unlink()  # killed after its last checkpoint
    before = files()
    again = run_sweep(load_sweep(sweep_dict(set={**TINY_SET, "ppo.lr": 0.002})), out_dir=out, workers=1)
    for outcome in again:
        assert outcome.status == "failed" and "ppo.lr is 0.001 there and 0.002 in the sweep" in (outcome.error or ""), outcome
    assert files() == before


def _live_processes_in_group(pgid: int) -> list[int]:
    live = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            state, _, group = stat.read_text().rsplit(")", 1)[1].split()[:3]
        except (OSError, ValueError):
            continue  # the process ended while we looked
        if int(group) == pgid and state != "Z":
            live.append(int(stat.parent.name))
    return live


def test_killed_sweep_resumes_where_it_stopped(tmp_path):
    path = tmp_path / "sweep.yaml"
    path.write_text(yaml.safe_dump(sweep_dict(set={**TINY_SET, "train.iterations": 3}, seeds=[0, 1])))
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "hetmarl", "sweep", str(path), "--out", str(out), "--workers", "2"]
    # Its own process group, so that the test can see its workers go.
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    deadline = time.monotonic() + 120
    while not list(out.glob(f"*/{RESULT_FILE}")):
        assert proc.poll() is None and time.monotonic() < deadline, "the sweep ended or stalled before a run finished"
        time.sleep(0.02)
    os.kill(proc.pid, signal.SIGKILL)  # the sweep process only: its workers must notice and exit
    proc.wait()
    if sys.platform.startswith("linux"):
        deadline = time.monotonic() + 15
        while _live_processes_in_group(proc.pid) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not _live_processes_in_group(proc.pid), "orphaned workers kept running"
    finished = {p.parent.name: p.stat().st_mtime_ns for p in out.glob(f"*/{RESULT_FILE}")}
    assert 1 <= len(finished) < 4

    rerun = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert rerun.returncode == 0, rerun.stderr
    skipped = {line.split()[2] for line in rerun.stdout.splitlines() if " skipped " in line}
    assert skipped == set(finished)
    assert f"{4 - len(finished)} done, {len(finished)} skipped, 0 failed of 4 runs" in rerun.stdout
    for run_dir in (p for p in out.iterdir() if p.is_dir()):
        assert result(run_dir)["iterations"] == 3
        assert [r["iteration"] for r in read_metrics(run_dir / "metrics.csv")] == [1, 2, 3]
    assert {p.parent.name: p.stat().st_mtime_ns for p in out.glob(f"*/{RESULT_FILE}") if p.parent.name in finished} == finished


def _started_from_a_script() -> None:
    """A new session (so the test sees every worker), and SIGINT ignored, as a command that a
    script starts with ``&`` inherits it."""
    os.setsid()
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def test_a_sigint_sent_to_a_background_sweep_alone_stops_its_runs(tmp_path):
    """``hetmarl sweep ... &`` from a script, then ``kill -INT`` of the sweep's own pid: the
    workers get no signal from a terminal, so the sweep must pass it on; the runs in flight save
    their last iteration, nothing outlives the sweep, and the same command continues them."""
    path = tmp_path / "sweep.yaml"
    path.write_text(yaml.safe_dump(sweep_dict(set={**TINY_SET, "train.iterations": 10_000})))
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "hetmarl", "sweep", str(path), "--out", str(out), "--workers", "2"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, preexec_fn=_started_from_a_script)
    deadline = time.monotonic() + 120
    metrics = [out / run / "metrics.csv" for run in ("name=gppo,seed=0", "name=hetgppo,seed=0")]
    while not all(m.is_file() and m.read_text().count("\n") >= 3 for m in metrics):
        assert proc.poll() is None and time.monotonic() < deadline, "the sweep ended or stalled before both runs trained"
        time.sleep(0.05)
    os.kill(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "Traceback" not in err and "rerun the same command to continue" in err
    deadline = time.monotonic() + 15
    while _live_processes_in_group(proc.pid) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not _live_processes_in_group(proc.pid), "workers outlived the sweep"
    for m in metrics:
        rows = read_metrics(m)
        saved = sorted(m.parent.glob("checkpoints/iter_*.pt"))
        assert rows and saved, (m, err)
        assert int(saved[-1].stem.split("_")[1]) == rows[-1]["iteration"] < 10_000, ([p.name for p in saved], rows[-1], err)


def test_a_ctrl_c_while_a_workers_run_is_set_up_stops_that_run(tmp_path, monkeypatch):
    """A pool worker as run_local starts one: a Ctrl-C that comes while the run builds its env
    and model stops the run then, not after it has trained to the end."""
    from hetmarl.sweeps import backends
    from hetmarl.training import trainer as train_module

    real_init = train_module.Trainer.__init__

    def init(self, *args, **kwargs):
        os.kill(os.getpid(), signal.SIGINT)  # the terminal's Ctrl-C reaches every worker of the pool
        real_init(self, *args, **kwargs)

    monkeypatch.setattr(train_module.Trainer, "__init__", init)
    previous = signal.getsignal(signal.SIGINT)
    try:
        backends._init_worker(os.getppid())
        run = expand(load_sweep(sweep_dict(set={**TINY_SET, "train.iterations": 3})))[0]
        outcome = backends.run_one(run, str(tmp_path / "out"))
        os.kill(os.getpid(), signal.SIGINT)  # idle again: a Ctrl-C passes without a trace
    finally:
        signal.signal(signal.SIGINT, previous)
    assert outcome.status == "failed" and "interrupted before its first iteration" in outcome.error, outcome
    assert not (tmp_path / "out" / run.run_id / RESULT_FILE).exists()


def test_a_failing_run_does_not_stop_the_others(tmp_path, capsys):
    # VMAS accepts the kwarg but fails on the value when it builds the world: only that run fails.
    path = tmp_path / "sweep.yaml"
    path.write_text(yaml.safe_dump(sweep_dict(grid={"env.kwargs.blue_mass": [2, "heavy"]})))
    out = tmp_path / "out"
    assert main(["sweep", str(path), "--out", str(out), "--workers", "2"]) == 1
    stdout = capsys.readouterr().out
    assert re.search(r"failed +blue_mass=heavy,seed=0: TypeError: ", stdout)
    assert re.search(r"done +blue_mass=2,seed=0 +reward -?\d", stdout)
    assert "1 done, 0 skipped, 1 failed of 2 runs" in stdout
    assert (out / "blue_mass=2,seed=0" / RESULT_FILE).is_file()
    assert not (out / "blue_mass=heavy,seed=0").exists()  # failed before any file was written
    summary = (out / "summary.csv").read_text()
    assert ",failed," in summary and "TypeError" in summary


# --------------------------------------------------------------------------- Ray
def test_ray_missing_is_a_clear_error(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # what `import ray` sees where Ray is not installed
    with pytest.raises(HetmarlError, match=r"needs Ray.*pip install 'hetmarl\[ray\]'"):
        run_sweep(load_sweep(sweep_dict()), out_dir=tmp_path / "out", ray="local")
    assert not (tmp_path / "out").exists()


def test_ray_local_backend(local_sweep, tmp_path):
    ray = pytest.importorskip("ray")
    _, local, _ = local_sweep
    outcomes = run_sweep(load_sweep(sweep_dict()), out_dir=tmp_path / "out", workers=2, ray="local")
    assert [o.status for o in outcomes] == ["done", "done"], [o.error for o in outcomes]
    assert all(int(o.worker.rsplit(":", 1)[1]) != os.getpid() for o in outcomes)  # Ray worker processes
    assert all((o.run_dir / RESULT_FILE).is_file() for o in outcomes)
    assert [learned(o.metrics) for o in outcomes] == [learned(o.metrics) for o in local]  # same runs, same numbers
    assert not ray.is_initialized()  # we started it, so we shut it down
