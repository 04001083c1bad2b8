"""Every bus key of a run, built and parsed in one place.

    twfleet/<run>/<channel>                   run-wide telemetry: clock, events, report
    twfleet/<run>/aircraft/<id>/<channel>     one aircraft's telemetry (docs/telemetry.md)
    twfleet/<run>/mav/<id>/<what>             the MAVLink transport (docs/fleet.md): state,
                                              telemetry, command, plan
    twfleet/<run>/ctl/claim/<id>/<host>       distributed runs: an agent host's liveliness
                                              token claiming aircraft <id>
    twfleet/<run>/ctl/session                 distributed runs: the world's queryable (the
                                              run's parameters, JSON)
    twfleet/<run>/ctl/world                   distributed runs: the world's liveliness token
    twfleet/<run>/**                          everything of a run (the recorder keeps the
                                              telemetry; mav/ and ctl/ are transport)

Run ids and aircraft ids are single chunks (letters, digits, '_', '.', '-'), so a key splits
unambiguously on '/'. ``id_or_wildcard`` may be ``*`` in a subscription pattern.
"""

from __future__ import annotations

from dataclasses import dataclass

ROOT = "twfleet"
AIRCRAFT = "aircraft"
MAV = "mav"
CTL = "ctl"


def run_prefix(run_id: str) -> str:
    return f"{ROOT}/{run_id}"


def run_key(run_id: str, channel: str) -> str:
    """A run-wide telemetry key (clock, events, report)."""
    return f"{ROOT}/{run_id}/{channel}"


def aircraft_key(run_id: str, aircraft_id: str, channel: str) -> str:
    """One aircraft's telemetry key; ``aircraft_id`` may be ``*`` in a pattern."""
    return f"{ROOT}/{run_id}/{AIRCRAFT}/{aircraft_id}/{channel}"


def mav_key(run_id: str, aircraft_id: str, what: str) -> str:
    """One aircraft's MAVLink transport key; ``aircraft_id`` may be ``*`` in a pattern."""
    return f"{ROOT}/{run_id}/{MAV}/{aircraft_id}/{what}"


def claim_key(run_id: str, aircraft_id: str, host: str) -> str:
    """The liveliness token by which agent host ``host`` claims an aircraft (either may be
    ``*`` in a pattern)."""
    return f"{ROOT}/{run_id}/{CTL}/claim/{aircraft_id}/{host}"


def parse_claim(key: str) -> tuple[str, str]:
    """(aircraft id, host) of a claim key; ValueError for another key."""
    parts = key.split("/")
    if len(parts) != 6 or parts[0] != ROOT or parts[2:4] != [CTL, "claim"]:
        raise ValueError(f"not a claim key: {key!r}")
    return parts[4], parts[5]


def session_key(run_id: str) -> str:
    """The world's queryable with the run's parameters (distributed runs)."""
    return f"{ROOT}/{run_id}/{CTL}/session"


def world_key(run_id: str) -> str:
    """The world's liveliness token (distributed runs): alive while the world is."""
    return f"{ROOT}/{run_id}/{CTL}/world"


def everything(run_id: str) -> str:
    """The pattern of all of a run's keys."""
    return f"{ROOT}/{run_id}/**"


@dataclass(frozen=True)
class Key:
    """A parsed key: its run, its family ("run", "aircraft" or "mav"), the aircraft (None for
    run-wide keys) and the last chunk (the channel, or the MAVLink ``what``)."""

    run_id: str
    family: str
    aircraft_id: str | None
    channel: str


def parse_key(key: str) -> Key:
    """The parts of a twfleet key; ValueError for a key of another shape."""
    parts = key.split("/")
    if len(parts) == 3 and parts[0] == ROOT:
        return Key(parts[1], "run", None, parts[2])
    if len(parts) == 5 and parts[0] == ROOT and parts[2] in (AIRCRAFT, MAV):
        return Key(parts[1], parts[2], parts[3], parts[4])
    raise ValueError(f"not a twfleet key: {key!r}")


__all__ = [
    "CTL",
    "Key",
    "aircraft_key",
    "claim_key",
    "everything",
    "mav_key",
    "parse_claim",
    "parse_key",
    "run_key",
    "run_prefix",
    "session_key",
    "world_key",
]
