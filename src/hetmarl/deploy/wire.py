"""The bytes on the wire between a plant and its robots (docs/deployment.md, "Message schema").

Keys, under ``hetmarl/<team>/`` (``<i>`` a robot's index in the export):

    obs/<i>     plant -> robot i     its observation for tick t, and which messages it loses
    msg/<i>     robot i -> robots    its message for tick t (z_i, p_i, v_i); before tick 0, hellos
    act/<i>     robot i -> plant     its action for tick t, and what it heard
    control     plant -> everyone    the run is over
    alive/<i>   liveliness token     robot i's process is up (gone when it exits or dies)
    ready/<i>   liveliness token     robot i has seen its team and waits for tick 0

Every payload is little-endian and starts with the same 16-byte header:

    0   2s  magic b"HM"      2  u8  version (1)     3  u8  kind (1 obs, 2 msg, 3 act, 4 end, 5 hello)
    4   u16 robot index      6  u16 F, the number of float32 values that follow the header
    8   u64 tick

then F float32 values, then the kind's tail of unsigned integers (each list a u16 count, then the
u16 robot indices). A decoder refuses a payload whose magic, version, kind or length is wrong.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

import numpy as np

from hetmarl.errors import HetmarlError

MAGIC, VERSION = b"HM", 1
OBS, MSG, ACT, END, HELLO = 1, 2, 3, 4, 5
HEADER = struct.Struct("<2sBBHHQ")
U16, U32 = struct.Struct("<H"), struct.Struct("<I")
NOBODY = 0xFFFF  # the robot index of a message that is from or to no single robot (end)


class WireError(HetmarlError):
    """A payload that is not one of ours, or not of this version."""


@dataclass(frozen=True)
class Keys:
    """The key expressions of one team."""

    team: str

    def obs(self, i: int | str) -> str:
        return f"hetmarl/{self.team}/obs/{i}"

    def msg(self, i: int | str) -> str:
        return f"hetmarl/{self.team}/msg/{i}"

    def act(self, i: int | str) -> str:
        return f"hetmarl/{self.team}/act/{i}"

    @property
    def control(self) -> str:
        return f"hetmarl/{self.team}/control"

    def alive(self, i: int | str) -> str:
        return f"hetmarl/{self.team}/alive/{i}"

    def ready(self, i: int | str) -> str:
        return f"hetmarl/{self.team}/ready/{i}"


def robot_of(key: str) -> int:
    """The robot index that ends a key (``.../msg/3`` -> 3)."""
    try:
        return int(key.rsplit("/", 1)[1])
    except (IndexError, ValueError):
        raise WireError(f"key {key!r} does not end with a robot index") from None


@dataclass
class Observation:
    tick: int
    robot: int
    obs: np.ndarray
    lost: list[int]
    """Robots whose message for this tick this robot loses (the plant's drop model)."""


@dataclass
class Message:
    tick: int
    robot: int
    message: np.ndarray


@dataclass
class Action:
    tick: int
    robot: int
    action: np.ndarray
    neighbours: list[int]
    """Robots whose message it used (received in time, not dropped, within range)."""
    dropped: list[int]
    missing: list[int]
    """Robots whose message was neither used nor dropped and never came in time (late, lost, or gone);
    with ``neighbours`` and ``dropped``, every robot but itself is in one list or out of range."""
    out_of_range: list[int]
    inference_us: int
    """Its two ONNX runs (message and policy)."""
    wait_us: int
    """From its message sent to its last neighbour heard (or the deadline)."""


def _header(kind: int, robot: int, floats: int, tick: int) -> bytes:
    return HEADER.pack(MAGIC, VERSION, kind, robot, floats, tick)


def _floats(values: np.ndarray) -> bytes:
    return np.ascontiguousarray(values, dtype="<f4").tobytes()


def _indices(values: list[int]) -> bytes:
    return U16.pack(len(values)) + struct.pack(f"<{len(values)}H", *values)


class _Reader:
    def __init__(self, payload: bytes, kind: int):
        if len(payload) < HEADER.size:
            raise WireError(f"a payload of {len(payload)} bytes is shorter than the header")
        magic, version, got, self.robot, self.count, self.tick = HEADER.unpack_from(payload)
        if magic != MAGIC or version != VERSION:
            raise WireError(f"not a hetmarl payload of version {VERSION} (magic {magic!r}, version {version})")
        if got != kind:
            raise WireError(f"expected a payload of kind {kind}, got kind {got}")
        self.payload, self.at = payload, HEADER.size

    def floats(self) -> np.ndarray:
        end = self.at + 4 * self.count
        if end > len(self.payload):
            raise WireError("payload truncated in its float values")
        values = np.frombuffer(self.payload, dtype="<f4", count=self.count, offset=self.at).astype(np.float32)
        self.at = end
        return values

    def number(self, fmt: struct.Struct) -> int:
        if self.at + fmt.size > len(self.payload):
            raise WireError("payload truncated in its tail")
        (value,) = fmt.unpack_from(self.payload, self.at)
        self.at += fmt.size
        return value

    def indices(self) -> list[int]:
        return [self.number(U16) for _ in range(self.number(U16))]

    def done(self):
        if self.at != len(self.payload):
            raise WireError(f"{len(self.payload) - self.at} unexpected bytes after the payload")
        return self


def encode_obs(o: Observation) -> bytes:
    return _header(OBS, o.robot, len(o.obs), o.tick) + _floats(o.obs) + _indices(o.lost)


def decode_obs(payload: bytes) -> Observation:
    r = _Reader(payload, OBS)
    obs = r.floats()
    lost = r.indices()
    r.done()
    return Observation(r.tick, r.robot, obs, lost)


def encode_msg(m: Message) -> bytes:
    return _header(MSG, m.robot, len(m.message), m.tick) + _floats(m.message)


def decode_msg(payload: bytes) -> Message:
    r = _Reader(payload, MSG)
    message = r.floats()
    r.done()
    return Message(r.tick, r.robot, message)


def encode_act(a: Action) -> bytes:
    tail = b"".join(_indices(x) for x in (a.neighbours, a.dropped, a.missing, a.out_of_range))
    times = U32.pack(min(a.inference_us, 2**32 - 1)) + U32.pack(min(a.wait_us, 2**32 - 1))
    return _header(ACT, a.robot, len(a.action), a.tick) + _floats(a.action) + tail + times


def decode_act(payload: bytes) -> Action:
    r = _Reader(payload, ACT)
    action = r.floats()
    neighbours, dropped, missing, out_of_range = r.indices(), r.indices(), r.indices(), r.indices()
    inference_us, wait_us = r.number(U32), r.number(U32)
    r.done()
    return Action(r.tick, r.robot, action, neighbours, dropped, missing, out_of_range, inference_us, wait_us)


def encode_end(tick: int) -> bytes:
    return _header(END, NOBODY, 0, tick)


def encode_hello(robot: int) -> bytes:
    return _header(HELLO, robot, 0, 0)


def kind_of(payload: bytes) -> int:
    return payload[3] if len(payload) >= HEADER.size else 0


def decode_hello(payload: bytes) -> int:
    r = _Reader(payload, HELLO)
    r.done()
    return r.robot


def decode_end(payload: bytes) -> int:
    r = _Reader(payload, END)
    r.done()
    return r.tick
