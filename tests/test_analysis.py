"""Analyses of the paper's §6 evidence: vector-field symmetry, noise sweeps, training curves."""

import csv
import json
import math
import shutil

import numpy as np
import pytest
import torch
import yaml

from hetmarl.analysis import asymmetry, normalise, parse_levels, vector_field, vector_fields
from hetmarl.analysis.noise_sweep import NoiseSweep, model_curves, noise_sweep, random_team_reward
from hetmarl.cli import main
from hetmarl.config import resolve_config
from hetmarl.envs import TeamEnv
from hetmarl.evaluate import evaluate, load_run, policy_for
from hetmarl.logger import read_metrics
from hetmarl.plots import training_curves
from hetmarl.train import train

TINY = ["ppo.batch_size=800", "ppo.minibatch_size=400", "ppo.epochs=2", "train.iterations=2"]
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _train(root, name, scenario="het_mass", model="gppo", extra=()):
    cfg = resolve_config(scenario, "fast", overrides=[f"model.name={model}", *TINY, *extra])
    return train(cfg, out=root / name, tensorboard=False, progress=False).run_dir


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """Real tiny runs: GPPO and HetGPPO on het_mass, and a 3-agent navigation run."""
    root = tmp_path_factory.mktemp("analysis")
    nav = ["env.kwargs.n_agents=3", "env.max_steps=20", "ppo.batch_size=40", "ppo.minibatch_size=40", "train.iterations=1"]
    return {
        "gppo": _train(root, "gppo"),
        "hetgppo": _train(root, "hetgppo", model="hetgppo"),
        "three": _train(root, "three", scenario="navigation", extra=nav),
    }


def clone(src, dst, env=None, metrics=None):
    """A copy of a run with edited config.yaml ``env`` keys and/or metrics rows (cheap fake runs)."""
    shutil.copytree(src, dst)
    if env:
        data = yaml.safe_load((dst / "config.yaml").read_text())
        data["env"].update(env)
        (dst / "config.yaml").write_text(yaml.safe_dump(data))
    if metrics is not None:
        with open(dst / "metrics.csv", newline="") as f:
            rows = list(csv.DictReader(f))
        rows = metrics(rows)
        with open(dst / "metrics.csv", "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=list(rows[0]))
            w.writeheader()
            w.writerows(rows)
    return dst


def run_cli(capsys, *argv):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


# --------------------------------------------------------------------------- pure definitions
def test_normalise_hand_numbers():
    assert normalise(5.0, r_random=-5.0, r_best=15.0) == pytest.approx(0.5)
    assert normalise(15.0, -5.0, 15.0) == 1.0 and normalise(-5.0, -5.0, 15.0) == 0.0
    assert normalise([-15.0, 25.0], -5.0, 15.0).tolist() == pytest.approx([-0.5, 1.5])  # noise can go below random
    with pytest.raises(ValueError, match="not above the random team"):
        normalise(1.0, r_random=2.0, r_best=2.0)


def test_parse_levels():
    assert parse_levels("0:2:5") == pytest.approx([0.0, 0.5, 1.0, 1.5, 2.0])
    assert parse_levels("0.3:0.3:1") == [0.3]
    assert len(parse_levels("0:2:50")) == 50


def test_pooled_std_over_runs_matches_one_big_sample():
    # Two runs of one model, 2 episodes each: normalised episodes [0.1, 0.3] and [0.3, 0.5].
    episodes = {"a": [0.1, 0.3], "b": [0.3, 0.5]}
    rows = [
        {"run": r, "model": "gppo", "noise": 0.0, "episodes": 2, "normalised_mean": np.mean(e), "normalised_std": np.std(e, ddof=1)}
        for r, e in episodes.items()
    ]
    (x, mean, std) = model_curves(NoiseSweep("het_mass", [0.0], rows, 0.0, 1.0, "a"))["gppo"]
    assert mean[0] == pytest.approx(0.3)
    assert std[0] == pytest.approx(np.std([0.1, 0.3, 0.3, 0.5], ddof=1))


def test_asymmetry_of_hand_made_fields():
    axis = np.linspace(-1, 1, 9)
    a, b = np.meshgrid(axis, axis, indexing="ij")
    g = lambda p, q: np.sin(3 * p) + q**2 - 0.5 * p * q  # any function: f1 = g(v1, v2), f2 = g(v2, v1)
    symmetric = np.stack([g(a, b), g(b, a)], axis=-1)
    assert asymmetry(symmetric) < 1e-12
    pusher = np.stack([np.ones_like(a), np.zeros_like(a)], axis=-1)  # agent 1 pushes, agent 2 rests, everywhere
    assert asymmetry(pusher) == pytest.approx(math.sqrt(2))
    assert asymmetry(np.zeros((5, 5, 2))) == 0.0
    assert 0 < asymmetry(symmetric + 0.1 * pusher) < asymmetry(pusher)
    with pytest.raises(ValueError, match="shape"):
        asymmetry(np.zeros((4, 5, 2)))


# --------------------------------------------------------------------------- vector fields of real runs
def test_gppo_field_is_symmetric_and_hetgppo_is_not(runs):
    gppo, het = vector_fields([runs["gppo"], runs["hetgppo"]], noise=0.3, grid=11)
    assert np.array_equal(gppo.axis, het.axis) and gppo.axis[0] == -gppo.axis[-1]  # one common, symmetric grid
    assert gppo.field.shape == (11, 11, 2)
    assert gppo.asymmetry < 1e-5  # shared parameters: f1(a, b) = f2(b, a) up to float error
    assert het.asymmetry > 0.1  # per-agent parameters: nothing forces the mirror symmetry
    assert (gppo.model, het.model) == ("gppo", "hetgppo")


def test_field_is_the_mean_action_at_equal_positions(runs):
    res = vector_field(runs["hetgppo"], grid=5, vmax=0.4)
    assert res.axis.tolist() == pytest.approx([-0.4, -0.2, 0.0, 0.2, 0.4])
    cfg, state, _ = load_run(runs["hetgppo"])
    env = TeamEnv(cfg.env, num_envs=1)
    model = policy_for(cfg, state, env)
    obs = torch.tensor([[[0.7, -0.2, 0.4, 0.0], [0.7, -0.2, -0.2, 0.0]]])  # equal positions, v1 = 0.4, v2 = -0.2
    with torch.no_grad():
        mean, _, _ = model(obs)
    assert res.field[4, 1].tolist() == pytest.approx(mean[0, :, 0].tolist(), abs=1e-6)


def test_rollouts_start_at_rest_and_noise_only_changes_what_is_seen(runs):
    res = vector_field(runs["gppo"], noise=0.3, grid=3)
    clean, noisy = res.traces
    assert (clean.noise, noisy.noise) == (0.0, 0.3)
    assert clean.velocities.shape == (201, 2) and np.all(clean.velocities[0] == 0)  # het_mass resets at v = [0, 0]
    assert np.array_equal(clean.observed, clean.velocities[:-1])
    gap = np.abs(noisy.observed - noisy.velocities[:-1])
    assert gap.max() <= 0.3 + 1e-6 and gap.mean() > 0.05
    assert math.isfinite(clean.reward) and math.isfinite(noisy.reward)


# --------------------------------------------------------------------------- noise sweep
def test_noise_sweep_rows_and_normalisation(runs):
    sweep = noise_sweep([runs["gppo"], runs["hetgppo"]], [0.0, 0.5], episodes=4)
    assert len(sweep.rows) == 4 and {r["noise"] for r in sweep.rows} == {0.0, 0.5}
    clean = {r["run"]: r for r in sweep.rows if r["noise"] == 0.0}
    assert sweep.r_best == max(r["reward_mean"] for r in clean.values())
    assert clean[sweep.best_run]["normalised_mean"] == pytest.approx(1.0)
    # The sweep's numbers are exactly `hetmarl eval`'s, and the random team is the same on every call.
    assert clean[str(runs["gppo"])]["reward_mean"] == evaluate(runs["gppo"], episodes=4)["reward_mean"]
    assert sweep.r_random == random_team_reward(load_run(runs["gppo"])[0].env, 4)[0]
    assert sweep.r_random < sweep.r_best  # random actions waste energy on het_mass
    span = sweep.r_best - sweep.r_random
    for r in sweep.rows:
        assert r["normalised_mean"] == pytest.approx((r["reward_mean"] - sweep.r_random) / span)
        assert r["normalised_std"] == pytest.approx(r["reward_std"] / span)
        assert r["success"] is None and r["scenario"] == "het_mass"


# --------------------------------------------------------------------------- commands end to end
def test_vector_field_command(runs, tmp_path, capsys):
    out = tmp_path / "vf.png"
    code, stdout, _ = run_cli(capsys, "vector-field", runs["gppo"], runs["hetgppo"], "--grid", 7, "--out", out, "--json")
    assert code == 0 and out.read_bytes()[:8] == PNG_MAGIC
    report = json.loads(stdout)
    by_model = {r["model"]: r for r in report["runs"]}
    assert by_model["gppo"]["asymmetry"] < 1e-5 < 0.1 < by_model["hetgppo"]["asymmetry"]
    assert [t["noise"] for t in by_model["gppo"]["rollouts"]] == [0.0, 0.3]
    code, stdout, _ = run_cli(capsys, "vector-field", runs["gppo"], "--grid", 5, "--vmax", 0.5, "--noise", 0.1, "--out", out)
    assert code == 0 and "asymmetry" in stdout and f"wrote {out}" in stdout


def test_noise_sweep_command_writes_plot_and_csv(runs, tmp_path, capsys):
    out = tmp_path / "sweep.png"
    argv = ["noise-sweep", runs["gppo"], runs["hetgppo"], "--levels", "0:1:2", "--episodes", 3, "--out", out, "--no-progress"]
    code, stdout, _ = run_cli(capsys, *argv)
    assert code == 0 and out.read_bytes()[:8] == PNG_MAGIC
    with open(tmp_path / "sweep.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert list(rows[0]) == [
        "run", "model", "scenario", "noise", "reward_mean", "reward_std", "success", "normalised_mean", "normalised_std", "episodes"
    ]  # fmt: skip
    assert [(r["model"], float(r["noise"])) for r in rows] == [("gppo", 0.0), ("gppo", 1.0), ("hetgppo", 0.0), ("hetgppo", 1.0)]
    assert max(float(r["normalised_mean"]) for r in rows if r["noise"] == "0.0") == pytest.approx(1.0)
    assert all(r["success"] == "" for r in rows)
    assert "r_random" in stdout and "gppo: normalised" in stdout


def test_plot_training_command(runs, tmp_path, capsys):
    for x in ("iterations", "frames"):
        out = tmp_path / f"train-{x}.png"
        code, stdout, _ = run_cli(capsys, "plot-training", runs["gppo"], runs["hetgppo"], "--x", x, "--out", out)
        assert code == 0 and out.read_bytes()[:8] == PNG_MAGIC and "gppo: 1 run(s), 2 common iterations" in stdout


def test_training_curves_align_runs_on_common_iterations(runs, tmp_path):
    first = lambda rows: [{**rows[0], "rollout/reward_mean": str(float(rows[0]["rollout/reward_mean"]) + 2)}]
    short = clone(runs["gppo"], tmp_path / "short", metrics=first)  # only iteration 1, reward + 2
    curves = training_curves([runs["gppo"], short, runs["hetgppo"]], x="frames")
    c = curves["gppo"]
    r1 = read_metrics(runs["gppo"] / "metrics.csv")[0]
    assert c.runs == [str(runs["gppo"]), str(short)] and c.x.tolist() == [r1["time/frames"]]
    assert c.mean[0] == pytest.approx(r1["rollout/reward_mean"] + 1)
    assert c.std[0] == pytest.approx(math.sqrt(2))  # sample std of [r, r + 2]
    assert len(curves["hetgppo"].x) == 2 and curves["hetgppo"].std.tolist() == [0.0, 0.0]


def test_training_curves_of_success(runs, tmp_path):
    ok = lambda rows: [{**r, "rollout/success": str(0.25 * (i + 1))} for i, r in enumerate(rows)]
    gw = clone(runs["gppo"], tmp_path / "gw", env={"scenario": "give_way"}, metrics=ok)
    assert training_curves([gw], metric="success")["gppo"].mean.tolist() == [0.25, 0.5]


# --------------------------------------------------------------------------- bad input
@pytest.fixture(scope="module")
def bad_runs(runs, tmp_path_factory):
    root = tmp_path_factory.mktemp("bad")
    empty = root / "no_checkpoint"
    empty.mkdir()
    shutil.copy(runs["gppo"] / "config.yaml", empty / "config.yaml")
    return {
        "other": clone(runs["gppo"], root / "other", env={"scenario": "give_way"}),
        "longer": clone(runs["gppo"], root / "longer", env={"max_steps": 300}),
        "no_checkpoint": empty,
    }


BAD = [
    (["vector-field", "{three}"], ["3 agents", "2-agent"]),
    (["vector-field", "{gppo}", "{other}"], ["mix scenarios", "give_way"]),
    (["vector-field", "{gppo}", "--grid", "1"], ["--grid 1"]),
    (["vector-field", "{gppo}", "--vmax", "0"], ["--vmax 0"]),
    (["vector-field", "{gppo}", "--noise", "-0.1"], ["--noise -0.1"]),
    (["vector-field", "{gppo}", "--out", "field.txt"], ["field.txt", ".png"]),
    (["vector-field", "{no_checkpoint}"], ["no last checkpoint"]),
    (["noise-sweep", "{gppo}", "--levels", "2:1:3"], ["STOP=1.0", "below START"]),
    (["noise-sweep", "{gppo}", "--levels", "0:1:0"], ["N=0", ">= 1"]),
    (["noise-sweep", "{gppo}", "--levels=-1:1:3"], ["-1:1:3", ">= 0"]),
    (["noise-sweep", "{gppo}", "--levels", "0:1"], ["'0:1'", "START:STOP:N"]),
    (["noise-sweep", "{gppo}", "--levels", ""], ["START:STOP:N"]),
    (["noise-sweep", "{gppo}", "--levels", "0:1:1"], ["N=1"]),
    (["noise-sweep", "{gppo}", "--levels", "0:1:2", "--episodes", "0"], ["--episodes 0"]),
    (["noise-sweep", "{gppo}", "{other}", "--levels", "0:1:2"], ["mix scenarios"]),
    (["noise-sweep", "{gppo}", "{longer}", "--levels", "0:1:2"], ["max_steps 300", "one environment"]),
    (["noise-sweep", "{gppo}", "{no_checkpoint}", "--levels", "0:1:2"], ["no_checkpoint", "no last checkpoint"]),
    (["plot-training", "{gppo}", "--metric", "success"], ["het_mass defines no success"]),
    (["plot-training", "{gppo}", "{other}"], ["mix scenarios"]),
    (["plot-training", "{gppo}", "--x", "seconds"], ["--x", "seconds"]),
]


@pytest.mark.parametrize("argv, words", BAD, ids=[" ".join(a) for a, _ in BAD])
def test_bad_input_is_one_line_and_exit_2(argv, words, runs, bad_runs, tmp_path, capsys):
    paths = {**runs, **bad_runs}
    argv = [a.format(**paths) for a in argv]
    if "--out" not in argv:
        argv += ["--out", str(tmp_path / "fig.png")]
    code, _, err = run_cli(capsys, *argv, *(["--no-progress"] if argv[0] == "noise-sweep" else []))
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    for w in words:
        assert w in lines[0], lines[0]
    assert not (tmp_path / "fig.png").exists() and not (tmp_path / "fig.csv").exists()  # nothing half-written
