"""The bus over Zenoh (eclipse-zenoh): the same ``publish`` / ``subscribe`` as comms.bus.

Peer mode, multicast scouting off, explicit endpoints: by default a session listens on nothing
and connects to nothing, so a run names its endpoints (the world listens on
``tcp/127.0.0.1:<port>``, the agents connect to it). Across machines, run Zenoh's own router
(``zenohd``) and give every session ``router="tcp/<host>:7447"``: they connect to it as
clients and it routes between them. Every put is reliable with blocking congestion control:
the lockstep must not lose a message.

Subscriber callbacks run on Zenoh's threads; one that raises is counted in ``errors`` (Zenoh
would print and swallow it).
"""

from __future__ import annotations

import json
import socket
import threading
from collections.abc import Callable, Sequence

import zenoh

from comms.bus import Callback, check_publish
from comms.keyexpr import _chunks, validate_key


def free_tcp_port() -> int:
    """A TCP port free on 127.0.0.1 now (for a session to listen on)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def zenoh_config(
    listen: Sequence[str] = (), connect: Sequence[str] = (), router: str | None = None
) -> zenoh.Config:
    """Peer mode (client of ``router`` if one is given), multicast off, these endpoints only."""
    c = zenoh.Config()
    c.insert_json5("mode", json.dumps("client" if router else "peer"))
    c.insert_json5("scouting/multicast/enabled", "false")
    c.insert_json5("listen/endpoints", json.dumps(list(listen)))
    c.insert_json5("connect/endpoints", json.dumps([*connect, *([router] if router else [])]))
    return c


def open_router(listen: Sequence[str]) -> zenoh.Session:
    """Zenoh's own router (a session in router mode) listening on ``listen``: the one central
    piece of a run across machines (`fleet router`); multicast scouting off."""
    c = zenoh.Config()
    c.insert_json5("mode", json.dumps("router"))
    c.insert_json5("scouting/multicast/enabled", "false")
    c.insert_json5("listen/endpoints", json.dumps(list(listen)))
    return zenoh.open(c)


TokenCallback = Callable[[str, bool], None]


class Token:
    """A declared liveliness token; ``undeclare()`` withdraws it."""

    def __init__(self, token: object) -> None:
        self._token = token
        self.alive = True

    def undeclare(self) -> None:
        if self.alive:
            self.alive = False
            self._token.undeclare()


class _ZenohSubscription:
    def __init__(self, bus: ZenohBus, sub: zenoh.Subscriber) -> None:
        self._bus, self._sub = bus, sub

    def undeclare(self) -> None:
        with self._bus._lock:
            if self._sub in self._bus._subs:
                self._bus._subs.remove(self._sub)
                self._sub.undeclare()


class ZenohBus:
    """A Zenoh session as a Bus. ``published``, ``delivered`` and ``errors`` count as on
    comms.bus.InProcessBus."""

    def __init__(
        self,
        listen: Sequence[str] = (),
        connect: Sequence[str] = (),
        router: str | None = None,
    ) -> None:
        self.listen, self.connect, self.router = list(listen), list(connect), router
        self.session = zenoh.open(zenoh_config(listen, connect, router))
        self._pubs: dict[str, zenoh.Publisher] = {}
        self._subs: list[zenoh.Subscriber] = []
        self._lock = threading.Lock()
        self._closed = False
        self.published = 0
        self.delivered = 0
        self.errors = 0
        self.last_error: BaseException | None = None

    def _publisher(self, key: str) -> zenoh.Publisher:
        """The key's publisher (declared at its first use; the caller holds the lock)."""
        pub = self._pubs.get(key)
        if pub is None:
            validate_key(key)
            pub = self.session.declare_publisher(
                key,
                congestion_control=zenoh.CongestionControl.BLOCK,
                reliability=zenoh.Reliability.RELIABLE,
            )
            self._pubs[key] = pub
        return pub

    def publish(self, key: str, payload: bytes) -> None:
        check_publish(self._closed, payload)
        with self._lock:
            pub = self._publisher(key)
            self.published += 1
        pub.put(bytes(payload))

    def wait_subscribed(self, key: str, timeout_s: float) -> bool:
        """Wait until Zenoh knows a subscriber matching ``key`` (its declaration reached this
        session): the publisher's matching status, no polling."""
        if self._closed:
            raise RuntimeError("wait on a closed bus")
        with self._lock:
            pub = self._publisher(key)
        matched = threading.Event()
        listener = pub.declare_matching_listener(lambda st: st.matching and matched.set())
        try:
            if pub.matching_status.matching:
                return True
            return matched.wait(timeout_s)
        finally:
            listener.undeclare()

    def _guarded(self, handler: Callable[[object], None]) -> Callable[[object], None]:
        """``handler`` as a Zenoh callback: an error it raises is counted in ``errors`` (and
        kept in ``last_error``), never let escape into Zenoh, which would print and drop it."""

        def call(arg: object) -> None:
            try:
                handler(arg)
            except Exception as exc:
                self.errors += 1
                self.last_error = exc

        return call

    def _kept(self, handle: object) -> _ZenohSubscription:
        """A declared subscriber or queryable, undeclared with the bus at the latest."""
        with self._lock:
            self._subs.append(handle)
        return _ZenohSubscription(self, handle)

    def subscribe(self, pattern: str, callback: Callback) -> _ZenohSubscription:
        _chunks(pattern)

        def on_sample(sample: zenoh.Sample) -> None:
            callback(str(sample.key_expr), sample.payload.to_bytes())
            self.delivered += 1

        return self._kept(self.session.declare_subscriber(pattern, self._guarded(on_sample)))

    # -- the control plane of distributed runs (Zenoh's liveliness and queries) -------------

    def declare_token(self, key: str) -> Token:
        """A liveliness token: alive while this session (and the token) is."""
        validate_key(key)
        return Token(self.session.liveliness().declare_token(key))

    def watch_tokens(self, pattern: str, callback: TokenCallback) -> _ZenohSubscription:
        """``callback(key, alive)`` for every token matching ``pattern``: those alive now
        (history) and each one declared or gone from then on (a session that dies takes its
        tokens with it)."""
        _chunks(pattern)

        def on_sample(sample: zenoh.Sample) -> None:
            callback(str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT)

        return self._kept(
            self.session.liveliness().declare_subscriber(
                pattern, self._guarded(on_sample), history=True
            )
        )

    def tokens(self, pattern: str, timeout_s: float = 2.0) -> set[str]:
        """The keys of the tokens matching ``pattern`` alive now."""
        _chunks(pattern)
        replies = self.session.liveliness().get(pattern, timeout=timeout_s)
        return {str(r.ok.key_expr) for r in replies if r.ok is not None}

    def serve(self, key: str, answer: Callable[[], bytes]) -> _ZenohSubscription:
        """A queryable: each query on ``key`` gets ``answer()``."""
        validate_key(key)

        def on_query(query: zenoh.Query) -> None:
            query.reply(key, answer())

        return self._kept(self.session.declare_queryable(key, self._guarded(on_query)))

    def query(self, key: str, timeout_s: float = 2.0) -> bytes | None:
        """The first answer of a queryable on ``key``, or None when none answers in time."""
        validate_key(key)
        for r in self.session.get(key, timeout=timeout_s):
            if r.ok is not None:
                return r.ok.payload.to_bytes()
        return None

    def close(self) -> None:
        with self._lock:
            if self._closed:
                return
            self._closed = True
            for p in self._pubs.values():
                p.undeclare()
            for s in self._subs:
                s.undeclare()
            self._pubs.clear()
            self._subs.clear()
        self.session.close()

    def __enter__(self) -> ZenohBus:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


__all__ = ["Token", "ZenohBus", "free_tcp_port", "open_router", "zenoh_config"]
