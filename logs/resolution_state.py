"""The separation-assurance state of an aircraft at each logged step, from the run's events.

Shared by ``fleet replay`` (zone and colour per step) and ``fleet analyze --plot`` (the
resolution stretches of the plan view). Pure: events in, arrays out; seconds throughout.

* **resolving** (2): from a ``resolution_started`` until the ``resolution_ended`` of the same
  intruder (the first word of the events' reason), or the end of the log; any intruder. A
  resolution covers [start, end): at the step it ends the aircraft is no longer resolving.
* **conflict** (1): not resolving, but within CONFLICT_HOLD_S after a ``conflict_detected``
  of the aircraft: [t_detected, t_detected + CONFLICT_HOLD_S). The agent reports a conflict
  only when it is new, so the hold keeps it visible a few steps.
* **free** (0): otherwise.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field

import numpy as np

CONFLICT_HOLD_S = 10.0  # a conflict_detected counts as "in conflict" this long [s]
T_EPS_S = 1e-6  # event and grid times within this are the same instant [s]
FREE, CONFLICT, RESOLVING = 0, 1, 2


@dataclass(frozen=True)
class ResolutionInterval:
    """One resolution of an aircraft against one intruder: [start_s, end_s); end_s = inf when
    the log ends before the resolution does; ``how`` the rest of its start event's reason
    ("mpc horizontal n = (...)", "mvp", ...)."""

    intruder: str
    start_s: float
    end_s: float
    how: str = field(default="", compare=False)


def _intruder(reason: str) -> str:
    """The intruder's id: the first word of the event's reason ("AC2 mpc horizontal n = ...")."""
    words = str(reason).split()
    return words[0] if words else ""


def _own(events: Iterable[Mapping], aircraft_id: str) -> list[Mapping]:
    """The aircraft's events in time order (stable: same-time events keep the log's order)."""
    own = [e for e in events if e["aircraft_id"] == aircraft_id]
    return sorted(own, key=lambda e: float(e["t_s"]))


def resolution_intervals(events: Iterable[Mapping], aircraft_id: str) -> list[ResolutionInterval]:
    """The aircraft's resolutions, by start time. A second ``resolution_started`` against an
    intruder already being resolved continues that resolution; a ``resolution_ended`` with no
    open resolution of its intruder is ignored."""
    open_: dict[str, tuple[float, str]] = {}
    out: list[ResolutionInterval] = []
    for e in _own(events, aircraft_id):
        who, t = _intruder(e["reason"]), float(e["t_s"])
        if e["kind"] == "resolution_started":
            open_.setdefault(who, (t, str(e["reason"]).partition(" ")[2]))
        elif e["kind"] == "resolution_ended" and who in open_:
            t0, how = open_.pop(who)
            out.append(ResolutionInterval(who, t0, t, how))
    out.extend(ResolutionInterval(who, t0, math.inf, how) for who, (t0, how) in open_.items())
    return sorted(out, key=lambda r: (r.start_s, r.intruder))


def resolution_states(events: Iterable[Mapping], aircraft_id: str, t: np.ndarray) -> np.ndarray:
    """FREE (0), CONFLICT (1) or RESOLVING (2) at each time of ``t`` (the aircraft's grid)."""
    events = list(events)
    t = np.asarray(t, dtype=float)
    state = np.full(t.shape, FREE, dtype=np.int64)
    for e in _own(events, aircraft_id):
        if e["kind"] == "conflict_detected":
            t0 = float(e["t_s"])
            state[(t >= t0 - T_EPS_S) & (t < t0 + CONFLICT_HOLD_S - T_EPS_S)] = CONFLICT
    for r in resolution_intervals(events, aircraft_id):
        state[(t >= r.start_s - T_EPS_S) & (t < r.end_s - T_EPS_S)] = RESOLVING
    return state


__all__ = [
    "CONFLICT",
    "CONFLICT_HOLD_S",
    "FREE",
    "RESOLVING",
    "ResolutionInterval",
    "resolution_intervals",
    "resolution_states",
]
