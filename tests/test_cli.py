"""The command line: real runs, and one clear line with exit status 2 for every bad input."""

import json
import os
import signal
import subprocess
import sys
import time

import pytest

from conftest import TINY
from hetmarl.checkpoint import CheckpointDir
from hetmarl.cli import main

SET = [a for kv in TINY for a in ("--set", kv)]


def run_cli(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def assert_one_line_error(code, err, *words):
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert "Traceback" not in err
    for w in words:
        assert w in lines[0]


@pytest.fixture
def trained_run(tmp_path_factory, capsys):
    out = tmp_path_factory.mktemp("cli") / "run"
    code, stdout, _ = run_cli(capsys, "train", "het_mass", "--model", "gppo", "--out", str(out), "--no-progress", *SET)
    assert code == 0
    assert f"run directory: {out}" in stdout and "reward" in stdout
    return out


def test_train_writes_a_complete_run_directory(trained_run):
    assert (trained_run / "config.yaml").is_file()
    assert (trained_run / "metrics.csv").read_text().count("\n") == 4  # header + 3 iterations
    assert any((trained_run / "tensorboard").iterdir())
    assert CheckpointDir(trained_run, 3).latest().name == "iter_000003.pt"


def test_eval_json(trained_run, capsys):
    code, out, _ = run_cli(capsys, "eval", str(trained_run), "--episodes", "8", "--json", "--obs-noise", "0.2")
    assert code == 0
    result = json.loads(out)
    assert result["episodes"] == 8 and result["success"] is None and result["obs_noise"] == 0.2
    assert isinstance(result["reward_mean"], float) and result["reward_std"] >= 0


def test_eval_text_and_stochastic(trained_run, capsys):
    code, out, _ = run_cli(capsys, "eval", str(trained_run), "--episodes", "4", "--stochastic")
    assert code == 0 and "reward" in out and "success n/a" in out


def test_render_gif(trained_run, tmp_path, capsys):
    gif = tmp_path / "roll.gif"
    code, out, _ = run_cli(capsys, "render", str(trained_run), "--out", str(gif), "--steps", "5")
    assert code == 0 and gif.stat().st_size > 1000 and gif.read_bytes()[:3] == b"GIF"


def test_render_mp4_is_a_real_video(trained_run, tmp_path, capsys):
    import imageio.v3 as iio

    mp4 = tmp_path / "roll.mp4"
    code, _, err = run_cli(capsys, "render", str(trained_run), "--out", str(mp4), "--steps", "5")
    assert code == 0, err
    assert mp4.read_bytes()[4:8] == b"ftyp"  # an MP4 container, not a renamed image
    frames = iio.imread(mp4, index=None, plugin="FFMPEG")
    assert frames.shape[0] == 6  # the reset frame + 5 steps
    assert frames.shape[1] % 16 == 0 and frames.shape[2] % 16 == 0  # padded to macro blocks, no rescale warning


def test_scenarios_lists_paper_defaults(capsys):
    code, out, _ = run_cli(capsys, "scenarios")
    assert code == 0
    for name in ("het_mass", "give_way", "joint_passage_size", "joint_passage"):
        assert name in out
    assert "500" in out and "goal_reached" in out
    # Each built-in scenario's fast budget is listed: quick.yaml and the README point here for it.
    from hetmarl.envs import SCENARIOS

    rows = {line.split()[0]: line.split() for line in out.splitlines()[1:] if line[:1].strip()}
    for name, spec in SCENARIOS.items():
        assert rows[name][3] == str(spec.fast["train.iterations"]), name


@pytest.mark.parametrize(
    "argv, words",
    [
        (["train", "giveway"], ["giveway", "give_way"]),
        (["train", "het_mass", "--model", "hetgpo"], ["hetgpo", "hetgppo"]),
        (["train", "give_way", "--set", "env.kwargs.u_range=0.5"], ["u_range", "v_range"]),
        (["train", "het_mass", "--set", "ppo.lrr=1"], ["ppo.lrr"]),
        (["train", "het_mass", "--set", "ppo.clip=-1"], ["ppo.clip"]),
        (["train", "het_mass", "--set", "env.pos_slice=[2, 6]"], ["env.pos_slice"]),
        (["train", "het_mass", "--preset", "turbo"], ["turbo", "fast"]),
        (["train"], ["SCENARIO"]),
        (["eval", "/nonexistent/run"], ["/nonexistent/run"]),
        (["render", "/nonexistent/run", "--out", "x.gif"], ["/nonexistent/run"]),
    ],
)
def test_bad_input_is_one_line_and_exit_2(argv, words, capsys, tmp_path):
    code, _, err = run_cli(capsys, *argv, *(["--out", str(tmp_path / "r")] if argv[0] == "train" and len(argv) > 1 else []))
    assert_one_line_error(code, err, *words)
    assert not (tmp_path / "r").exists()  # nothing written half-way


def test_existing_run_dir_and_bad_checkpoints(trained_run, capsys, tmp_path):
    code, _, err = run_cli(capsys, "train", "het_mass", "--out", str(trained_run), *SET)
    assert_one_line_error(code, err, str(trained_run), "--resume", "--overwrite")
    ckpt = CheckpointDir(trained_run, 3).latest()
    ckpt.write_bytes(ckpt.read_bytes()[:100])
    code, _, err = run_cli(capsys, "eval", str(trained_run))
    assert_one_line_error(code, err, "corrupt")
    empty = tmp_path / "empty"
    empty.mkdir()
    (empty / "config.yaml").write_text((trained_run / "config.yaml").read_text())
    code, _, err = run_cli(capsys, "eval", str(empty))
    assert_one_line_error(code, err, "no last checkpoint")
    code, _, err = run_cli(capsys, "eval", str(trained_run), "--episodes", "0")
    assert_one_line_error(code, err, "--episodes")
    code, _, err = run_cli(capsys, "render", str(trained_run), "--out", str(tmp_path / "x.avi"))
    assert_one_line_error(code, err, "x.avi", ".gif")


def test_resume_from_cli_extends_a_run(trained_run, capsys):
    code, out, _ = run_cli(capsys, "train", "--resume", str(trained_run), "--iterations", "4", "--no-progress")
    assert code == 0 and "iterations 4" in out
    code, _, err = run_cli(capsys, "train", "het_mass", "--resume", str(trained_run))
    assert_one_line_error(code, err, "--resume")


def test_a_run_stopped_inside_a_round_of_episodes_reports_the_last_rounds(tmp_path, capsys):
    # 100-step rollouts of het_mass's 200-step episodes: iteration 2 ends a round of episodes, 3 does not.
    out = tmp_path / "run"
    code, stdout, _ = run_cli(capsys, "train", "het_mass", "--out", str(out), "--no-progress", *SET, "--set", "ppo.rollout_steps=100")
    assert code == 0
    summary = stdout.strip().splitlines()[-1]
    assert "iterations 3" in summary and "(episodes ending at iteration 2)" in summary and "nan" not in summary
    ended = [line for line in (out / "metrics.csv").read_text().splitlines()[1:] if line.split(",")[1]]
    assert [line.split(",")[0] for line in ended] == ["2"]  # the one row with episode metrics


def test_ctrl_c_saves_and_exits_cleanly(tmp_path):
    out = tmp_path / "run"
    cmd = [
        sys.executable,
        "-m",
        "hetmarl",
        "train",
        "het_mass",
        "--out",
        str(out),
        "--no-progress",
        *SET,
        "--set",
        "train.iterations=10000",
        "--set",
        "train.checkpoint_every=1000",
    ]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env={**os.environ})
    deadline = time.time() + 120
    while time.time() < deadline:
        metrics = out / "metrics.csv"
        if metrics.is_file() and metrics.read_text().count("\n") >= 3:
            break
        time.sleep(0.2)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "Traceback" not in err and "--resume" in err
    saved = CheckpointDir(out, 3).latest()
    rows = (out / "metrics.csv").read_text().count("\n") - 1
    assert saved is not None and int(saved.stem.split("_")[1]) == rows
