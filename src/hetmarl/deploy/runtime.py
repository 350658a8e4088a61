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


def runtime_module() -> ModuleType:
    """``onnxruntime`` alone: running an export does not need ``onnx``, whose import takes a second."""
    try:
        import onnxruntime
    except ImportError:
        raise HetmarlError("running an export needs the deploy extra: pip install 'hetmarl[deploy]' (no module 'onnxruntime')") from None
    return onnxruntime


def sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


class Robot:
    """One robot's pair of ONNX models (as bytes), run with onnxruntime on one CPU thread."""

    def __init__(self, message_model: bytes, policy_model: bytes):
        ort = runtime_module()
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


def neighbours(positions: np.ndarray, i: int, comm_range: float | None, nearest: int | None = None) -> list[int]:
    """The robots j != i whose messages robot i receives (``positions[j]``: from j's message).
    ``nearest``: a model of the sparse neighbour form hears only its K nearest of those."""
    distance = np.linalg.norm(positions - positions[i], axis=-1)
    others = [j for j in range(len(positions)) if j != i]
    if comm_range is not None:
        others = [j for j in others if comm_range > 0 and float(distance[j]) <= comm_range]
    if nearest is not None and len(others) > nearest:
        others = sorted(sorted(others, key=lambda j: float(distance[j]))[:nearest])
    return others


def in_range(message: np.ndarray, others: dict[int, np.ndarray], manifest: dict) -> list[int]:
    """The senders among ``others`` (sender -> its message) whose message a robot with ``message``
    receives: all of them without a range, else those within it; in ascending sender order."""
    comm = manifest["communication"]
    if not comm["used"]:
        return []
    senders = sorted(others)
    pos = manifest["message"]["layout"]["pos"]
    positions = np.stack([m[pos[0] : pos[1]] for m in [message, *(others[j] for j in senders)]])
    return [senders[k - 1] for k in neighbours(positions, 0, comm["range"], comm.get("nearest"))]


def stack_received(message: np.ndarray, others: dict[int, np.ndarray], senders: list[int]) -> np.ndarray:
    """``[K, msg_dim]``: the messages of ``senders``, in that order. The order matters to the last
    bit (float sums are not associative), so every runtime stacks them in ascending sender order."""
    if not senders:
        return np.zeros((0, len(message)), np.float32)
    return np.stack([others[j] for j in senders])


def team_step(robots: list[Robot], obs: np.ndarray, manifest: dict, lost: list[list[int]] | None = None) -> list[np.ndarray]:
    """Every robot's action for one team observation ``[n_agents, obs_dim]`` (steps 1-3 above).

    ``lost[i]``: senders whose message robot i does not get this step (a dropped message is out of
    range), as the robot processes of ``hetmarl robot`` treat the plant's drop model.
    """
    messages = [robot.message(o) for robot, o in zip(robots, obs)]
    actions = []
    for i, robot in enumerate(robots):
        gone = set(lost[i]) if lost is not None else set()
        others = {j: m for j, m in enumerate(messages) if j != i and j not in gone}
        senders = in_range(messages[i], others, manifest)
        actions.append(robot.act(messages[i], stack_received(messages[i], others, senders)))
    return actions


def read_manifest(directory: str | Path) -> dict:
    directory = Path(directory)
    try:
        manifest = json.loads((directory / MANIFEST).read_text())
    except (OSError, ValueError) as err:
        raise HetmarlError(f"{str(directory)!r} is not a hetmarl export ({MANIFEST}: {err})") from None
    if not isinstance(manifest, dict) or manifest.get("format") != "hetmarl-export":
        raise HetmarlError(f"{str(directory / MANIFEST)!r} is not a hetmarl export manifest")
    return manifest


def read_checked(directory: Path, manifest: dict, name: str) -> bytes:
    """One file of an export, after checking it against its sha256 in the manifest."""
    try:
        data = (directory / name).read_bytes()
    except OSError as err:
        raise HetmarlError(f"cannot read {str(directory / name)!r}: {err.strerror}") from None
    if sha256(data) != manifest["sha256"].get(name):
        raise HetmarlError(f"{str(directory / name)!r} does not match the sha256 in {MANIFEST}")
    return data


def load_export(directory: str | Path) -> tuple[dict, list[Robot]]:
    """An export's manifest and its robots, after checking every file against its sha256."""
    directory = Path(directory)
    manifest = read_manifest(directory)
    data = {name: read_checked(directory, manifest, name) for name in manifest["sha256"]}
    robots = [Robot(data[a["message_file"]], data[a["policy_file"]]) for a in manifest["agents"]]
    return manifest, robots


def load_robot(directory: str | Path, index: int) -> tuple[dict, Robot]:
    """The manifest and robot ``index`` alone: a robot's copy of the export needs only the manifest
    and its own two files."""
    directory = Path(directory)
    manifest = read_manifest(directory)
    n = manifest["n_agents"]
    if not 0 <= index < n:
        raise HetmarlError(f"--agent {index} is out of range: the export {str(directory)!r} has {n} robots (--agent 0 to {n - 1})")
    agent = manifest["agents"][index]
    message, policy = (read_checked(directory, manifest, agent[key]) for key in ("message_file", "policy_file"))
    return manifest, Robot(message, policy)
