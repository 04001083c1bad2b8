"""`fleet scenario new` (fleet/scenario/traffic.py): generated traffic starts separated, and its
designed crossings are its only planned losses of separation (checked on the planned
references of the written file, at the bare minima: 5 NM, 1000 ft)."""

from __future__ import annotations

import numpy as np
import pytest

from agents.units import M_PER_FT, M_PER_NM
from fleet.analysis.separation import los_events
from fleet.scenario.files import Scenario, parse_scenario
from fleet.scenario.planning import plan_aircraft
from fleet.scenario.traffic import (
    CHECK_V_M,
    LEVEL_M,
    GeneratorError,
    TrafficSpec,
    generate,
    levels_km,
)

H_M = 5 * M_PER_NM
V_M = 1000 * M_PER_FT


def _initial_los(sc: Scenario) -> list[tuple[str, str, float, float]]:
    """The pairs in LoS at t = 0, from the initial ENU positions: (ids, horizontal [NM],
    vertical [ft])."""
    p = np.array([a.initial.position_m for a in sc.aircraft])
    d = p[None, :, :] - p[:, None, :]
    dh = np.hypot(d[..., 0], d[..., 1])
    dv = np.abs(d[..., 2])
    i, j = np.nonzero(np.triu((dh < H_M) & (dv < V_M), 1))
    ids = [a.id for a in sc.aircraft]
    return [
        (ids[a], ids[b], dh[a, b] / M_PER_NM, dv[a, b] / M_PER_FT)
        for a, b in zip(i.tolist(), j.tolist(), strict=True)
    ]


def _planned_los_pairs(sc: Scenario) -> set[tuple[str, str]]:
    """The pairs whose planned references have a LoS at some time (a 1 s grid, linear between
    samples: los_events finds a LoS between them)."""
    t = np.linspace(0.0, sc.duration_s, int(round(sc.duration_s)) + 1)
    pos = np.stack([plan_aircraft(a).track(t)[0] for a in sc.aircraft], axis=1)
    ids = [a.id for a in sc.aircraft]
    return {(ids[e.i], ids[e.j]) for e in los_events(t, pos, H_M, V_M)}


def _assert_separated_but_crossings(text: str, crossings: int) -> Scenario:
    sc = parse_scenario(text, "<generated>")
    assert _initial_los(sc) == []
    designed = {(f"AC{2 * c + 1}", f"AC{2 * c + 2}") for c in range(crossings)}
    assert _planned_los_pairs(sc) == designed
    return sc


def test_the_reported_case_starts_separated_and_only_the_crossings_conflict() -> None:
    """`--aircraft 20 --seed 44 --crossings 6 --merges 3 --box-km 200` started AC5 and AC8
    4.99 NM and 984 ft apart (flight levels 300 m apart)."""
    spec = TrafficSpec(20, 44, box_km=200.0, crossings=6, merges=3)
    _assert_separated_but_crossings(generate(spec), 6)


BOXES_KM = (200.0, 250.0, 300.0)


@pytest.mark.parametrize("seed", range(30))
def test_generated_traffic_is_separated_but_for_its_designed_crossings(seed: int) -> None:
    box = BOXES_KM[seed % len(BOXES_KM)]
    spec = TrafficSpec(20, seed, box_km=box, crossings=4, merges=2)
    _assert_separated_but_crossings(generate(spec), 4)


@pytest.mark.slow
@pytest.mark.parametrize("box", [*BOXES_KM, 400.0])
@pytest.mark.parametrize("seed", range(30, 80))
def test_generated_traffic_is_separated_over_a_wider_sweep(seed: int, box: float) -> None:
    spec = TrafficSpec(20, seed, box_km=box, crossings=4, merges=2, alt_km=(7.0, 10.0))
    _assert_separated_but_crossings(generate(spec), 4)


def test_dense_traffic_flies_level_tracks_and_stays_separated() -> None:
    """100 aircraft on 3 flight levels of a 300 km box: beyond the first 27 the random flows
    fly their levels' tracks (the same TW pattern translated), and all stay separated."""
    spec = TrafficSpec(100, 3, box_km=300.0, alt_km=(6.0, 7.0), crossings=1, merges=1)
    text = generate(spec)
    assert generate(spec) == text  # deterministic
    sc = _assert_separated_but_crossings(text, 1)
    shapes = {}
    for a in sc.aircraft:
        p = np.array([w.position for w in a.tws])
        shapes.setdefault(tuple(np.round(p - p[0]).ravel()), []).append(a.id)
    tracks = [v for v in shapes.values() if len(v) > 1]
    assert len(tracks) <= 3 and sum(map(len, tracks)) >= 100 - 27  # a track per level
    # the generator checks a track flow with its track's plan translated: the planner depends
    # on the differences of the TWs only
    by_id = {a.id: a for a in sc.aircraft}
    t = np.linspace(0.0, sc.duration_s, 91)
    a, b = (plan_aircraft(by_id[i]).track(t)[0] for i in tracks[0][:2])
    assert np.ptp(b - a, axis=0).max() < 1e-3


def test_flight_levels_are_vertically_separated_with_the_margin() -> None:
    lev = levels_km((6.0, 10.0))
    assert len(lev) == 12 and lev[0] == 6.0 and lev[-1] <= 10.0
    assert np.all(np.diff(lev) * 1e3 > CHECK_V_M) and CHECK_V_M > V_M
    assert LEVEL_M == pytest.approx(1100 * M_PER_FT, abs=1.0)
    sc = parse_scenario(generate(TrafficSpec(30, 2)), "<generated>")
    starts = {round(a.initial.position_m[2]) for a in sc.aircraft}
    assert starts <= {round(z * 1e3) for z in lev}  # every aircraft starts on a flight level
    z = [w.z_m for a in sc.aircraft for w in a.tws]
    assert lev[0] * 1e3 <= min(z) and max(z) <= lev[-1] * 1e3


def test_a_merge_gap_that_cannot_stay_separated_is_refused() -> None:
    with pytest.raises(GeneratorError, match="--merge-gap-s 30.*use >= 55 s"):
        generate(TrafficSpec(4, 1, merge_gap_s=30.0))
    generate(TrafficSpec(4, 1, merges=0, crossings=0, merge_gap_s=30.0))  # no merges: fine


def test_the_generator_gives_up_with_the_reason_when_no_separated_routes_exist() -> None:
    """Eight designed crossings meeting near the centre of a 200 km box on a single level:
    they cannot all be kept apart."""
    spec = TrafficSpec(16, 1, box_km=200.0, alt_km=(6.0, 6.0), crossings=8, merges=0)
    why = "no feasible, separated routes found.*widen --box-km.*fewer aircraft"
    with pytest.raises(GeneratorError, match=why):
        generate(spec)
