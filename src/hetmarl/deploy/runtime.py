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

from hetmarl.errors import HetmarlError, first_line

MANIFEST = "manifest.json"
# The manifest keys that running an export reads, and its format's version, with the JSON type of
# each: a dict is an object with those keys, a one-item list a list of such items, a tuple a
# choice of types; float is any number, an integer included.
MANIFEST_SCHEMA: dict = {
    "format_version": int,
    "scenario": str,
    "n_agents": int,
    "model": {"family": str},
    "observation": {"obs_dim": int},
    "message": {"layout": {"pos": [int]}},
    "communication": {"used": bool, "range": (float, type(None))},
    "agents": [{"message_file": str, "policy_file": str}],
    "sha256": dict,
}
INPUTS = {"message": ("obs",), "policy": ("message", "received")}
"""The inputs of each robot's two models, by name (``export`` writes them so)."""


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
    """One robot's pair of ONNX models (as bytes), run with onnxruntime on one CPU thread.
    ``names``: the files they were read from, for the error when one is not such a model."""

    def __init__(self, message_model: bytes, policy_model: bytes, names: tuple[str, str] = ("message model", "policy model")):
        self.message_session = session(message_model, "message", names[0])
        self.policy_session = session(policy_model, "policy", names[1])

    def message(self, obs: np.ndarray) -> np.ndarray:
        """``[obs_dim]`` -> the message ``[msg_dim]`` this robot sends."""
        return self.message_session.run(None, {"obs": np.asarray(obs, dtype=np.float32)})[0]

    def act(self, message: np.ndarray, received: np.ndarray) -> np.ndarray:
        """Its own message and the ``[K, msg_dim]`` it received -> its action ``[action_size]``."""
        feed = {"message": np.asarray(message, dtype=np.float32), "received": np.asarray(received, dtype=np.float32)}
        return self.policy_session.run(None, feed)[0]


def session(model: bytes, role: str, name: str):
    """An onnxruntime session of ``model``, which must take the inputs ``INPUTS[role]``."""
    ort = runtime_module()
    options = ort.SessionOptions()
    options.intra_op_num_threads = options.inter_op_num_threads = 1  # a robot's step is tiny
    try:
        loaded = ort.InferenceSession(model, options, providers=["CPUExecutionProvider"])
    except Exception as err:  # onnxruntime raises its own error types (InvalidProtobuf, InvalidArgument, ...)
        raise HetmarlError(
            f"{name!r} is not an ONNX model that onnxruntime can load ({first_line(err)}); export the run again with hetmarl export"
        ) from None
    inputs = tuple(i.name for i in loaded.get_inputs())
    if sorted(inputs) != sorted(INPUTS[role]):
        raise HetmarlError(
            f"{name!r} takes the inputs {', '.join(inputs) or 'none'}; a robot's {role} model takes {', '.join(INPUTS[role])}: "
            "export the run again with hetmarl export"
        )
    return loaded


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
    """An export's manifest, checked against ``MANIFEST_SCHEMA``: a damaged one is one line naming
    the file and the key."""
    directory = Path(directory)
    try:
        manifest = json.loads((directory / MANIFEST).read_text())
    except (OSError, ValueError) as err:
        raise HetmarlError(f"{str(directory)!r} is not a hetmarl export ({MANIFEST}: {err})") from None
    if not isinstance(manifest, dict) or manifest.get("format") != "hetmarl-export":
        raise HetmarlError(f"{str(directory / MANIFEST)!r} is not a hetmarl export manifest")
    check_schema(manifest, MANIFEST_SCHEMA, str(directory / MANIFEST), "")
    if manifest["n_agents"] < 1 or len(manifest["agents"]) != manifest["n_agents"]:
        raise HetmarlError(
            f"{str(directory / MANIFEST)!r} has n_agents {manifest['n_agents']} but {len(manifest['agents'])} in agents; "
            "export the run again with hetmarl export"
        )
    return manifest


def check_schema(value, schema, file: str, where: str) -> None:
    """``value`` (the manifest's part at key path ``where``) against its part of ``MANIFEST_SCHEMA``."""
    if isinstance(schema, dict):
        if not isinstance(value, dict):
            raise _schema_error(file, where, value, dict)
        missing = [key for key in schema if key not in value]
        if missing:
            keys = ", ".join(repr(where + key) for key in missing)
            what = f"key {keys} ({_type_name(schema[missing[0]])})" if len(missing) == 1 else f"keys {keys}"
            raise HetmarlError(
                f"{file!r} has no {what}; it is not a whole hetmarl export manifest: export the run again with hetmarl export"
            )
        for key, part in schema.items():
            check_schema(value[key], part, file, f"{where}{key}.")
    elif isinstance(schema, list):
        if not isinstance(value, list):
            raise _schema_error(file, where, value, list)
        for k, item in enumerate(value):
            check_schema(item, schema[0], file, f"{where[:-1]}[{k}].")
    else:
        types = schema if isinstance(schema, tuple) else (schema,)
        types += (int,) if float in types else ()
        # Python's bool is an int, but JSON's true and false are no number.
        if not isinstance(value, types) or (isinstance(value, bool) and bool not in types):
            raise _schema_error(file, where, value, schema)


def _type_name(schema) -> str:
    if isinstance(schema, tuple):
        return " or ".join(_type_name(t) for t in schema)
    if isinstance(schema, list) or schema is list:
        return "a list"
    names = {dict: "an object", int: "an integer", float: "a number", str: "a string", bool: "true or false", type(None): "null"}
    return names[schema]


def _schema_error(file: str, where: str, value, schema) -> HetmarlError:
    if isinstance(value, (dict, list)):
        found = _type_name(type(value))
    elif isinstance(value, str):
        found = f"the string {json.dumps(value)}" if len(value) <= 40 else "a string"
    else:
        found = json.dumps(value)
    return HetmarlError(f"{file!r}: {where[:-1]!r} is {found}; it must be {_type_name(schema)}")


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
    # Every file sha256 lists, and any an agent names that it does not (which the check refuses).
    names = set(manifest["sha256"]) | {a[key] for a in manifest["agents"] for key in ("message_file", "policy_file")}
    data = {name: read_checked(directory, manifest, name) for name in sorted(names)}
    robots = []
    for a in manifest["agents"]:
        files = a["message_file"], a["policy_file"]
        robots.append(Robot(data[files[0]], data[files[1]], (str(directory / files[0]), str(directory / files[1]))))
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
    files = agent["message_file"], agent["policy_file"]
    message, policy = (read_checked(directory, manifest, f) for f in files)
    return manifest, Robot(message, policy, (str(directory / files[0]), str(directory / files[1])))
