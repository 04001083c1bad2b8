"""Every bus key of a run, built and parsed in one place.

    twfleet/<run>/<channel>                   run-wide telemetry: clock, events, report
    twfleet/<run>/aircraft/<id>/<channel>     one aircraft's telemetry (docs/telemetry.md)
    twfleet/<run>/mav/<id>/<what>             the MAVLink transport (docs/fleet.md): state,
                                              telemetry, command, plan
    twfleet/<run>/**                          everything of a run (the recorder)

Run ids and aircraft ids are single chunks (letters, digits, '_', '.', '-'), so a key splits
unambiguously on '/'. ``id_or_wildcard`` may be ``*`` in a subscription pattern.
"""

from __future__ import annotations

from dataclasses import dataclass

ROOT = "twfleet"
AIRCRAFT = "aircraft"
MAV = "mav"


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
    "Key",
    "aircraft_key",
    "everything",
    "mav_key",
    "parse_key",
    "run_key",
    "run_prefix",
]
