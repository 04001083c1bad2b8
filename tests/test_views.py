"""The separation-assurance views: the resolution state of each step from the events, the
protected zones and state colours of `fleet replay`, the resolutions on `fleet analyze --plot`'s
plan view."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from logs.reader import RunLog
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


def test_state_colours() -> None:
    from logs.replay import AMBER, PALETTE, RED, state_colours

    got = state_colours(PALETTE[1], np.array([0, 1, 2, 0]))
    assert got.dtype == np.uint8
    assert np.array_equal(got, [PALETTE[1], AMBER, RED, PALETTE[1]])
    assert tuple(AMBER) == (255, 191, 0) and tuple(RED) == (214, 39, 40)


@pytest.fixture(scope="module")
def crossing(tmp_path_factory: pytest.TempPathFactory) -> tuple[RunLog, Path]:
    """The 90-degree crossing with "mpc" for 190 steps: both aircraft resolve from step 0 and
    end their resolutions at steps 174 and 175 (as tests/test_avoidance.py flies it)."""
    from fleet.run.session import recording_for, run
    from fleet.scenario import parse_scenario
    from fleet.scenario.encounters import encounter

    sc = parse_scenario(encounter("crossing-90", "mpc"), "<encounter crossing-90>")
    path = tmp_path_factory.mktemp("views") / "crossing.mcap"
    with recording_for(sc, "views-crossing", path=path) as rec:
        run(sc, steps=190, recording=rec)
    return rec.log(), path


def _rgba(c: np.ndarray) -> int:
    r, g, b = (int(x) for x in c)
    return (r << 24) | (g << 16) | (b << 8) | 0xFF


def test_replay_draws_the_protected_zone_while_in_conflict(crossing, tmp_path: Path) -> None:
    from rerun.chunk import RrdReader

    from fleet.analysis.analyze import log_separation
    from logs.replay import PALETTE, RED, replay

    log, _ = crossing
    rrd = tmp_path / "crossing.rrd"
    sep = log_separation(log)
    replay(log, rrd=str(rrd), zone_m=(sep.h_m, sep.v_m))
    store = RrdReader(rrd).stream().collect()
    for i, (aid, a) in enumerate(log.aircraft.items()):
        states = resolution_states(log.events, aid, a.t)
        assert {0, 2} <= set(states.tolist())  # resolving, then free again after its end
        zone = f"/world/aircraft/{aid}/zone"
        table = store.reader(index="step", contents=zone).to_arrow_table()
        steps = table.column("step").to_pylist()
        assert steps == a.step.tolist()  # a row at every step: a cylinder or an empty batch
        centers = table.column(f"{zone}:Cylinders3D:centers").to_pylist()
        radii = table.column(f"{zone}:Cylinders3D:radii").to_pylist()
        lengths = table.column(f"{zone}:Cylinders3D:lengths").to_pylist()
        for k, s in enumerate(states):
            if s == 0:
                assert centers[k] == [] and radii[k] == [] and lengths[k] == []
            else:
                assert np.array_equal(centers[k][0], a.state[k, 0:3].astype(np.float32))
                assert radii[k] == [pytest.approx(sep.h_m / 2)]
                assert lengths[k] == [pytest.approx(sep.v_m)]  # half-height v/2
        point = f"/world/aircraft/{aid}"
        table = store.reader(index="step", contents=point).to_arrow_table()
        colours = [c[0] for c in table.column(f"{point}:Points3D:colors").to_pylist()]
        want = [_rgba(RED) if s == 2 else _rgba(PALETTE[i]) for s in states]
        assert colours == want
        series = f"/plots/{aid}/resolution_state"
        table = store.reader(index="step", contents=series).to_arrow_table()
        got = [v[0] for v in table.column(f"{series}:Scalars:scalars").to_pylist()]
        assert got == states.astype(float).tolist()


def test_analyze_plot_marks_every_resolution(crossing, tmp_path: Path) -> None:
    from fleet.analysis.analyze import analyze_log
    from logs.separation_plots import plot_plan_view, plot_separation

    log, _ = crossing
    doc = analyze_log(log)
    paths = plot_separation(log, doc, tmp_path / "png")
    assert [p.name for p in paths] == ["separation.png", "plan_view.png"]
    for p in paths:
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and p.stat().st_size > 20_000
    started = [e for e in log.events if e["kind"] == "resolution_started"]
    assert len(started) == 2
    assert plot_plan_view(log, doc, tmp_path / "plan.png") == len(started)


def test_fleet_analyze_plot_from_the_mcap(crossing, tmp_path: Path) -> None:
    from click.testing import CliRunner

    from fleet.cli import main

    _, path = crossing
    out = tmp_path / "png"
    r = CliRunner().invoke(main, ["analyze", str(path), "--plot", str(out)])
    assert r.exit_code == 0, r.output
    assert (out / "plan_view.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
