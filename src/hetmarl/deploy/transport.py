"""How robots and their plant reach each other: a small ``Transport`` interface and its zenoh implementation.

The runtime needs four things of a transport, and only these, so another one (DDS, UDP, a radio
link) can be added by implementing them:

    publish(key, payload)         send bytes to whoever subscribed to ``key``, without blocking
    subscribe(pattern, callback)  ``callback(key, payload)`` for every sample on a matching key
    announce(key)                 say "I am here" until closed (or until the process dies)
    watch(pattern, callback)      ``callback(key, present)`` when an announcement appears or goes

``ZenohTransport`` is eclipse-zenoh in **peer** mode: no router, no daemon, nothing to install
beyond the Python package; it is the transport under ROS 2's rmw_zenoh. Its defaults follow
rmw_zenoh's session defaults, which work where multicast does not (containers, sandboxes, most
Wi-Fi): multicast scouting off, TCP on the loopback, gossip scouting on. One process (the plant,
or any robot) listens on a known endpoint, the others connect to it, and gossip tells each peer
the others' endpoints so that they connect to each other directly (measured here: with gossip off,
two robots connected to the same plant do not hear each other, because a peer does not forward).
Announcements are zenoh liveliness tokens: when a process dies its TCP links close and every peer
sees its token go within milliseconds, which is how a robot learns that a neighbour is gone.
"""

from __future__ import annotations

import argparse
import json
import re
import threading
from abc import ABC, abstractmethod
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

from hetmarl.errors import HetmarlError

DEFAULT_PORT = 7447  # zenoh's own default port
PLANT_LISTEN = f"tcp/127.0.0.1:{DEFAULT_PORT}"
ROBOT_LISTEN = "tcp/127.0.0.1:0"  # any free port on the loopback: other robots learn it by gossip
ROBOT_CONNECT = PLANT_LISTEN

Callback = Callable[[str, bytes], None]
Watcher = Callable[[str, bool], None]


class Transport(ABC):
    """Publish/subscribe with presence; every method may be called from any thread."""

    @abstractmethod
    def publish(self, key: str, payload: bytes, attachment: bytes | None = None) -> None: ...

    @abstractmethod
    def subscribe(self, pattern: str, callback: Callback) -> None: ...

    @abstractmethod
    def announce(self, key: str) -> None: ...

    @abstractmethod
    def watch(self, pattern: str, callback: Watcher) -> None: ...

    @abstractmethod
    def close(self) -> None: ...

    def __enter__(self) -> Transport:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


@dataclass(frozen=True)
class Endpoints:
    """Where a process listens and whom it connects to (zenoh locators such as ``tcp/10.0.0.5:7447``)."""

    listen: Sequence[str] = field(default_factory=lambda: [ROBOT_LISTEN])
    connect: Sequence[str] = field(default_factory=lambda: [ROBOT_CONNECT])
    multicast: bool = False
    """zenoh's UDP multicast scouting (224.0.0.224:7446): finds peers on a LAN without --connect."""


def transport_modules():
    """``zenoh``, or one line naming the extra that brings it."""
    try:
        import zenoh
    except ImportError:
        raise HetmarlError("the robot runtime needs the deploy extra: pip install 'hetmarl[deploy]' (no module 'zenoh')") from None
    return zenoh


def zenoh_error(err: Exception) -> str:
    """zenoh's message without the Rust source locations it appends (`` at /.../x.rs:12.``)."""
    text = re.sub(r"\s+at \S+\.rs:\d+\.?", "", str(err))
    return re.sub(r'^Json5Err\(Message \{ msg: "(.*?)", location.*$', r"\1", text).strip()


class ZenohTransport(Transport):
    """One zenoh session in peer mode."""

    def __init__(self, endpoints: Endpoints):
        zenoh = transport_modules()
        self._zenoh = zenoh
        config = zenoh.Config()
        try:
            config.insert_json5("mode", '"peer"')
            config.insert_json5("listen/endpoints", json.dumps(list(endpoints.listen)))
            config.insert_json5("connect/endpoints", json.dumps(list(endpoints.connect)))
            config.insert_json5("scouting/multicast/enabled", json.dumps(endpoints.multicast))
            config.insert_json5("scouting/gossip/enabled", "true")
            # a robot may start before its plant: retry the connection every 0.1 s at first, then
            # every second (zenoh's default backoff grows to 4 s, which a start-up pays in full)
            config.insert_json5("connect/retry", '{"period_init_ms": 100, "period_max_ms": 1000, "period_increase_factor": 2}')
            self.session = zenoh.open(config)
        except zenoh.ZError as err:
            where = f"listen {', '.join(endpoints.listen) or '-'}; connect {', '.join(endpoints.connect) or '-'}"
            raise HetmarlError(f"cannot open the zenoh session ({where}): {zenoh_error(err)}") from None
        self._lock = threading.Lock()
        self._publishers: dict[str, object] = {}
        self._keep: list[object] = []  # subscribers and tokens live as long as the session
        self._closed = False

    def publish(self, key: str, payload: bytes, attachment: bytes | None = None) -> None:
        with self._lock:
            if self._closed:
                return
            publisher = self._publishers.get(key)
            if publisher is None:
                # express: send at once instead of batching with later samples (a tick is latency-bound)
                publisher = self.session.declare_publisher(key, express=True)
                self._publishers[key] = publisher
        try:
            publisher.put(payload, attachment=attachment)  # type: ignore[attr-defined]
        except self._zenoh.ZError:
            if not self._closed:  # closing while another thread publishes: the sample is moot
                raise

    def subscribe(self, pattern: str, callback: Callback) -> None:
        def on_sample(sample) -> None:
            callback(str(sample.key_expr), sample.payload.to_bytes())

        self._declared(self.session.declare_subscriber(pattern, on_sample))

    def announce(self, key: str) -> None:
        self._declared(self.session.liveliness().declare_token(key))

    def watch(self, pattern: str, callback: Watcher) -> None:
        put = self._zenoh.SampleKind.PUT

        def on_change(sample) -> None:
            callback(str(sample.key_expr), sample.kind == put)

        # history: tokens that already exist are reported too, not only later changes
        self._declared(self.session.liveliness().declare_subscriber(pattern, on_change, history=True))

    def _declared(self, entity: object) -> None:
        with self._lock:
            self._keep.append(entity)

    def close(self) -> None:
        with self._lock:
            if self._closed:
                return
            self._closed = True
        self.session.close()  # undeclares everything: peers see our tokens go


def open_transport(endpoints: Endpoints) -> Transport:
    return ZenohTransport(endpoints)


def check_team(name: str) -> str:
    """A team name is one chunk of a key expression: it keeps teams on one network apart."""
    if not re.fullmatch(r"[A-Za-z0-9_.-]+", name):
        raise HetmarlError(f"--team {name!r} is not a valid name; use letters, digits, '_', '.' or '-'")
    return name


def add_transport_arguments(p: argparse.ArgumentParser, listen: str, connect: str | None) -> None:
    p.add_argument("--team", default="default", help="the team's name: teams on one network with different names do not mix")
    p.add_argument("--listen", action="append", metavar="ENDPOINT", help=f"zenoh endpoint to listen on (repeatable; default {listen})")
    p.add_argument(
        "--connect",
        action="append",
        metavar="ENDPOINT",
        help=f"zenoh endpoint to connect to (repeatable; default {connect or 'none'}; none with --multicast)",
    )
    p.add_argument("--multicast", action="store_true", help="also find peers by UDP multicast scouting (off: many networks block it)")


def endpoints_from(args, listen: str, connect: str | None) -> Endpoints:
    """The endpoints of the parsed flags; with --multicast and no --connect, scouting alone finds the peers."""
    default = [connect] if connect and not args.multicast else []
    return Endpoints(args.listen or [listen], args.connect or default, args.multicast)
