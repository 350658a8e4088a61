"""``hetmarl export``: a trained run as per-robot ONNX files and a manifest (docs/deployment.md).

For each agent i the directory holds ``agent_i_message.onnx`` (observation -> the message it
sends) and ``agent_i_policy.onnx`` (its message and the K it received -> its action in the env's
units), built from ``deploy.robot`` with only that agent's parameters, and ``manifest.json``.
Everything is built and checked in memory first, so a bad input writes nothing; the files are
then written to a temporary sibling directory that is renamed into place, so the directory is
never seen half-written.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import cast

import numpy as np
import torch

import hetmarl
from hetmarl.checkpoint import atomic_write_bytes, current_umask
from hetmarl.config import Config
from hetmarl.deploy.robot import POS_VEL, RobotMessage, RobotPolicy, message_dim
from hetmarl.deploy.runtime import MANIFEST, Robot, deploy_modules, sha256, team_step
from hetmarl.envs import TeamEnv
from hetmarl.errors import HetmarlError
from hetmarl.evaluate import EVAL_SEED, policy_for
from hetmarl.models import ActorCritic
from hetmarl.ppo.distributions import executed
from hetmarl.rundir import RunDir
from hetmarl.threads import torch_threads

EXPORTABLE = ("gppo", "hetgppo", "ippo", "gppo-index", "mappo")
"""Families whose per-robot network ``deploy.robot`` reproduces (mappo: its actor only)."""
OPSET = 17
"""ONNX opset of the files: every op they use (MatMul, Gemm, ReduceL2, ...) is in it, and runtimes
that are a few years old still read it."""
FORMAT_VERSION = 1
EXAMPLE_K = 2  # messages in the example input: neither 0 nor 1, which tracing could treat as special
TOLERANCE = 1e-4  # the self-check's largest allowed action difference (float32 through two runtimes)


@dataclass
class ExportResult:
    out: Path
    manifest: dict


def check_out_dir(out: Path, overwrite: bool) -> None:
    if out.exists() and not out.is_dir():
        raise HetmarlError(f"--out {str(out)!r} exists and is not a directory")
    if out.is_dir() and any(out.iterdir()) and not overwrite:
        raise HetmarlError(f"--out {str(out)!r} already exists and is not empty; pass --overwrite to replace it")


def export_run(run_dir: str | Path, out: str | Path, checkpoint: str = "last", overwrite: bool = False) -> ExportResult:
    """Export one checkpoint of a run to ``out``; returns the directory and its manifest."""
    out = Path(out)
    check_out_dir(out, overwrite)
    if Path(run_dir).resolve().is_relative_to(out.resolve()):
        raise HetmarlError(f"--out {str(out)!r} holds the run itself; export to another directory")
    onnx, _ = deploy_modules()
    run = RunDir(run_dir)
    cfg = run.config
    if cfg.model.name not in EXPORTABLE:
        raise HetmarlError(f"model family {cfg.model.name!r} cannot be exported; export supports {', '.join(EXPORTABLE)}")
    state, path = run.load_checkpoint(checkpoint)
    with torch_threads(cfg.train.threads):
        env = TeamEnv(cfg.env, num_envs=1, device="cpu", seed=EVAL_SEED)
        model = cast(ActorCritic, policy_for(cfg, state, env))
        files: dict[str, bytes] = {}
        for i in range(env.n_agents):
            message, policy = robot_graphs(onnx, model, env, i)
            files[f"agent_{i}_message.onnx"], files[f"agent_{i}_policy.onnx"] = message, policy
        manifest = build_manifest(cfg, env, model, run.name, path.name, int(state["iteration"]), files)
        self_check(model, env, files, manifest)
    files[MANIFEST] = (json.dumps(manifest, indent=2) + "\n").encode()
    write_directory(out, files, overwrite)
    return ExportResult(out, manifest)


def robot_graphs(onnx, model: ActorCritic, env: TeamEnv, i: int) -> tuple[bytes, bytes]:
    """Agent i's two ONNX models, as bytes."""
    msg_dim = message_dim(model)
    message = to_onnx(RobotMessage(model, i), (torch.zeros(env.obs_dim),), ["obs"], ["message"], {})
    policy_module = RobotPolicy(model, i, env.u_range[i], env.act_sizes[i])
    example = (torch.zeros(msg_dim), torch.zeros(EXAMPLE_K, msg_dim))
    policy = to_onnx(policy_module, example, ["message", "received"], ["action"], {"received": {0: "K"}})
    proto = onnx.load_from_string(policy)
    if not any(x.name == "received" for x in proto.graph.input):
        # Without communication the exporter drops the unused input; put it back, so that every
        # family's policy takes (message, received) and one runtime serves them all.
        proto.graph.input.append(onnx.helper.make_tensor_value_info("received", onnx.TensorProto.FLOAT, ["K", msg_dim]))
        policy = proto.SerializeToString()
    for data in (message, policy):
        onnx.checker.check_model(onnx.load_from_string(data), full_check=True)
    return message, policy


def to_onnx(module: torch.nn.Module, args: tuple, inputs: list[str], outputs: list[str], dynamic: dict) -> bytes:
    """The TorchScript exporter (``dynamo=False``): it needs no package beyond torch, and a dynamic
    axis of it takes any K, 0 included. (The dynamo exporter of torch 2.13 needs onnxscript.)"""
    # torch.onnx.export is typed to write a file: a scratch one, read back, keeps --out untouched.
    with tempfile.TemporaryDirectory(prefix="hetmarl-export-") as scratch, warnings.catch_warnings():
        warnings.simplefilter("ignore")  # torch >= 2.9 warns that this exporter is no longer its default
        path = Path(scratch) / "model.onnx"
        torch.onnx.export(
            module.eval(),
            args,
            str(path),
            dynamo=False,
            input_names=inputs,
            output_names=outputs,
            dynamic_axes=dynamic,
            opset_version=OPSET,
            do_constant_folding=True,
        )
        return path.read_bytes()


def build_manifest(cfg: Config, env: TeamEnv, model: ActorCritic, run: str, checkpoint: str, iteration: int, files: dict) -> dict:
    onnx, ort = deploy_modules()
    hidden = message_dim(model) - POS_VEL
    pos, vel = env.pos_slice, env.vel_slice
    comm = model.family.comm
    agents = []
    for i in range(env.n_agents):
        u = [float(x) for x in env.u_range[i, : env.act_sizes[i]]]
        agents.append(
            {
                "index": i,
                "message_file": f"agent_{i}_message.onnx",
                "policy_file": f"agent_{i}_policy.onnx",
                "simulator_obs_size": env.obs_sizes[i],
                "action_size": env.act_sizes[i],
                "u_range": u,
                "action_range": [[-x, x] for x in u],
            }
        )
    return {
        "format": "hetmarl-export",
        "format_version": FORMAT_VERSION,
        "scenario": cfg.env.scenario,
        "scenario_kwargs": cfg.env.kwargs,
        "n_agents": env.n_agents,
        "model": {
            "family": cfg.model.name,
            "parameters": "shared" if model.family.shared else "per agent",
            "hidden": hidden,
            "activation": cfg.model.activation,
            "agent_index": model.family.index,
        },
        "source": {"run": run, "checkpoint": checkpoint, "iteration": iteration},
        "observation": {
            "obs_dim": env.obs_dim,
            "simulator_obs_dim": env.sim_obs_dim,
            "pos_slice": [pos.start, pos.stop],
            "vel_slice": [vel.start, vel.stop],
            "removed_from_node_features": [pos.start, pos.stop],
            "pos_node_feature": env.pos_node_feature,
            "pos_copy_slice": [env.sim_obs_dim, env.obs_dim] if env.pos_node_feature else None,
        },
        "message": {
            "dim": hidden + POS_VEL,
            "layout": {"z": [0, hidden], "pos": [hidden, hidden + 2], "vel": [hidden + 2, hidden + 4]},
        },
        "communication": {
            "used": comm,
            "range": env.cfg.comm_range if comm else None,
            "aggregation": cfg.model.aggregation if comm else None,
            "max_received": env.n_agents - 1 if comm else 0,
            # The sparse neighbour form (model.neighbours): a robot uses only its K nearest in range.
            "nearest": model.gnn.max_neighbours if comm and model.gnn is not None and model.gnn.sparse else None,
        },
        "action": {
            "act_dim": env.act_dim,
            "deterministic": True,
            "squash": "tanh",
            "scaling": "action = tanh(mean)[:action_size] * u_range",
        },
        "agents": agents,
        "tensors": {
            "message": {"inputs": {"obs": [env.obs_dim]}, "outputs": {"message": [hidden + POS_VEL]}},
            "policy": {
                "inputs": {"message": [hidden + POS_VEL], "received": ["K", hidden + POS_VEL]},
                "outputs": {"action": ["action_size"]},
            },
        },
        "exporter": "torch.onnx.export (TorchScript, dynamo=False)",
        "opset": OPSET,
        "versions": {"torch": torch.__version__, "onnx": onnx.__version__, "onnxruntime": ort.__version__, "hetmarl": hetmarl.__version__},
        "sha256": {name: sha256(data) for name, data in sorted(files.items())},
    }


def self_check(model: ActorCritic, env: TeamEnv, files: dict, manifest: dict) -> None:
    """The exported team must act as the trained model does on an observation of its scenario."""
    obs = env.reset()[0]
    with torch.no_grad():
        mean = executed(model, model(obs.unsqueeze(0))[0])[0] * env.u_range
    robots = [Robot(files[a["message_file"]], files[a["policy_file"]]) for a in manifest["agents"]]
    actions = team_step(robots, obs.numpy(), manifest)
    for i, action in enumerate(actions):
        gap = float(np.abs(action - mean[i, : env.act_sizes[i]].numpy()).max())
        if not gap <= TOLERANCE:
            raise HetmarlError(f"the export of agent {i} does not reproduce the trained model (action differs by {gap:.2e})")


def write_directory(out: Path, files: dict[str, bytes], overwrite: bool) -> None:
    """Write ``files`` to a temporary sibling of ``out``, then rename it to ``out``."""
    check_out_dir(out, overwrite)  # again: the directory may have appeared while exporting
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=out.parent, prefix=f".{out.name}.", suffix=".tmp"))
    old: Path | None = None
    try:
        os.chmod(tmp, 0o777 & ~current_umask())  # mkdtemp makes it 0700; give it a plain mkdir's mode
        for name, data in files.items():
            atomic_write_bytes(tmp / name, lambda f, data=data: f.write(data))
        if out.exists():  # an empty directory, or --overwrite: move it aside, to be removed once replaced
            old = Path(tempfile.mkdtemp(dir=out.parent, prefix=f".{out.name}.", suffix=".old"))
            os.replace(out, old)
        os.replace(tmp, out)
    except BaseException:
        if old is not None and not out.exists():
            os.replace(old, out)
            old = None
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    finally:
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
    dir_fd = os.open(out.parent, os.O_RDONLY)
    try:
        os.fsync(dir_fd)
    finally:
        os.close(dir_fd)
