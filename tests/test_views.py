"""The separation-assurance views: the resolution state of each step from the events."""

from __future__ import annotations

import math

import numpy as np

from logs.resolution_state import (
    CONFLICT_HOLD_S,
    ResolutionInterval,
    resolution_intervals,
    resolution_states,
)


def _ev(t: float, aircraft: str, kind: str, reason: str) -> dict:
    return {"t_s": t, "step": int(t // 2), "aircraft_id": aircraft, "kind": kind, "reason": reason}


# AC1 against AC2, then AC3 overlapping it, a conflict with AC4 a while later and its
# resolution left open at the log's end; AC2's own events must not count for AC1
EVENTS = [
    _ev(0.0, "AC1", "conflict_detected", "AC2 intent: in 300 s, closest 8890 m at 300 s"),
    _ev(0.0, "AC2", "conflict_detected", "AC1 intent: in 300 s, closest 8890 m at 300 s"),
    _ev(0.0, "AC2", "resolution_started", "AC1 mpc horizontal n = (0.458, 0.889, 0.000)"),
    _ev(4.0, "AC1", "resolution_started", "AC2 mpc horizontal n = (0.994, 0.107, -0.000)"),
    _ev(6.0, "AC1", "resolution_adopted", "AC2 n = (0.474, 0.881, -0.000): the other side"),
    _ev(12.0, "AC1", "conflict_detected", "AC3 state: in 270 s, closest 33 m at 300 s"),
    _ev(14.0, "AC1", "resolution_started", "AC3 mpc joined: n = (0.100, 0.995, 0.000)"),
    _ev(15.0, "AC1", "separation_slack", "22.0 m short of the half-spaces of AC2"),
    _ev(16.0, "AC1", "resolution_ended", "AC2 after 12 s"),
    _ev(22.0, "AC1", "resolution_ended", "AC3 after 8 s"),
    _ev(22.0, "AC1", "replanned", "5558 m from the plan: from (1, 2, 3) m through TW 2..2"),
    _ev(30.0, "AC1", "conflict_detected", "AC4 intent: in 200 s, closest 900 m at 210 s"),
    _ev(44.0, "AC1", "resolution_started", "AC4 mvp"),
]
T = np.arange(0.0, 52.0, 2.0)  # 0, 2, ..., 50 s


def test_resolution_states_on_hand_made_events() -> None:
    assert CONFLICT_HOLD_S == 10.0
    # t:         0  2  4  6  8 10 12 14 16 18 20 22 24 26 28 30 32 34 36 38 40 42 44 46 48 50
    expected = [1, 1, 2, 2, 2, 2, 2, 2, 2, 2, 2, 0, 0, 0, 0, 1, 1, 1, 1, 1, 0, 0, 2, 2, 2, 2]
    got = resolution_states(EVENTS, "AC1", T)
    assert got.dtype.kind == "i" and got.tolist() == expected
    assert resolution_intervals(EVENTS, "AC1") == [
        ResolutionInterval("AC2", 4.0, 16.0),
        ResolutionInterval("AC3", 14.0, 22.0),
        ResolutionInterval("AC4", 44.0, math.inf),
    ]
    # AC2: detected and resolving from 0, never ended: resolving to the end
    assert resolution_states(EVENTS, "AC2", T).tolist() == [2] * len(T)
    assert resolution_states(EVENTS, "AC9", T).tolist() == [0] * len(T)
    assert resolution_states([], "AC1", T).tolist() == [0] * len(T)


def test_a_restart_continues_and_an_unmatched_end_is_ignored() -> None:
    events = [
        _ev(2.0, "AC1", "resolution_ended", "AC5 after 2 s"),  # never started: ignored
        _ev(4.0, "AC1", "resolution_started", "AC2 mvp"),
        _ev(8.0, "AC1", "resolution_started", "AC2 mvp"),  # already resolving AC2
        _ev(10.0, "AC1", "resolution_ended", "AC2 after 6 s"),
        _ev(12.0, "AC1", "resolution_ended", "AC2 after 8 s"),  # none open any more
    ]
    t = np.arange(0.0, 16.0, 2.0)
    assert resolution_states(events, "AC1", t).tolist() == [0, 0, 2, 2, 2, 0, 0, 0]
    assert resolution_intervals(events, "AC1") == [ResolutionInterval("AC2", 4.0, 10.0)]
