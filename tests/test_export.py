"""``hetmarl export``: each robot's ONNX files, run with onnxruntime, act as the trained team does.

The robots are run here straight from the files (not through ``hetmarl.deploy.runtime``), for
every exportable family, with n-1 messages (checked against the trained ActorCritic), 1 and 0
(checked against the same weights in an ActorCritic with a communication range that gives that
neighbourhood).
"""

import hashlib
import json
import shutil
import sys

import numpy as np
import onnx
import onnxruntime as ort
import pytest
import torch
from onnx import numpy_helper

from conftest import exported_runs
from hetmarl.cli import main
from hetmarl.envs import TeamEnv
from hetmarl.evaluate import load_run, policy_for
from hetmarl.models import ActorCritic, AgentLinear

NAV3 = ["env.kwargs.n_agents=3"]
CASES = {
    # name: (scenario, family, overrides): between them sum and mean aggregation, linear and
    # two-layer phi, with and without the edge encoder, a communication range, u_range != 1 and
    # the position copy of give_way.
    "gppo": ("navigation", "gppo", NAV3),
    "hetgppo": ("navigation", "hetgppo", [*NAV3, "model.aggregation=mean", "model.message_layers=2"]),
    "ippo": ("navigation", "ippo", NAV3),
    "gppo-index": ("navigation", "gppo-index", [*NAV3, "model.edge_layers=0", "env.comm_range=1.5"]),
    "mappo": ("navigation", "mappo", NAV3),
    "hetgppo-give_way": ("give_way", "hetgppo", []),
}
TOL = 1e-5
RANGE = 1.0  # the reference model's communication range for the 0- and 1-message cases


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """Each case's tiny run (one training iteration) and its export, built when first asked for."""
    return exported_runs(tmp_path_factory, CASES)


class OnnxRobot:
    def __init__(self, export_dir, agent):
        self.message_session = ort.InferenceSession(str(export_dir / agent["message_file"]))
        self.policy_session = ort.InferenceSession(str(export_dir / agent["policy_file"]))

    def message(self, obs):
        return self.message_session.run(None, {"obs": obs.numpy()})[0]

    def act(self, message, received):
        received = np.stack(received) if received else np.zeros((0, len(message)), np.float32)
        return self.policy_session.run(None, {"message": message, "received": received})[0]


def observations(cfg, steps=3, num_envs=4):
    """An env of the run's config and a few of its observations (a reset, then random actions)."""
    env = TeamEnv(cfg.env, num_envs=num_envs, seed=7)
    obs = [env.reset()]
    generator = torch.Generator().manual_seed(7)
    for _ in range(steps):
        obs.append(env.step(2 * torch.rand(num_envs, env.n_agents, env.act_dim, generator=generator) - 1)[0])
    return env, torch.cat(obs)


def scaled_mean(model, obs, env):
    """The team's mean action as the environment executes it, in its units."""
    with torch.no_grad():
        return model.executed(model(obs)[0]) * env.u_range


def load_export(export_dir):
    manifest = json.loads((export_dir / "manifest.json").read_text())
    return manifest, [OnnxRobot(export_dir, a) for a in manifest["agents"]]


@pytest.mark.parametrize("case", list(CASES))
def test_each_robot_acts_as_the_trained_team_with_every_message(runs, case):
    run, export = runs(case)
    cfg, state, _ = load_run(run)
    env, obs = observations(cfg)
    manifest, robots = load_export(export)
    n = env.n_agents
    trained = scaled_mean(policy_for(cfg, state, env), obs, env)
    comm = manifest["communication"]["used"]
    for b in range(len(obs)):
        messages = [robot.message(obs[b, i]) for i, robot in enumerate(robots)]
        for i, robot in enumerate(robots):
            size = manifest["agents"][i]["action_size"]
            # The full team, as trained (no range), or its neighbours within the trained range.
            rng = cfg.env.comm_range
            pos = obs[b, :, env.pos_slice]
            senders = [j for j in range(n) if j != i and (rng is None or torch.linalg.vector_norm(pos[i] - pos[j]) <= rng)]
            action = robot.act(messages[i], [messages[j] for j in senders])
            np.testing.assert_allclose(action, trained[b, i, :size].numpy(), atol=TOL, rtol=0)
            # A sum or mean over the messages: their order does not matter.
            np.testing.assert_allclose(robot.act(messages[i], [messages[j] for j in reversed(senders)]), action, atol=TOL, rtol=0)
            if not comm:  # ippo and mappo's actor: the messages are ignored
                np.testing.assert_allclose(robot.act(messages[i], []), action, atol=TOL, rtol=0)

    if comm:  # 0 and 1 messages: the same weights with a range that gives that neighbourhood
        near = ActorCritic(cfg.model, n, env.obs_dim, env.act_dim, env.pos_slice, env.vel_slice, RANGE)
        near.load_state_dict(state["model"])
        near.eval()
        seen = set()
        for layout in ([(0.0, 0.0), (0.5, 0.0), (4.0, 4.0)], [(0.0, 0.0), (3.0, 0.0), (0.0, 3.0)]):
            placed = obs.clone()
            placed[..., env.pos_slice] = torch.tensor(layout[:n]) + obs[:, :1, env.pos_slice]  # any translation
            reference = scaled_mean(near, placed, env)
            for b in range(len(obs)):
                messages = [robot.message(placed[b, i]) for i, robot in enumerate(robots)]
                for i, robot in enumerate(robots):
                    senders = [j for j in range(n) if j != i and np.linalg.norm(np.subtract(layout[i], layout[j])) <= RANGE]
                    seen.add(len(senders))
                    action = robot.act(messages[i], [messages[j] for j in senders])
                    size = manifest["agents"][i]["action_size"]
                    np.testing.assert_allclose(action, reference[b, i, :size].numpy(), atol=TOL, rtol=0)
        assert seen == {0, 1}
        # The messages change the action by far more than the tolerance: the checks above see them.
        lonely = robots[0].act(messages[0], [])
        assert np.abs(robots[0].act(messages[0], [messages[1]]) - lonely).max() > 100 * TOL


def initializers(path):
    return [numpy_helper.to_array(t) for t in onnx.load(str(path)).graph.initializer]


def holds(arrays, weight):
    """Whether one of the files' constants is ``weight`` (the exporter may store it transposed)."""
    return any(a.shape == w.shape and np.allclose(a, w) for a in arrays for w in (weight, weight.T))


def test_a_gppo_team_exports_one_network_n_times(runs):
    _, export = runs("gppo")
    for part in ("message", "policy"):
        files = [export / f"agent_{i}_{part}.onnx" for i in range(3)]
        first = initializers(files[0])
        for other in files[1:]:
            assert all(np.array_equal(a, b) for a, b in zip(first, initializers(other), strict=True))


def test_a_hetgppo_robot_holds_its_own_parameters_only(runs):
    run, export = runs("hetgppo")
    cfg, state, _ = load_run(run)
    env = TeamEnv(cfg.env, num_envs=1)
    model = policy_for(cfg, state, env)
    # every per-agent layer but the head's last, whose log-std rows a robot does not need
    layers = [m for part in (model.encoder, model.gnn) for m in part.modules() if isinstance(m, AgentLinear)]
    layers += [m for m in list(model.policy_head)[:-1] if isinstance(m, AgentLinear)]
    assert layers and all(not layer.shared for layer in layers)
    for i in range(3):
        arrays = initializers(export / f"agent_{i}_message.onnx") + initializers(export / f"agent_{i}_policy.onnx")
        for layer in layers:
            weights = layer.weight.detach().numpy()
            assert holds(arrays, weights[i])
            assert not any(holds(arrays, weights[j]) for j in range(3) if j != i)
        # and no value head: the critic's parameters are nowhere
        assert not holds(arrays, model.value_head[0].weight.detach().numpy()[i])


def test_manifest_describes_the_files_and_hashes_them(runs):
    run, export = runs("hetgppo-give_way")
    manifest = json.loads((export / "manifest.json").read_text())
    assert sorted(p.name for p in export.iterdir()) == sorted([*manifest["sha256"], "manifest.json"])
    for name, digest in manifest["sha256"].items():
        assert hashlib.sha256((export / name).read_bytes()).hexdigest() == digest
    assert manifest["n_agents"] == 2 and manifest["model"]["family"] == "hetgppo" and manifest["scenario"] == "give_way"
    assert manifest["observation"]["pos_node_feature"] is True and manifest["observation"]["removed_from_node_features"] == [0, 2]
    assert manifest["agents"][0]["u_range"] == [0.5, 0.5] and manifest["agents"][0]["action_range"][0] == [-0.5, 0.5]
    hidden = manifest["model"]["hidden"]
    assert manifest["message"] == {
        "dim": hidden + 4,
        "layout": {"z": [0, hidden], "pos": [hidden, hidden + 2], "vel": [hidden + 2, hidden + 4]},
    }
    assert manifest["communication"] == {"used": True, "range": None, "aggregation": "sum", "max_received": 1, "nearest": None}
    assert set(manifest["versions"]) == {"torch", "onnx", "onnxruntime", "hetmarl"}
    assert all(onnx.load(str(export / n)).opset_import[0].version == manifest["opset"] for n in manifest["sha256"])


def test_overwrite_replaces_an_export(runs, tmp_path, capsys):
    run, _ = runs("ippo")
    out = tmp_path / "export"
    out.mkdir()
    (out / "stale.txt").write_text("old")
    assert main(["export", str(run), "--out", str(out), "--overwrite", "--checkpoint", "best"]) == 0
    assert "wrote" in capsys.readouterr().out
    assert not (out / "stale.txt").exists() and (out / "manifest.json").is_file()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["export"]  # no temporary sibling left


def test_a_family_without_a_per_robot_network_is_refused(runs, tmp_path, capsys):
    run, _ = runs("ippo")
    copy = shutil.copytree(run, tmp_path / "run")
    config = copy / "config.yaml"
    config.write_text(config.read_text().replace("name: ippo", "name: dico"))
    one_line_error(capsys, ["export", str(copy), "--out", str(tmp_path / "export")], "'dico' cannot be exported")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]


def one_line_error(capsys, argv, *words):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "Traceback" not in err[0], err
    for word in words:
        assert word in err[0]


def test_bad_inputs_are_one_line_and_write_nothing(runs, tmp_path, capsys, monkeypatch):
    run, _ = runs("ippo")
    out = tmp_path / "export"
    one_line_error(capsys, ["export", str(tmp_path), "--out", str(out)], "not a run directory")
    one_line_error(capsys, ["export", str(run), "--out", str(out), "--checkpoint", "nope.pt"], "nope.pt", "does not exist")
    one_line_error(capsys, ["export", str(run), "--out", str(run)], "not empty", "--overwrite")
    one_line_error(capsys, ["export", str(run), "--out", str(run), "--overwrite"], "holds the run")
    with monkeypatch.context() as patch:
        patch.setitem(sys.modules, "onnx", None)  # as if the deploy extra were not installed
        one_line_error(capsys, ["export", str(run), "--out", str(out)], "hetmarl[deploy]", "onnx")
    assert sorted(p.name for p in tmp_path.iterdir()) == []
    (out / "x").mkdir(parents=True)
    one_line_error(capsys, ["export", str(run), "--out", str(out)], "not empty")
    assert sorted(p.name for p in out.iterdir()) == ["x"] and sorted(p.name for p in tmp_path.iterdir()) == ["export"]
