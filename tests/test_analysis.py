"""Analyses of the paper's evidence: vector-field symmetry, noise sweeps, deployments, training budgets."""

import csv
import dataclasses
import json
import math
import shutil

import numpy as np
import pytest
import torch
import yaml

from hetmarl.analysis import asymmetry, normalise, parse_levels, vector_field, vector_fields
from hetmarl.analysis.budget import at_iteration, paper_budget, run_budget
from hetmarl.analysis.deployment import IDEAL, completion, deploy
from hetmarl.analysis.noise_sweep import BEST_RUN, NoiseSweep, model_curves, noise_sweep
from hetmarl.analysis.references import random_team_reward, reference_reward
from hetmarl.analysis.training_curves import training_curves
from hetmarl.cli import main
from hetmarl.envs import TeamEnv
from hetmarl.evaluate import evaluate, load_run, policy_for
from hetmarl.logger import read_metrics
from hetmarl.ppo.update import Batch, update
from hetmarl.presets import resolve_config
from hetmarl.training import train

TINY = ["ppo.batch_size=800", "ppo.minibatch_size=400", "ppo.epochs=2", "train.iterations=2"]
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _train(root, name, scenario="het_mass", model="gppo", extra=()):
    cfg = resolve_config(scenario, "fast", overrides=[f"model.name={model}", *TINY, *extra])
    return train(cfg, out=root / name, tensorboard=False, progress=False).run_dir


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """Real tiny runs: GPPO and HetGPPO on het_mass, a 3-agent navigation run and a give_way run."""
    root = tmp_path_factory.mktemp("analysis")
    nav = ["env.kwargs.n_agents=3", "env.max_steps=20", "ppo.batch_size=40", "ppo.minibatch_size=40", "train.iterations=1"]
    gw = ["env.max_steps=50", "ppo.batch_size=100", "ppo.minibatch_size=50", "train.iterations=1"]
    return {
        "gppo": _train(root, "gppo"),
        "hetgppo": _train(root, "hetgppo", model="hetgppo"),
        "three": _train(root, "three", scenario="navigation", extra=nav),
        "give_way": _train(root, "give_way", scenario="give_way", model="hetgppo", extra=gw),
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
    assert normalise(5.0, r_random=-5.0, r_ref=15.0) == pytest.approx(0.5)
    assert normalise(15.0, -5.0, 15.0) == 1.0 and normalise(-5.0, -5.0, 15.0) == 0.0
    assert normalise([-15.0, 25.0], -5.0, 15.0).tolist() == pytest.approx([-0.5, 1.5])  # noise can go below random
    with pytest.raises(ValueError, match="not above the random team"):
        normalise(1.0, r_random=2.0, r_ref=2.0)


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
    executed = torch.tanh(mean)  # a tanh_normal policy's deterministic action, as the robots execute it
    assert res.field[4, 1].tolist() == pytest.approx(executed[0, :, 0].tolist(), abs=1e-6)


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
    env_cfg = load_run(runs["gppo"])[0].env
    # One fixed map: 0 = the random team, 1 = the light-agent-only script, both on the sweep's episodes.
    assert (sweep.r_ref, sweep.reference) == reference_reward(env_cfg, 4)
    assert sweep.reference.startswith("script:") and sweep.r_random == random_team_reward(env_cfg, 4)[0]
    assert sweep.r_random < sweep.r_ref  # random actions waste energy on het_mass
    # Actions are sampled by default, as the authors did; the numbers are exactly `hetmarl eval --stochastic`'s.
    clean = {r["run"]: r for r in sweep.rows if r["noise"] == 0.0}
    assert clean[str(runs["gppo"])]["reward_mean"] == evaluate(runs["gppo"], episodes=4, deterministic=False)["reward_mean"]
    assert clean[str(runs["gppo"])]["reward_mean"] != evaluate(runs["gppo"], episodes=4)["reward_mean"]
    span = sweep.r_ref - sweep.r_random
    for r in sweep.rows:
        assert r["normalised_mean"] == pytest.approx((r["reward_mean"] - sweep.r_random) / span)
        assert r["normalised_std"] == pytest.approx(r["reward_std"] / span)
        assert r["success"] is None and r["scenario"] == "het_mass" and r["actions"] == "sampled"


def test_normalisation_does_not_depend_on_the_runs_compared(runs):
    both = noise_sweep([runs["gppo"], runs["hetgppo"]], [0.0], episodes=3)
    alone = noise_sweep([runs["hetgppo"]], [0.0], episodes=3)
    assert (alone.r_random, alone.r_ref) == (both.r_random, both.r_ref)
    het = lambda sw: next(r for r in sw.rows if r["model"] == "hetgppo")["normalised_mean"]  # noqa: E731
    assert het(alone) == het(both)


def test_deterministic_sweep_plays_mean_actions(runs):
    sweep = noise_sweep([runs["gppo"]], [0.0], episodes=3, deterministic=True)
    assert sweep.actions == "mean" and sweep.rows[0]["actions"] == "mean"
    assert sweep.rows[0]["reward_mean"] == evaluate(runs["gppo"], episodes=3)["reward_mean"]


def test_scenario_without_a_script_falls_back_to_the_best_run_and_says_so(runs):
    sweep = noise_sweep([runs["three"]], [0.5], episodes=2, strict=False)
    assert sweep.reference == f"{BEST_RUN}: {runs['three']}"
    assert sweep.r_ref == evaluate(runs["three"], episodes=2, deterministic=False)["reward_mean"]  # its own noise-free reward
    assert sweep.rows[0]["reference"] == sweep.reference


# --------------------------------------------------------------------------- deployment (Fig. 8)
def test_completion_is_the_authors_measure_on_x():
    x = lambda *v: torch.tensor(v)  # noqa: E731
    # Robot 1 (agent_0) spawns at x = -2 and must reach x >= 2; robot 2 (agent_1) the mirror image.
    assert completion(x(-2.0), x(2.0)).item() == 0.0
    assert completion(x(2.3), x(-2.3)).item() == 1.0  # past the thresholds counts as done
    assert completion(x(0.0), x(0.0)).item() == 0.5
    assert completion(x(2.0), x(2.0)).item() == 0.5  # one robot there, the other not moved
    assert completion(x(-2.5), x(2.0)).item() == pytest.approx(-0.0625)  # backing away goes below 0


def test_deployment_runs_are_separate_resets(runs):
    three = deploy(runs["give_way"], IDEAL, runs=3, seconds=0.1)
    assert three.completion.shape == (3, 3) and three.times.tolist() == pytest.approx([0.0, 0.05, 0.1])
    start = three.completion[:, 0].tolist()
    assert len(set(start)) == 3  # each run its own spawn noise, not three copies of one reset
    assert all(abs(c) < 0.01 for c in start)  # at the spawn: completion about 0 (spawn noise ±0.02)
    two = deploy(runs["give_way"], IDEAL, runs=2, seconds=0.1)
    assert two.completion[:, 0].tolist() == start[:2]  # run i's reset depends on its own seed only


# --------------------------------------------------------------------------- training budgets
class TinyPolicy(torch.nn.Module):
    def __init__(self):
        super().__init__()
        self.lin = torch.nn.Linear(3, 3)

    def forward(self, obs):
        out = self.lin(obs)
        return out[..., :2], torch.zeros_like(out[..., :2]), out[..., 2]


class CountingSGD(torch.optim.SGD):
    steps = 0

    def step(self, closure=None):
        self.steps += 1
        return super().step(closure)


def test_budget_of_a_run_is_what_update_spends(runs):
    cfg = load_run(runs["gppo"])[0]  # het_mass: batch 800 over 200-step episodes, 2 epochs
    cfg = dataclasses.replace(cfg, ppo=dataclasses.replace(cfg.ppo, minibatch_size=300))  # 800 / 300 is not whole
    b = run_budget(cfg)
    assert (b.frames, b.gradient_steps) == (800, 4)  # 2 full minibatches per pass: update drops the remainder
    # The minibatch steps ppo.update really takes on a batch of b.frames samples.
    model, n = TinyPolicy(), b.frames
    opt = CountingSGD(model.parameters(), lr=1e-3)
    z = lambda *shape: torch.zeros(n, *shape)  # noqa: E731
    update(model, opt, Batch(torch.randn(n, 2, 3), z(2, 2), z(2), z(2, 2), z(2, 2), torch.randn(n, 2), z(2)), cfg.ppo, 0.01, None)
    assert opt.steps == b.gradient_steps


def test_budget_rounds_batches_up_to_whole_episodes(tiny):
    cfg = tiny("give_way", extra=["ppo.batch_size=1001", "ppo.minibatch_size=300", "ppo.epochs=3"])
    assert cfg.env.max_steps == 500
    b = run_budget(cfg)
    assert b.frames == 1500 and b.gradient_steps == 3 * 5  # 3 episodes of 500; 5 full minibatches of 300
    paper = paper_budget("give_way")
    assert at_iteration(20, paper) == "iteration 20 = 0.6 M frames, 7 324 gradient steps"  # 20 x 30 000 / 2 048 x 25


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
        "run", "model", "scenario", "noise", "reward_mean", "reward_std", "success", "normalised_mean", "normalised_std", "episodes",
        "actions", "reference", "r_random", "r_ref",
    ]  # fmt: skip
    assert [(r["model"], float(r["noise"])) for r in rows] == [("gppo", 0.0), ("gppo", 1.0), ("hetgppo", 0.0), ("hetgppo", 1.0)]
    for r in rows:
        expected = (float(r["reward_mean"]) - float(r["r_random"])) / (float(r["r_ref"]) - float(r["r_random"]))
        assert float(r["normalised_mean"]) == pytest.approx(expected)
        assert r["success"] == "" and r["actions"] == "sampled" and r["reference"].startswith("script:")
    assert "r_random" in stdout and "gppo: normalised" in stdout and "actions sampled" in stdout
    code, stdout, _ = run_cli(capsys, *argv, "--deterministic")
    with open(tmp_path / "sweep.csv", newline="") as f:
        assert code == 0 and {r["actions"] for r in csv.DictReader(f)} == {"mean"} and "actions mean" in stdout


def test_deploy_command_keeps_its_flags_and_states_the_stand_in(runs, tmp_path, capsys):
    out = tmp_path / "deploy.png"
    argv = ["deploy", runs["give_way"], "--runs", 2, "--seconds", 0.1, "--delay", 1, "--vel-noise", 0.1, "--obs-noise", 0.0]
    code, stdout, _ = run_cli(capsys, *argv, "--checkpoint", "last", "--out", out)
    assert code == 0 and out.read_bytes()[:8] == PNG_MAGIC
    assert "ideal: 0/2 runs (separate resets)" in stdout and "real-like: 0/2" in stdout  # 0.1 s cannot complete the task
    assert "stand-in for a real robot" in stdout and "thresholds at ±2" in stdout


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


def test_each_model_family_keeps_one_colour_whatever_else_is_plotted():
    from hetmarl.models import MODELS
    from hetmarl.plots import model_color

    colours = {name: model_color(name) for name in MODELS}
    assert len(set(colours.values())) == len(MODELS)  # families are told apart
    for name in reversed(list(MODELS)):  # asking in another order changes nothing
        assert model_color(name) == colours[name]
    assert model_color("my-model") == model_color("my-model") and model_color("my-model") not in colours.values()
