"""The message bus interface, and its in-process implementation.

Every component talks through ``publish(key, payload)`` and ``subscribe(pattern, callback)``
with Zenoh-style key expressions (comms.keyexpr). Payloads are bytes. A callback that raises is
counted in ``errors`` and never reaches the publisher, as with Zenoh's subscribers.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

from comms.keyexpr import _chunks, matches, validate_key

Callback = Callable[[str, bytes], None]


class Subscription(Protocol):
    def undeclare(self) -> None: ...


class Bus(Protocol):
    """What every transport offers."""

    def publish(self, key: str, payload: bytes) -> None: ...

    def subscribe(self, pattern: str, callback: Callback) -> Subscription: ...

    def wait_subscribed(self, key: str, timeout_s: float) -> bool:
        """Whether a subscriber somewhere matches ``key`` (waiting up to ``timeout_s`` for its
        declaration to arrive): a message published after True reaches it."""
        ...

    def close(self) -> None: ...


def check_publish(closed: bool, payload: object) -> None:
    """What every transport refuses: a publish on a closed bus, a payload that is not bytes."""
    if closed:
        raise RuntimeError("publish on a closed bus")
    if not isinstance(payload, (bytes, bytearray, memoryview)):
        raise TypeError(f"payload must be bytes, got {type(payload).__name__}")


@dataclass(eq=False)
class _LocalSubscription:
    bus: InProcessBus
    pattern: str
    callback: Callback
    active: bool = field(default=True)

    def undeclare(self) -> None:
        self.bus._remove(self)


class InProcessBus:
    """Synchronous in-process bus: ``publish`` calls every matching callback before returning,
    in subscription order. Thread-safe; callbacks run on the publisher's thread."""

    def __init__(self) -> None:
        self._subs: list[_LocalSubscription] = []
        # the subscriptions by pattern where it is a plain key (an agent's own state key:
        # thousands in a worker), so that a new key's route tests only the wildcard ones
        self._exact: dict[str, list[_LocalSubscription]] = {}
        self._route: dict[str, tuple[_LocalSubscription, ...]] = {}
        self._lock = threading.Lock()
        self._closed = False
        self.published = 0
        self.delivered = 0
        self.errors = 0
        self.last_error: BaseException | None = None

    def publish(self, key: str, payload: bytes) -> None:
        check_publish(self._closed, payload)
        with self._lock:
            route = self._route.get(key)
            if route is None:
                validate_key(key)
                route = self._route[key] = self._route_of(key)
            self.published += 1
        data = bytes(payload)
        for sub in route:
            if not sub.active:
                continue
            try:
                sub.callback(key, data)
                self.delivered += 1
            except Exception as exc:  # a faulty subscriber must not break the publisher
                self.errors += 1
                self.last_error = exc

    def _route_of(self, key: str) -> tuple[_LocalSubscription, ...]:
        """The subscriptions matching ``key``, in subscription order."""
        exact = self._exact.get(key, ())
        wild = [s for s in self._subs if "*" in s.pattern and matches(s.pattern, key)]
        if not exact:
            return tuple(wild)
        if not wild:
            return tuple(exact)
        ours = {id(s) for s in exact} | {id(s) for s in wild}
        return tuple(s for s in self._subs if id(s) in ours)

    def subscribe(self, pattern: str, callback: Callback) -> Subscription:
        _chunks(pattern)  # validate now, not at the first publish
        sub = _LocalSubscription(self, pattern, callback)
        with self._lock:
            self._subs.append(sub)
            if "*" not in pattern:
                self._exact.setdefault(pattern, []).append(sub)
            self._route.clear()
        return sub

    def wait_subscribed(self, key: str, timeout_s: float) -> bool:
        """Subscriptions here are in place once ``subscribe`` returns: no waiting."""
        validate_key(key)
        with self._lock:
            return any(matches(s.pattern, key) for s in self._subs)

    def _remove(self, sub: _LocalSubscription) -> None:
        with self._lock:
            sub.active = False
            if sub in self._subs:
                self._subs.remove(sub)
                same = self._exact.get(sub.pattern)
                if same is not None and sub in same:
                    same.remove(sub)
                    if not same:
                        del self._exact[sub.pattern]
            self._route.clear()

    def close(self) -> None:
        with self._lock:
            for s in self._subs:
                s.active = False
            self._subs.clear()
            self._exact.clear()
            self._route.clear()
            self._closed = True

    def __enter__(self) -> InProcessBus:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
