"""What separation assurance did in a run, from its log: the resolutions per pair (from the
agents' events) and, per aircraft, the path and fuel it flew against its plan's.

SI inside; the analysis document gives metres, kilograms and seconds (``fleet analyze``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from agents import linearization as fl
from agents.params import AircraftParams
from logs.reader import AircraftLog
from logs.resolution_state import resolution_intervals


@dataclass(frozen=True)
class ResolutionSpan:
    """One aircraft's resolution against one intruder: from its resolution_started event to
    its resolution_ended (None: still on at the log's end)."""

    aircraft: str
    intruder: str
    start_s: float
    end_s: float | None
    how: str  # the rest of the start event: "mpc horizontal n = (...)", "mvp", "mpc joined..."


def resolution_spans(events: list[dict]) -> list[ResolutionSpan]:
    """The resolutions of the log's events (logs.resolution_state.resolution_intervals of
    each aircraft), in the order they started."""
    out = [
        ResolutionSpan(aid, r.intruder, r.start_s, None if math.isinf(r.end_s) else r.end_s, r.how)
        for aid in dict.fromkeys(e["aircraft_id"] for e in events)
        for r in resolution_intervals(events, aid)
    ]
    return sorted(out, key=lambda r: (r.start_s, r.aircraft, r.intruder))


def resolutions_by_pair(events: list[dict]) -> list[dict]:
    """The analysis document's "resolutions": per pair of aircraft (sorted ids), each one's
    resolutions against the other."""
    spans = resolution_spans(events)
    pairs: dict[tuple[str, str], list[ResolutionSpan]] = {}
    for r in spans:
        pairs.setdefault(tuple(sorted((r.aircraft, r.intruder))), []).append(r)
    out = []
    for pair, rs in sorted(pairs.items()):
        out.append(
            {
                "pair": list(pair),
                "resolutions": [
                    {
                        "aircraft": r.aircraft,
                        "intruder": r.intruder,
                        "start_s": r.start_s,
                        "end_s": r.end_s,
                        "how": r.how,
                    }
                    for r in rs
                ],
            }
        )
    return out


def path_length_m(p: np.ndarray) -> float:
    """The length of the polyline p (K, 3) [m]."""
    return float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum()) if len(p) > 1 else 0.0


def plan_fuel_kg(a: AircraftLog, params: AircraftParams) -> float | None:
    """The fuel the plan needs over the aircraft's recorded time [kg]: m' = -eta T (2.2)/(2.3)
    integrated (trapezoid) with the thrust that the inverse feedback linearization (3.27) gives
    for flying the reference: its ground velocity less the truth wind at the aircraft as the
    air velocity, its acceleration as u, the aircraft's recorded mass. None where the reference
    cannot be flown by the model (an inverse not well posed)."""
    t, vg = a.t, a.ref_velocity
    if len(t) < 2:
        return 0.0
    air = vg - a.wind_truth
    speed = np.linalg.norm(air, axis=1)
    psi = np.arctan2(air[:, 1], air[:, 0])
    gamma = np.arcsin(np.clip(air[:, 2] / np.maximum(speed, 1e-9), -1.0, 1.0))
    state = np.column_stack([a.ref_position, speed, psi, gamma, a.state[:, 6]])
    u = np.gradient(air, t, axis=0)
    res = fl.inverse(state, u, params)
    thrust = np.asarray(res.inputs)[:, 0]
    if not np.all(res.well_posed) or not np.all(np.isfinite(thrust)):
        return None
    return float(params.eta_kg_per_ns * np.trapezoid(thrust, t))


def flown_fuel_kg(a: AircraftLog) -> float:
    """The fuel burnt over the recorded time [kg] (the plant's mass)."""
    return float(a.state[0, 6] - a.state[-1, 6]) if len(a.state) else 0.0


def against_plan(a: AircraftLog, params: AircraftParams | None, events: list[dict]) -> dict:
    """The analysis document's per-aircraft "against_plan": path flown and planned [m] over
    the recorded time, fuel [kg] (the plan's None without the aircraft's parameters), and its
    re-plans and steps with a separation slack (its events)."""
    mine = [e["kind"] for e in events if e["aircraft_id"] == a.id]
    flown, planned = path_length_m(a.state[:, 0:3]), path_length_m(a.ref_position)
    fuel = flown_fuel_kg(a)
    plan_fuel = plan_fuel_kg(a, params) if params is not None else None
    return {
        "path_m": flown,
        "plan_path_m": planned,
        "extra_path_m": flown - planned,
        "fuel_kg": fuel,
        "plan_fuel_kg": plan_fuel,
        "extra_fuel_kg": None if plan_fuel is None else fuel - plan_fuel,
        "replans": mine.count("replanned"),
        "replans_failed": mine.count("replan_failed"),
        "slack_steps": mine.count("separation_slack"),
    }


__all__ = [
    "ResolutionSpan",
    "against_plan",
    "flown_fuel_kg",
    "path_length_m",
    "plan_fuel_kg",
    "resolution_spans",
    "resolutions_by_pair",
]
