"""Running an export as the robots would: each one's two ONNX files under onnxruntime.

A control step of the team, for each robot i (see docs/deployment.md):

    1. m_i = agent_i_message(obs_i)                      and broadcast m_i
    2. received_i = the m_j of its neighbours            [K, msg_dim], K = 0 .. n-1, any order
    3. a_i = agent_i_policy(m_i, received_i)              the action in the env's units

The neighbours are the runtime's decision: every other robot without a communication range,
else those whose reported position (inside their message) lies within the range.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from types import ModuleType

import numpy as np

from hetmarl.errors import HetmarlError

MANIFEST = "manifest.json"


def deploy_modules() -> tuple[ModuleType, ModuleType]:
    """``onnx`` and ``onnxruntime``, or one line naming the extra that brings them."""
    try:
        import onnx
        import onnxruntime
    except ImportError as err:
        raise HetmarlError(f"exporting needs the deploy extra: pip install 'hetmarl[deploy]' (no module {err.name!r})") from None
    return onnx, onnxruntime


def sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


class Robot:
    """One robot's pair of ONNX models (as bytes), run with onnxruntime on one CPU thread."""

    def __init__(self, message_model: bytes, policy_model: bytes):
        _, ort = deploy_modules()
        options = ort.SessionOptions()
        options.intra_op_num_threads = options.inter_op_num_threads = 1  # a robot's step is tiny
        self.message_session = ort.InferenceSession(message_model, options, providers=["CPUExecutionProvider"])
        self.policy_session = ort.InferenceSession(policy_model, options, providers=["CPUExecutionProvider"])

    def message(self, obs: np.ndarray) -> np.ndarray:
        """``[obs_dim]`` -> the message ``[msg_dim]`` this robot sends."""
        return self.message_session.run(None, {"obs": np.asarray(obs, dtype=np.float32)})[0]

    def act(self, message: np.ndarray, received: np.ndarray) -> np.ndarray:
        """Its own message and the ``[K, msg_dim]`` it received -> its action ``[action_size]``."""
        feed = {"message": np.asarray(message, dtype=np.float32), "received": np.asarray(received, dtype=np.float32)}
        return self.policy_session.run(None, feed)[0]


def neighbours(positions: np.ndarray, i: int, comm_range: float | None) -> list[int]:
    """The robots j != i whose messages robot i receives (``positions[j]``: from j's message)."""
    others = [j for j in range(len(positions)) if j != i]
    if comm_range is None:
        return others
    return [j for j in others if comm_range > 0 and float(np.linalg.norm(positions[i] - positions[j])) <= comm_range]


def team_step(robots: list[Robot], obs: np.ndarray, manifest: dict) -> list[np.ndarray]:
    """Every robot's action for one team observation ``[n_agents, obs_dim]`` (steps 1-3 above)."""
    messages = [robot.message(o) for robot, o in zip(robots, obs)]
    pos = manifest["message"]["layout"]["pos"]
    positions = np.stack([m[pos[0] : pos[1]] for m in messages])
    comm = manifest["communication"]
    actions = []
    for i, robot in enumerate(robots):
        senders = neighbours(positions, i, comm["range"]) if comm["used"] else []
        received = np.stack([messages[j] for j in senders]) if senders else np.zeros((0, len(messages[i])), np.float32)
        actions.append(robot.act(messages[i], received))
    return actions


def load_export(directory: str | Path) -> tuple[dict, list[Robot]]:
    """An export's manifest and its robots, after checking every file against its sha256."""
    directory = Path(directory)
    try:
        manifest = json.loads((directory / MANIFEST).read_text())
    except (OSError, ValueError) as err:
        raise HetmarlError(f"{str(directory)!r} is not a hetmarl export ({MANIFEST}: {err})") from None
    data = {}
    for name, digest in manifest["sha256"].items():
        data[name] = (directory / name).read_bytes()
        if sha256(data[name]) != digest:
            raise HetmarlError(f"{str(directory / name)!r} does not match the sha256 in {MANIFEST}")
    robots = [Robot(data[a["message_file"]], data[a["policy_file"]]) for a in manifest["agents"]]
    return manifest, robots
