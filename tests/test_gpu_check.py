"""benchmarks/gpu_check.sh, the prepared GPU check, run on the CPU at a tiny size: its speed rows,
its two fig4 passes, its packing, and its deadline and a SIGTERM, which must stop a reproduce
cleanly and leave no process behind. Three runs of the script go side by side (~75 s, the deadline run's)."""

import argparse
import csv
import importlib.util
import io
import os
import signal
import subprocess
import sys
import tarfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "benchmarks" / "gpu_check.sh"

# Tiny sizes: 2-env batches of 5-step episodes for the speed rows, 2 10-step episodes per
# fig4 iteration; one update thread, as the other tests (they may share the machine).
TINY = {
    "GPU_CHECK_DEVICE": "cpu",
    "GPU_CHECK_SKIP_INSTALL": "1",
    "GPU_CHECK_WARMUP": "0",
    "GPU_CHECK_ITERATIONS": "1",
    "GPU_CHECK_SET": "env.max_steps=5 ppo.minibatch_size=5 ppo.epochs=1 train.update_threads=1",
    "GPU_CHECK_FIG4_SET": "env.max_steps=10 ppo.batch_size=20 ppo.minibatch_size=10 ppo.epochs=1 train.update_threads=1",
    "GPU_CHECK_FIG4_MIN": "5",
}
SCENARIOS, MODELS, WIDTHS, ENVS = ["give_way_paper", "joint_passage"], ["gppo", "hetgppo"], ["8"], ["2"]
FULL = {
    "GPU_CHECK_SCENARIOS": " ".join(SCENARIOS),
    "GPU_CHECK_MODELS": " ".join(MODELS),
    "GPU_CHECK_WIDTHS": " ".join(WIDTHS),
    "GPU_CHECK_ENVS": " ".join(ENVS),
    "GPU_CHECK_FIG4_FIRST": "1",
    "GPU_CHECK_FIG4_ITERATIONS": "2",
    "GPU_CHECK_FIG4_WORKERS": "1",  # one process trains both runs: half the start-up of two
    "GPU_CHECK_SECONDS": "300",
}
# The deadline: no speed section, fig4 asked for far more iterations than 75 s allow. It must fall
# after the first fig4 run has written its config.yaml, also on a loaded 2-core machine.
DEADLINE_S = 75
DEADLINE = {
    "GPU_CHECK_SPEED": "0",
    "GPU_CHECK_FIG4_FIRST": "100000",
    "GPU_CHECK_FIG4_ITERATIONS": "100000",
    "GPU_CHECK_SECONDS": str(DEADLINE_S),
    "GPU_CHECK_MARGIN": "3",
    "GPU_CHECK_FIG4_WORKERS": "1",  # gppo trains, hetgppo waits: half the load beside the full run
}


def start(tmp: Path, settings: dict) -> tuple[subprocess.Popen, float]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("GPU_CHECK_")}
    env |= TINY | settings
    env |= {"OUT": str(tmp / "out"), "GPU_CHECK_WORK": str(tmp / "work"), "GPU_CHECK_PYTHON": sys.executable}
    proc = subprocess.Popen(["bash", str(SCRIPT)], env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    return proc, time.monotonic()


# SIGTERM: the deadline run's settings with a long budget, stopped from outside once its
# reproduce has started.
SIGNALLED = DEADLINE | {"GPU_CHECK_SECONDS": "300"}


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """The three runs, started together (the other two overlap the full run): name -> (exit
    status, output, seconds from its start, or for "signal" from the SIGTERM, to its end, tmp)."""
    settings = {"full": FULL, "deadline": DEADLINE, "signal": SIGNALLED}
    tmp = {name: tmp_path_factory.mktemp(name) for name in settings}
    procs = {name: start(tmp[name], settings[name]) for name in settings}

    def finish(name):
        proc, t0 = procs[name]
        if name == "signal":  # once its reproduce has started
            started = tmp[name] / "work" / "logs" / "fig4_first.log"
            while proc.poll() is None and not started.exists() and time.monotonic() < t0 + 120:
                time.sleep(0.2)
            time.sleep(2)
            proc.send_signal(signal.SIGTERM)
            t0 = time.monotonic()
        output, _ = proc.communicate(timeout=240)
        return proc.returncode, output, time.monotonic() - t0, tmp[name]

    try:
        with ThreadPoolExecutor(len(procs)) as pool:  # each run's wall time from its own end
            return dict(zip(procs, pool.map(finish, procs)))
    finally:
        for proc, _ in procs.values():
            if proc.poll() is None:
                proc.kill()


def members(tmp: Path) -> dict[str, bytes]:
    with tarfile.open(tmp / "out" / "gpu_results.tar.gz") as tar:
        return {m.name: tar.extractfile(m).read() for m in tar.getmembers() if m.isfile()}


def survivors(tmp: Path, patience: float = 3.0) -> list[str]:
    """Processes still running, after ``patience`` seconds, with this run's work directory in their
    environment (every descendant of the script inherits GPU_CHECK_WORK), as 'pid cmdline'."""
    marker = f"GPU_CHECK_WORK={tmp / 'work'}".encode()
    end = time.monotonic() + patience
    while True:
        found = []
        for proc in Path("/proc").iterdir():
            try:
                if proc.name.isdigit() and marker in (proc / "environ").read_bytes().split(b"\0"):
                    cmdline = (proc / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
                    found.append(f"{proc.name} {cmdline}")
            except OSError:  # gone meanwhile, or not ours
                pass
        if not found or time.monotonic() > end:
            return found
        time.sleep(0.2)


def fig4_runs(files: dict[str, bytes]) -> dict[str, list[dict]]:
    """metrics.csv rows of each fig4 run in the tarball, by run directory name."""
    prefix = "gpu_results/fig4/gpu_fig4/runs/give_way_paper/"
    runs = {}
    for name, data in files.items():
        if name.startswith(prefix) and name.endswith("/metrics.csv"):
            run = name[len(prefix) : -len("/metrics.csv")]
            assert f"{prefix}{run}/config.yaml" in files, f"{run} has metrics.csv but no config.yaml"
            runs[run] = list(csv.DictReader(io.StringIO(data.decode())))
    return runs


def test_full_tiny_run(runs):
    rc, output, _, tmp = runs["full"]
    assert rc == 0, output
    out = tmp / "out"
    assert sorted(p.name for p in out.iterdir()) == ["gpu_check.log", "gpu_results.tar.gz", "summary.txt"]
    summary = (out / "summary.txt").read_text()
    assert summary.splitlines()[0].startswith("GPU: ")
    # A row per (scenario, model, width, envs) asked, measured.
    rows = {tuple(line.split()[:5]): line.split() for line in summary.splitlines() if line.startswith("cpu ")}
    asked = {("cpu", s, m, w, e) for s in SCENARIOS for m in MODELS for w in WIDTHS for e in ENVS}
    assert set(rows) == asked, summary
    for key, words in rows.items():
        frames, iter_s, fps = int(words[5]), float(words[9]), float(words[12])
        assert words[-1] == "ok", words
        assert frames == int(key[4]) * 5 and iter_s > 0 and fps == pytest.approx(frames / iter_s, rel=0.05, abs=1)
    files = members(tmp)
    assert "gpu_results/summary.txt" in files and "gpu_results/speed_cpu.tsv" in files
    # Fig. 4: both models trained, extended by the second pass to the 2 iterations asked, with a report.
    fig4 = fig4_runs(files)
    assert sorted(fig4) == ["name=gppo,seed=0", "name=hetgppo,seed=0"]
    assert all([row["iteration"] for row in logged] == ["1", "2"] for logged in fig4.values())
    report = files["gpu_results/fig4/gpu_fig4/fig4-give-way/report.md"].decode()
    assert report.startswith("# Fig. 4b") and "trained to iteration 2" in report
    assert "extended the runs to 2 iterations" in summary
    for run in fig4:  # the summary's fig4 table: run, iterations, frames (2 x 20), ...
        assert next(line.split() for line in summary.splitlines() if line.startswith(run))[:3] == [run, "2", "40"]
    assert any(n.endswith("/checkpoints/iter_000002.pt") for n in files)
    assert not survivors(tmp)


def test_deadline_stops_the_reproduce_and_packs_what_exists(runs):
    rc, output, wall, tmp = runs["deadline"]
    assert rc == 0, output
    assert wall < DEADLINE_S + 20, f"ran {wall:.0f} s against a {DEADLINE_S} s deadline"
    summary = (tmp / "out" / "summary.txt").read_text()
    assert "ended with status 124" in summary and "stopped at the deadline" in summary
    files = members(tmp)
    # Every run that started is packed (config.yaml and metrics.csv; fig4_runs checks the pair),
    # and, stopped by SIGINT, saved its last logged iteration (iteration 0 if it was still starting).
    work_runs = sorted(p.parent.name for p in (tmp / "work" / "fig4" / "gpu_fig4" / "runs" / "give_way_paper").glob("*/config.yaml"))
    fig4 = fig4_runs(files)
    assert fig4 and sorted(fig4) == work_runs, (sorted(files), work_runs)
    for run, rows in fig4.items():
        saved = sorted(n for n in files if f"/{run}/checkpoints/iter_" in n)
        last = int(rows[-1]["iteration"]) if rows else 0
        assert saved and saved[-1].endswith(f"iter_{last:06d}.pt"), (run, saved, len(rows))
    assert not any(n.endswith("report.md") for n in files)  # reproduce did not get to its report
    assert not survivors(tmp)


def test_sigterm_stops_every_child_and_packs(runs):
    rc, output, after_signal, tmp = runs["signal"]
    assert rc == 128 + signal.SIGTERM, output
    assert after_signal < 25, f"{after_signal:.0f} s from SIGTERM to the end"
    assert "stopped by SIGTERM" in (tmp / "out" / "summary.txt").read_text()
    files = members(tmp)
    assert {"gpu_results/summary.txt", "gpu_results/logs/fig4_first.log"} <= set(files)
    assert not survivors(tmp)


def helper(runs):
    """The script's Python helper, as the full run wrote it out."""
    spec = importlib.util.spec_from_file_location("gpu_check_helper", runs["full"][3] / "work" / "gpu_check_helper.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_a_row_is_skipped_only_when_it_cannot_fit(runs):
    estimate = helper(runs).estimate  # the least a row takes, from the rows measured before it
    cost = {("give_way_paper", 1024): [10.0, 14.0], ("give_way_paper", 2048): [20.0], ("joint_passage", 1024): [30.0]}
    assert estimate(cost, "give_way_paper", 1024) == 10.0  # the quickest row of that size
    assert estimate(cost, "give_way_paper", 4096) == 20.0  # the largest smaller size: more envs are not quicker
    assert estimate(cost, "give_way_paper", 512) is None and estimate(cost, "het_mass", 1024) is None


def test_the_second_fig4_pass_fits_the_time_left(runs, tmp_path, capsys):
    gpu = helper(runs)
    for run, (iterations, elapsed) in {"name=gppo,seed=0": (10, 20.0), "name=hetgppo,seed=0": (10, 25.0)}.items():
        (tmp_path / run).mkdir()
        rows = [f"{i},{elapsed * i / iterations}" for i in range(1, iterations + 1)]
        (tmp_path / run / "metrics.csv").write_text("iteration,time/elapsed_s\n" + "\n".join(rows) + "\n")

    def plan(left, target=300):
        gpu.cmd_plan(argparse.Namespace(runs=str(tmp_path), first=10, target=target, left=left, wall=45.0))
        return int(capsys.readouterr().out)

    # 2.5 s an iteration (the slower run), 20 s beside training: (200 - 1.2 x 20) / (1.1 x 2.5) = 64 more.
    assert plan(200) == 10 + 64
    assert plan(200, target=50) == 50 and plan(20) == 10


def test_a_missing_wheel_directory_is_one_line(tmp_path):
    env = {k: v for k, v in os.environ.items() if not k.startswith("GPU_CHECK_")}
    env |= {"OUT": str(tmp_path / "out"), "GPU_CHECK_WORK": str(tmp_path / "work"), "GPU_CHECK_WHEELS": str(tmp_path / "no_wheels")}
    proc = subprocess.run(["bash", str(SCRIPT)], env=env, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    err = proc.stderr.strip().splitlines()
    assert len(err) == 1 and "no wheel directory" in err[0] and "no_wheels" in err[0], proc.stderr
    assert "no wheel directory" in (tmp_path / "out" / "summary.txt").read_text()
