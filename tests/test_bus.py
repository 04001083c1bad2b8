"""The in-process bus and Zenoh-style key expressions."""

import threading

import pytest

from comms.bus import InProcessBus
from comms.keyexpr import KeyExprError, matches, validate_key

CASES = [
    ("a/*/c", "a/b/c", True),
    ("a/*/c", "a/c", False),
    ("a/*", "a/b/c", False),
    ("a/**", "a", True),
    ("a/**", "a/b/c", True),
    ("**/c", "c", True),
    ("**/c", "a/b/c", True),
    ("a/**/c", "a/c", True),
    ("a/**/c", "a/x/y/c", True),
    ("a/**/c", "a/x/y/d", False),
    ("a/b$*", "a/bcd", True),
    ("a/b$*", "a/b", True),
    ("a/b$*d", "a/bcd", True),
    ("a/b$*d", "a/bce", False),
    ("**", "x/y", True),
    ("twfleet/run1/aircraft/*/state", "twfleet/run1/aircraft/AC1/state", True),
    ("twfleet/run1/aircraft/*/state", "twfleet/run2/aircraft/AC1/state", False),
    ("twfleet/run1/**", "twfleet/run10/aircraft/AC1/state", False),
]


@pytest.mark.parametrize(("expr", "key", "expected"), CASES)
def test_key_expression_matching(expr, key, expected):
    assert matches(expr, key) is expected


@pytest.mark.parametrize("bad", ["", "/a", "a/", "a//b", "a/b*", "a?b", "a#"])
def test_malformed_key_expressions_are_rejected(bad):
    with pytest.raises(KeyExprError):
        validate_key(bad)


def test_wildcards_are_not_publishable():
    with pytest.raises(KeyExprError, match="wildcards"):
        validate_key("a/*/c")


def test_publish_reaches_matching_subscribers_in_order():
    bus = InProcessBus()
    got: list[tuple[str, str, bytes]] = []
    bus.subscribe("twfleet/r/aircraft/*/state", lambda k, p: got.append(("state", k, p)))
    bus.subscribe("twfleet/r/**", lambda k, p: got.append(("all", k, p)))
    bus.publish("twfleet/r/aircraft/AC1/state", b"\x01\x02")
    bus.publish("twfleet/r/world/clock", b"t")
    bus.publish("other/key", b"x")
    assert got == [
        ("state", "twfleet/r/aircraft/AC1/state", b"\x01\x02"),
        ("all", "twfleet/r/aircraft/AC1/state", b"\x01\x02"),
        ("all", "twfleet/r/world/clock", b"t"),
    ]
    assert bus.published == 3 and bus.delivered == 3


def test_undeclare_and_late_subscribe_update_routes():
    bus = InProcessBus()
    a, b = [], []
    sub = bus.subscribe("k/*", lambda k, p: a.append(p))
    bus.publish("k/1", b"1")
    bus.subscribe("k/1", lambda k, p: b.append(p))
    bus.publish("k/1", b"2")
    sub.undeclare()
    bus.publish("k/1", b"3")
    assert a == [b"1", b"2"] and b == [b"2", b"3"]


def test_plain_and_wildcard_subscriptions_keep_their_order():
    """Plain keys are indexed apart from the wildcard patterns; a route still runs in
    subscription order, and undeclaring one plain subscription leaves the others of its key."""
    bus = InProcessBus()
    got: list[str] = []
    first = bus.subscribe("k/1", lambda k, p: got.append("first"))
    bus.subscribe("k/*", lambda k, p: got.append("wild"))
    bus.subscribe("k/1", lambda k, p: got.append("second"))
    bus.subscribe("k/2", lambda k, p: got.append("other"))
    bus.publish("k/1", b"")
    assert got == ["first", "wild", "second"]
    first.undeclare()
    got.clear()
    bus.publish("k/1", b"")
    bus.publish("k/2", b"")
    assert got == ["wild", "second", "wild", "other"]
    assert bus.wait_subscribed("k/2", 0.0) and not bus.wait_subscribed("j/1", 0.0)


def test_a_failing_subscriber_is_counted_and_does_not_stop_others():
    bus = InProcessBus()
    seen = []

    def boom(k, p):
        raise RuntimeError("subscriber bug")

    bus.subscribe("x", boom)
    bus.subscribe("x", lambda k, p: seen.append(p))
    bus.publish("x", b"payload")
    assert seen == [b"payload"]
    assert bus.errors == 1 and isinstance(bus.last_error, RuntimeError)


def test_payload_must_be_bytes_and_closed_bus_refuses():
    bus = InProcessBus()
    with pytest.raises(TypeError):
        bus.publish("x", "text")  # type: ignore[arg-type]
    with pytest.raises(KeyExprError):
        bus.subscribe("a//b", lambda k, p: None)
    bus.close()
    with pytest.raises(RuntimeError):
        bus.publish("x", b"")


def test_concurrent_publishers_lose_nothing():
    bus = InProcessBus()
    got = []
    lock = threading.Lock()

    def cb(k, p):
        with lock:
            got.append(p)

    bus.subscribe("t/*", cb)
    threads = [
        threading.Thread(
            target=lambda i=i: [bus.publish(f"t/{i}", bytes([j % 256])) for j in range(500)]
        )
        for i in range(4)
    ]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(got) == 2000 and bus.published == 2000
