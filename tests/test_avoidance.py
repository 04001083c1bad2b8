"""Conflict resolution inside the scenario program: the separating half-spaces of
agents.mpc.SeparationRows in the state-space programs (soft, exact penalty)."""

from __future__ import annotations

import functools

import numpy as np
import pytest

from agents import statespace_mpc as ssm
from agents.discrete import predict
from agents.models import linear_state
from agents.mpc import SeparationRows
from tests.test_statespace_mpc import record


@functools.lru_cache(maxsize=1)
def _recorded() -> tuple:
    return record("thesis-sim2", 25)


def _program(slots: int = 2) -> tuple:
    ac, calls = _recorded()
    c = ac.controller
    mpc = ssm.StateSpaceComponentwiseMPC(ac.params, c.horizon, c.ts_s, separation_slots=slots)
    return mpc, calls[20][:5]


def _scenario_positions(mpc, state, u, wind):  # noqa: ANN001, ANN202
    """p_i^(j) = p_i + Ts sum_{l<i} w_l^(j), i = 1..M, and the air velocities v_i (M, 3)."""
    x = linear_state(state)
    pred, vel = predict(x, u, mpc.ts)
    return pred[None] + mpc.ts * np.cumsum(wind, axis=1), vel


def _rows(steps, normals, offsets, tau=None) -> SeparationRows:  # noqa: ANN001
    st = np.asarray(steps, dtype=np.intp)
    return SeparationRows(
        st,
        np.zeros(len(st)) if tau is None else np.asarray(tau, dtype=float),
        np.asarray(normals, dtype=float).reshape(len(st), 3),
        np.asarray(offsets, dtype=float),
    )


def test_without_rows_the_program_is_the_thesis_one():
    """Slots and slacks that no row uses change nothing: u and h as the program without them
    (the rows are zero rows, sigma has nothing to pay for)."""
    mpc, (state, ref, psi, wind, rest) = _program()
    plain = ssm.StateSpaceComponentwiseMPC(mpc.p, mpc.m, mpc.ts)
    a = mpc.solve(state, ref, psi, wind, rest, separation=SeparationRows.none())
    b = plain.solve(state, ref, psi, wind, rest)
    np.testing.assert_allclose(a.u, b.u, atol=1e-7)
    np.testing.assert_allclose(a.h, b.h, rtol=1e-6, atol=1e-6)
    assert "separation_slack_m" not in a.extra


def test_a_feasible_half_space_holds_in_every_scenario_with_zero_slack():
    """300 m to the right of the reference track from step 8 on (feasible: lateral
    acceleration ~4 m/s^2): met by every one of the N scenario positions, sigma = 0 (the
    penalty is exact), and the bound it costs shows in h."""
    mpc, (state, ref, psi, wind, rest) = _program()
    steps = np.arange(8, mpc.m)
    right = np.column_stack([np.sin(psi[steps]), -np.cos(psi[steps]), np.zeros(len(steps))])
    offs = np.einsum("rc,rc->r", right, ref[steps]) + 300.0
    res = mpc.solve(state, ref, psi, wind, rest, separation=_rows(steps, right, offs))
    assert res.status == "solved"
    assert res.extra["separation_slack_m"] < 1e-6
    pos, _ = _scenario_positions(mpc, state, res.u, wind)
    got = np.einsum("nrc,rc->nr", pos[:, steps], right)
    assert got.min(axis=0).min() >= (offs - 1e-6).min()
    np.testing.assert_array_less(offs - 1e-6, got.min(axis=0))
    plain = mpc.solve(state, ref, psi, wind, rest)
    assert res.h[steps, 1].min() > plain.h[steps, 1].max() + 100.0  # the lateral bound grew


def test_an_infeasible_half_space_is_met_as_far_as_possible_and_its_slack_reported():
    """10 km to the right at step 1 (2 s): impossible, the program still solves, the slack is
    the distance missing and the first input turns hard right."""
    mpc, (state, ref, psi, wind, rest) = _program()
    right = np.array([np.sin(psi[0]), -np.cos(psi[0]), 0.0])
    res = mpc.solve(
        state, ref, psi, wind, rest, separation=_rows([0], right, [right @ ref[0] + 10e3])
    )
    assert res.status == "solved"
    assert 9e3 < res.extra["separation_slack_m"] < 10e3 + 50.0
    assert res.u[0] @ right > 0.5  # m/s^2 toward the half-space


def test_a_half_space_that_cannot_be_met_leaves_the_others_hard():
    """Each row has its own slack: at every step from 8 on, 2 km to the right (impossible)
    and 150 m above the reference (feasible). The lateral rows take the slack, the vertical
    ones still hold in every scenario (one slack per step leaves them 18 m short: free up to
    the lateral shortfall, the climb is not worth its cost)."""
    mpc, (state, ref, psi, wind, rest) = _program()
    steps = np.arange(8, mpc.m)
    right = np.column_stack([np.sin(psi[steps]), -np.cos(psi[steps]), np.zeros(len(steps))])
    up = np.tile([0.0, 0.0, 1.0], (len(steps), 1))
    lateral = np.einsum("rc,rc->r", right, ref[steps]) + 2e3
    above = ref[steps, 2] + 150.0
    rows = _rows(np.r_[steps, steps], np.vstack([right, up]), np.r_[lateral, above])
    res = mpc.solve(state, ref, psi, wind, rest, separation=rows)
    assert res.status == "solved" and res.extra["separation_slack_m"] > 500.0
    pos, _ = _scenario_positions(mpc, state, res.u, wind)
    assert pos[:, steps, 2].min(axis=0).min() >= above.min() - 1e-3
    np.testing.assert_array_less(above - 1e-3, pos[:, steps, 2].min(axis=0))


def test_of_two_half_spaces_that_cannot_both_hold_the_heavier_one_is_met():
    """At step 10, 1 km right of the reference and 1 km left of it: 2 km apart, one must give.
    With the right-hand row's penalty 10 times the left's, the right one holds in every
    scenario and the left one takes the whole shortfall; with the penalties swapped, the
    other way round."""
    mpc, (state, ref, psi, wind, rest) = _program()
    right = np.array([np.sin(psi[10]), -np.cos(psi[10]), 0.0])
    offs = [right @ ref[10] + 1e3, -right @ ref[10] + 1e3]
    for pen, met in (([10.0, 1.0], 0), ([1.0, 10.0], 1)):
        rows = SeparationRows(np.array([10, 10], np.intp), np.zeros(2), np.array([right, -right]),
                              np.asarray(offs), np.asarray(pen))  # fmt: skip
        res = mpc.solve(state, ref, psi, wind, rest, separation=rows)
        assert res.status == "solved"
        # 2 km and the scenarios' spread across the track at step 10 (both rows hold for
        # every scenario: the met one for its worst, the other short of its own worst)
        assert 2e3 - 1.0 < res.extra["separation_slack_m"] < 2e3 + 400.0
        pos, _ = _scenario_positions(mpc, state, res.u, wind)
        got = (pos[:, 10] @ rows.normals[met]).min()
        assert got >= offs[met] - 1e-3


def test_slack_penalty_is_heavier_for_the_rows_nearer_in_time():
    from agents.avoidance import PENALTY_FLOOR, slack_penalty

    got = slack_penalty(np.array([0.0, 2.0, 4.0, 40.0, 200.0, 2000.0]), 40.0, 2.0)
    np.testing.assert_allclose(got, [20.0, 20.0, 10.0, 1.0, 0.2, PENALTY_FLOOR])
    assert SeparationRows.none().penalty.shape == (0,)
    with pytest.raises(ValueError, match="penalty"):
        SeparationRows(np.zeros(1, np.intp), np.zeros(1), np.zeros((1, 3)), np.zeros(1),
                       np.zeros(1))  # fmt: skip


def test_a_conflict_beyond_the_horizon_is_asked_at_its_own_time():
    """A row at the last step continued 200 s straight: 2 km to the right then. The solution
    turns (its last ground velocity points right of the reference's) and its straight
    continuation meets the row in every scenario, sigma = 0."""
    mpc, (state, ref, psi, wind, rest) = _program()
    last, tau = mpc.m - 1, 200.0
    right = np.array([np.sin(psi[last]), -np.cos(psi[last]), 0.0])
    v_ref = (ref[last] - ref[last - 1]) / mpc.ts
    want = right @ (ref[last] + tau * v_ref) + 2000.0
    res = mpc.solve(state, ref, psi, wind, rest, separation=_rows([last], right, [want], tau=[tau]))
    assert res.status == "solved" and res.extra["separation_slack_m"] < 1e-6
    pos, vel = _scenario_positions(mpc, state, res.u, wind)
    cont = pos[:, last] + tau * (vel[last][None] + wind[:, last])
    assert (cont @ right).min() >= want - 1e-6
    ground = vel[last] + wind[:, last].mean(axis=0)
    assert (ground - v_ref) @ right > 5.0  # m/s across the reference track


def test_rows_beyond_the_slots_grow_them():
    mpc, (state, ref, psi, wind, rest) = _program(slots=1)
    right = np.array([np.sin(psi[10]), -np.cos(psi[10]), 0.0])
    up = np.array([0.0, 0.0, 1.0])
    rows = _rows([10, 10, 10], [right, right, up],
                 [right @ ref[10] + 50.0, right @ ref[10] + 80.0, ref[10, 2] + 20.0])  # fmt: skip
    res = mpc.solve(state, ref, psi, wind, rest, separation=rows)
    assert res.status == "solved" and res.extra["separation_slack_m"] < 1e-6
    assert mpc.slots["separation"].k >= 3
    pos, _ = _scenario_positions(mpc, state, res.u, wind)
    assert (pos[:, 10] @ right).min() >= right @ ref[10] + 80.0 - 1e-6
    assert pos[:, 10, 2].min() >= ref[10, 2] + 20.0 - 1e-6


def test_a_program_without_slots_refuses_rows():
    ac, calls = _recorded()
    mpc = ssm.StateSpaceComponentwiseMPC(ac.params, ac.controller.horizon, ac.controller.ts_s)
    state, ref, psi, wind, rest = calls[20][:5]
    with pytest.raises(ValueError, match="without separation rows"):
        mpc.solve(state, ref, psi, wind, rest,
                  separation=_rows([3], [[0.0, 0.0, 1.0]], [ref[3, 2] + 10.0]))  # fmt: skip


def test_idle_separation_slots_shrink_and_still_take_rows():
    """After SHRINK_AFTER solves without separation rows the family halves, as the others, and
    keeps its kind: rows added then are written (on e_i, w_i and sigma_i) and hold."""
    mpc, (state, ref, psi, wind, rest) = _program(slots=2)
    up = np.array([0.0, 0.0, 1.0])
    many = _rows([5] * 8, [up] * 8, ref[5, 2] + np.arange(8.0))  # 8 rows at one step: grows
    mpc.solve(state, ref, psi, wind, rest, separation=many)
    assert mpc.slots["separation"].k == 8
    for _ in range(ssm.SHRINK_AFTER + 1):
        mpc.solve(state, ref, psi, wind, rest, separation=SeparationRows.none())
    s = mpc.slots["separation"]
    assert s.k == 4 and isinstance(s, ssm.SeparationSlots)
    last, tau = mpc.m - 1, 100.0
    right = np.array([np.sin(psi[last]), -np.cos(psi[last]), 0.0])
    v_ref = (ref[last] - ref[last - 1]) / mpc.ts
    want = right @ (ref[last] + tau * v_ref) + 500.0
    res = mpc.solve(state, ref, psi, wind, rest, separation=_rows([last], right, [want], [tau]))
    assert res.status == "solved" and res.extra["separation_slack_m"] < 1e-6
    pos, vel = _scenario_positions(mpc, state, res.u, wind)
    assert ((pos[:, last] + tau * (vel[last][None] + wind[:, last])) @ right).min() >= want - 1e-6


# --- designed encounters, closed loop ---------------------------------------------------------


def _fly_encounter(kind: str, avoidance: str, steps: int | None = None) -> tuple:
    """Fly one designed encounter in-process; its records, summary and events."""
    from fleet.analysis.summary import summary_from_log
    from fleet.run.session import recording_for, run
    from fleet.scenario import parse_scenario
    from fleet.scenario.encounters import encounter

    sc = parse_scenario(encounter(kind, avoidance), f"<encounter {kind}>")
    with recording_for(sc, f"enc-{kind}") as rec:
        recs = run(sc, steps=steps, recording=rec)
    log = rec.log()
    return sc, recs, summary_from_log(log), log.events


def _losses(sc, recs) -> list:  # noqa: ANN001
    from agents.detection import los_events

    t = recs[0].t
    pos = np.stack([r.states[:, 0:3] for r in recs], axis=1)
    return los_events(t, pos, sc.separation.h_m, sc.separation.v_m)


KINDS = ["head-on", "crossing-90", "crossing-45", "overtaking", "converging-3", "climb-through"]


@pytest.mark.parametrize("kind", KINDS)
def test_a_designed_encounter_without_avoidance_loses_separation(kind):
    """Planned to meet: with avoidance "none" every pair designed to meet loses separation,
    and each aircraft's detection saw it coming (a conflict_detected event)."""
    sc, recs, _, events = _fly_encounter(kind, "none")
    los = _losses(sc, recs)
    n = len(recs)
    assert {(e.i, e.j) for e in los} == {(i, j) for i in range(n) for j in range(i + 1, n)}
    seen = {e["aircraft_id"] for e in events if e["kind"] == "conflict_detected"}
    assert seen == {r.aircraft_id for r in recs}
    assert not [e for e in events if e["kind"] == "resolution_started"]


@pytest.mark.parametrize("kind", KINDS)
def test_a_designed_encounter_with_mpc_avoidance_keeps_separation(kind):
    """Avoidance "mpc": no loss of separation, every aircraft resolved (resolution_started,
    then resolution_ended), every limit ratio within 1 + 1e-9, no agent lost, and each TW met
    within its tolerances (through the re-plans) or named missed by a re-plan (flown 30 s
    past the last TW)."""
    sc, recs, doc, events = _fly_encounter(kind, "mpc", steps=315)
    assert _losses(sc, recs) == []
    missed = {  # (aircraft, TW) a re-plan left out as out of reach
        (e["aircraft_id"], int(i))
        for e in events
        if e["kind"] == "replanned" and "out of reach" in e["reason"]
        for i in e["reason"].split("; TW ")[1].split(" out of reach")[0].split(", ")
    }
    for a, ac in zip(doc["aircraft"], sc.aircraft, strict=True):
        assert max(a["limit_ratio_max"].values()) <= 1 + 1e-9, (a["id"], a["limit_ratio_max"])
        assert a["agent_lost_at_s"] is None
        crossed = {c["index"]: c for c in a["tw"]}
        for i, tw in enumerate(ac.tws, start=1):
            c = crossed.get(i)
            met = c is not None and (abs(c["time_error_s"]) <= tw.time_tol_s
                                     and abs(c["lateral_miss_m"]) <= tw.half_width_m
                                     and abs(c["vertical_miss_m"]) <= tw.half_height_m)  # fmt: skip
            assert met or (ac.id, i) in missed, (ac.id, i, c)
    for kind_ in ("resolution_started", "resolution_ended"):
        assert {e["aircraft_id"] for e in events if e["kind"] == kind_} == {
            r.aircraft_id for r in recs
        }


@pytest.mark.slow
@pytest.mark.parametrize("kind", KINDS)
def test_a_designed_encounter_with_mvp_avoidance_keeps_separation(kind):
    """BlueSky's MVP (its velocity tracked by the same MPC): no loss of separation either,
    limits within 1 + 1e-9."""
    sc, recs, doc, events = _fly_encounter(kind, "mvp")
    assert _losses(sc, recs) == []
    for a in doc["aircraft"]:
        assert max(a["limit_ratio_max"].values()) <= 1 + 1e-9, (a["id"], a["limit_ratio_max"])
    assert {e["aircraft_id"] for e in events if e["kind"] == "resolution_started"}


def test_in_process_and_processes_modes_agree_with_avoidance_on(tmp_path):
    """The crossing at 90 deg with "mpc", 200 steps (the resolution starts at the first step):
    `fleet run` in-process and in processes mode give the same summary apart from timing,
    the same events (in processes mode the agents' events of one step arrive in any order),
    and the resolution happened in both."""
    import json
    import subprocess
    import sys

    from fleet.scenario.encounters import encounter
    from logs.reader import read_run

    path = tmp_path / "crossing.toml"
    path.write_text(encounter("crossing-90", "mpc"))
    docs, events = [], []
    for mode in ("inprocess", "processes"):
        out = tmp_path / mode
        r = subprocess.run(
            [sys.executable, "-m", "fleet", "run", str(path), "--out", str(out), "--steps",
             "200", "-q", "--mode", mode],
            capture_output=True, text=True, timeout=600,
        )  # fmt: skip
        assert r.returncode == 0, r.stderr
        doc = json.loads((out / "summary.json").read_text())
        for a in doc["aircraft"]:
            a.pop("solve_ms", None)
        docs.append(doc)
        events.append([(e["t_s"], e["aircraft_id"], e["kind"], e["reason"])
                       for e in read_run(out / "run.mcap").events])  # fmt: skip
    assert docs[0] == docs[1]
    assert sorted(events[0]) == sorted(events[1])  # agents' events of a step come in any order
    assert {e[1] for e in events[0] if e[2] == "resolution_started"} == {"AC1", "AC2"}


MC_RUNS = 20  # Monte Carlo runs of the 90-degree crossing per mode (each its own wind draw)


@pytest.mark.slow
def test_monte_carlo_on_the_90_degree_crossing(tmp_path):
    """`fleet montecarlo` on the crossing at 90 deg: with "none" every run loses separation
    (P(LoS) = 1), with "mpc" none does (P(LoS) = 0 over MC_RUNS wind draws, and its
    Clopper-Pearson upper bound at beta = 1e-6 is 1 - beta^(1/n), 0.499 for 20 runs)."""
    from fleet.analysis.montecarlo import clopper_pearson_upper, run_montecarlo
    from fleet.scenario import parse_scenario
    from fleet.scenario.encounters import encounter

    got = {}
    for mode in ("none", "mpc"):
        sc = parse_scenario(encounter("crossing-90", mode), f"<crossing-90 {mode}>")
        doc = run_montecarlo(sc, MC_RUNS, tmp_path / mode, jobs=2, steps=250)
        (pair,) = doc["pairs"]
        got[mode] = pair
    assert got["none"]["p_los"] == 1.0
    assert got["mpc"]["p_los"] == 0.0
    upper = 1.0 - 1e-6 ** (1.0 / MC_RUNS)
    assert got["mpc"]["p_los_upper"] == pytest.approx(upper, rel=1e-9)
    assert clopper_pearson_upper(0, MC_RUNS, 1e-6) == pytest.approx(0.4988, abs=1e-4)


@pytest.mark.slow
def test_generated_traffic_with_mpc_keeps_separation_through_escapes():
    """Generated traffic of the README's table (20 aircraft, 4 crossings, 2 merges), seed 5,
    flown as the bench flies it: no loss of separation with "mpc" (without the escapes,
    f13c86b lost it 3 times: AC9 and AC12 in a state-based conflict 54 s ahead that started
    no resolution, AC9 and AC10 50 s ahead), some of it by escapes, every limit ratio within
    1 + 1e-9."""
    from bench.bench_avoidance import BEYOND_LAST_TW_S, traffic_text, with_avoidance
    from fleet.analysis.summary import summary_from_log
    from fleet.run.session import recording_for, run
    from fleet.scenario import parse_scenario

    sc = parse_scenario(with_avoidance(traffic_text(20, 5, 4, 2), "mpc"), "<traffic seed 5>")
    last = max(ac.tws[-1].t_s for ac in sc.aircraft)
    ts = min(ac.controller.ts_s for ac in sc.aircraft)
    steps = int(np.ceil((last + BEYOND_LAST_TW_S) / ts))  # the bench's flight
    with recording_for(sc, "traffic-5") as rec:
        recs = run(sc, steps=steps, recording=rec)
    log = rec.log()
    assert _losses(sc, recs) == []
    assert any("escape" in e["reason"] for e in log.events if e["kind"].startswith("resolution"))
    for a in summary_from_log(log)["aircraft"]:
        assert max(a["limit_ratio_max"].values()) <= 1 + 1e-9, (a["id"], a["limit_ratio_max"])
