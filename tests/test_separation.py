"""Separation analysis: designed encounters (times and distances known in closed form), units,
the brute-force O(N^2) check, state- and intent-based detection."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from agents.detection import intent_based, los_events, state_based
from agents.units import M_PER_FT, M_PER_NM
from fleet.analysis.separation import alert_quality, conflict_events

V = 236.0  # m/s
TS = 2.0


def crossing(d_cpa_m: float, dz_m: float = 0.0, t_c: float = 401.3, steps: int = 400):
    """Two aircraft crossing at right angles at V: A east-bound through the origin at t_c,
    B north-bound, offset so that their closest approach is d_cpa at t_c."""
    t = TS * np.arange(steps + 1)
    pos = np.zeros((len(t), 2, 3))
    pos[:, 0, 0] = V * (t - t_c)
    pos[:, 0, 2] = 8000.0
    # B at (c, V tau + c), tau = t - t_c: the relative position (c - V tau, V tau + c) is
    # shortest at tau = 0, where its length is c sqrt(2) = d_cpa
    c = d_cpa_m / np.sqrt(2.0)
    pos[:, 1, 0] = c
    pos[:, 1, 1] = V * (t - t_c) + c
    pos[:, 1, 2] = 8000.0 + dz_m
    return t, pos


def expected(d_cpa_m: float, h_m: float, t_c: float = 401.3) -> tuple[float, float]:
    vrel = V * np.sqrt(2.0)
    half = np.sqrt(h_m**2 - d_cpa_m**2) / vrel
    return t_c - half, t_c + half


def test_unit_conversions() -> None:
    assert M_PER_NM == 1852.0 and M_PER_FT == 0.3048
    assert 5 * M_PER_NM == 9260.0 and 1000 * M_PER_FT == pytest.approx(304.8)


@pytest.mark.parametrize("d_nm", [0.0, 1.0, 2.5, 4.0])
def test_designed_crossing_is_found_at_its_time_and_distance(d_nm: float) -> None:
    h, v = 5 * M_PER_NM, 1000 * M_PER_FT
    t, pos = crossing(d_nm * M_PER_NM)
    (ev,) = los_events(t, pos, h, v)
    t0, t1 = expected(d_nm * M_PER_NM, h)
    assert (ev.i, ev.j) == (0, 1)
    assert abs(ev.start_s - t0) < 1.0 and abs(ev.end_s - t1) < 1.0
    assert abs(ev.min_h_m - d_nm * M_PER_NM) < 10.0 and abs(ev.t_min_s - 401.3) < 1.0
    assert ev.min_v_m == 0.0


def test_no_loss_where_the_designed_separation_is_1_5_times_the_minima() -> None:
    h, v = 5 * M_PER_NM, 1000 * M_PER_FT
    t, pos = crossing(1.5 * h)
    assert los_events(t, pos, h, v) == []
    t, pos = crossing(0.0, dz_m=1.5 * v)
    assert los_events(t, pos, h, v) == []


def test_the_minima_change_the_events_as_expected() -> None:
    t, pos = crossing(2.0 * M_PER_NM, dz_m=1200 * M_PER_FT)
    assert los_events(t, pos, 5 * M_PER_NM, 1000 * M_PER_FT) == []  # 1200 ft apart
    (ev,) = los_events(t, pos, 5 * M_PER_NM, 1500 * M_PER_FT)
    assert abs(ev.min_v_m - 1200 * M_PER_FT) < 1e-6
    (e3,) = los_events(t, pos, 3 * M_PER_NM, 1500 * M_PER_FT)
    t0, t1 = expected(2.0 * M_PER_NM, 3 * M_PER_NM)
    assert abs(e3.start_s - t0) < 1.0 and abs(e3.end_s - t1) < 1.0
    assert e3.end_s - e3.start_s < ev.end_s - ev.start_s
    assert los_events(t, pos, 1.5 * M_PER_NM, 1500 * M_PER_FT) == []


def brute_force_los(t, pos, h_m, v_m, sub=200):  # noqa: ANN001, ANN201
    """The dense check, written here: every pair, every segment finely sub-sampled (linear
    motion), LoS where both distances are below the minima; (i, j, start, end)."""
    n = pos.shape[1]
    out = []
    s = np.linspace(0.0, 1.0, sub + 1)
    for i in range(n):
        for j in range(i + 1, n):
            d = pos[:, j] - pos[:, i]
            tt = (t[:-1, None] + s[None] * np.diff(t)[:, None]).ravel()
            dd = (d[:-1, None] + s[None, :, None] * np.diff(d, axis=0)[:, None]).reshape(-1, 3)
            los = (np.hypot(dd[:, 0], dd[:, 1]) < h_m) & (np.abs(dd[:, 2]) < v_m)
            edges = np.flatnonzero(np.diff(np.concatenate([[0], los.astype(int), [0]])))
            for a, b in zip(edges[::2], edges[1::2], strict=True):
                out.append((i, j, tt[a], tt[b - 1]))
    return sorted(out, key=lambda e: (e[2], e[0], e[1]))


def test_kd_tree_events_equal_the_brute_force_check_for_20_aircraft() -> None:
    rng = np.random.default_rng(4)
    n, steps = 20, 300
    t = TS * np.arange(steps + 1)
    p0 = np.column_stack(
        [
            rng.uniform(-60e3, 60e3, n),
            rng.uniform(-60e3, 60e3, n),
            rng.choice([7000.0, 7200.0, 7600.0], n),
        ]
    )
    h = rng.uniform(0, 2 * np.pi, n)
    vel = np.column_stack([V * np.cos(h), V * np.sin(h), rng.normal(0, 1.0, n)])
    turn = rng.normal(0, 0.003, n)  # gentle turns: not straight between samples exactly
    pos = np.empty((len(t), n, 3))
    pos[0] = p0
    for k in range(steps):
        c, s = np.cos(turn * TS), np.sin(turn * TS)
        vel[:, 0], vel[:, 1] = c * vel[:, 0] - s * vel[:, 1], s * vel[:, 0] + c * vel[:, 1]
        pos[k + 1] = pos[k] + TS * vel
    h_m, v_m = 5 * M_PER_NM, 1000 * M_PER_FT
    ours = [(e.i, e.j, e.start_s, e.end_s) for e in los_events(t, pos, h_m, v_m)]
    brute = brute_force_los(t, pos, h_m, v_m)
    assert len(ours) >= 5  # the test has encounters to find
    assert [(a, b) for a, b, *_ in ours] == [(a, b) for a, b, *_ in brute]
    # sub-sampled at Ts / 200 = 10 ms: the brute force's times are that close to the exact ones
    np.testing.assert_allclose([e[2:] for e in ours], [e[2:] for e in brute], atol=0.011)


def test_state_based_detection_warns_a_look_ahead_before_the_loss() -> None:
    h, v, look = 5 * M_PER_NM, 1000 * M_PER_FT, 300.0
    t, pos = crossing(1.0 * M_PER_NM)
    vel = np.gradient(pos, TS, axis=0)
    dets = [state_based(pos[k], vel[k], h, v, look) for k in range(len(t))]
    los = los_events(t, pos, h, v)
    (c,) = conflict_events(t, dets, los, "state", look)
    t0, _ = expected(1.0 * M_PER_NM, h)
    assert c.los_start_s == los[0].start_s
    assert t0 - look - TS <= c.first_detected_s <= t0 - look + TS  # the first sample in reach
    assert abs(c.warning_s - (los[0].start_s - c.first_detected_s)) < 1e-9
    k = int(np.searchsorted(t, 300.0))
    (i,) = np.flatnonzero((dets[k].pairs == [0, 1]).all(axis=1))
    assert abs(dets[k].t_cpa[i] - (401.3 - t[k])) < 1e-6
    assert abs(dets[k].d_cpa[i] - 1.0 * M_PER_NM) < 1e-6
    q = alert_quality([c], los)
    assert q["true_alerts"] == 1 and q["false_alerts"] == 0 and q["missed_alerts"] == 0


def test_intent_along_straight_lines_agrees_with_state_based() -> None:
    h, v, look = 5 * M_PER_NM, 1000 * M_PER_FT, 300.0
    t, pos = crossing(1.0 * M_PER_NM)
    vel = np.gradient(pos, TS, axis=0)
    tau = TS * np.arange(151)
    k = 50
    intent = pos[k][:, None, :] + tau[None, :, None] * vel[k][:, None, :]
    di = intent_based(intent, tau, h, v, look)
    ds = state_based(pos[k], vel[k], h, v, look)
    assert len(di.pairs) == len(ds.pairs) == 1
    assert abs(di.t_in[0] - ds.t_in[0]) <= TS and abs(di.d_cpa[0] - ds.d_cpa[0]) < 500.0


def test_intent_based_equals_the_all_pairs_definition_on_a_dense_fleet() -> None:
    """200 random intents (curving, climbing) in a 150 km box: the detected pairs and their
    t_in, t_out, t_cpa, d_cpa equal a check of every pair at every offset, written here."""
    h, v, look = 5 * M_PER_NM, 1000 * M_PER_FT, 300.0
    rng = np.random.default_rng(11)
    n, tau = 200, TS * np.arange(160)  # offsets past the look-ahead are ignored
    p0 = rng.uniform([0, 0, 8000], [150e3, 150e3, 11000], (n, 3))
    psi = rng.uniform(0, 2 * np.pi, n)[:, None] + rng.normal(0, 2e-3, n)[:, None] * tau[None]
    speed = rng.uniform(200, 250, n)[:, None]
    step = np.stack(
        [speed * np.cos(psi), speed * np.sin(psi), rng.normal(0, 5, (n, 1)) + 0 * psi], -1
    )
    intent = p0[:, None, :] + np.concatenate(
        [np.zeros((n, 1, 3)), np.cumsum(step * TS, 1)[:, :-1]], 1
    )
    got = intent_based(intent, tau, h, v, look)
    use = tau <= look
    want = {}
    for i in range(n):
        for j in range(i + 1, n):
            d = intent[j, use] - intent[i, use]
            dh = np.hypot(d[:, 0], d[:, 1])
            los = (dh < h) & (np.abs(d[:, 2]) < v)
            if los.any():
                k = np.flatnonzero(los)
                want[(i, j)] = (tau[k[0]], tau[k[-1]], tau[np.argmin(dh)], dh.min())
    assert len(want) > 20  # the fleet really is dense
    assert {tuple(map(int, pr)) for pr in got.pairs} == set(want)
    for m, pr in enumerate(got.pairs):
        t_in, t_out, t_cpa, d_cpa = want[tuple(map(int, pr))]
        assert (got.t_in[m], got.t_out[m], got.t_cpa[m]) == (t_in, t_out, t_cpa)
        assert abs(got.d_cpa[m] - d_cpa) < 1e-9


def test_fleet_analyze_finds_a_designed_crossing_in_a_log(tmp_path) -> None:  # noqa: ANN001
    import json
    import subprocess
    import sys

    from logs.synthetic import write_tracks_log

    t, pos = crossing(1.0 * M_PER_NM)
    # a third aircraft 1.5 v above the first: never in LoS with either
    third = pos[:, 0] + np.array([0.0, 0.0, 1.5 * 1000 * M_PER_FT])
    path = write_tracks_log(tmp_path / "x.mcap", t, np.concatenate([pos, third[:, None]], axis=1))
    out = tmp_path / "a.json"
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "fleet",
            "analyze",
            str(path),
            "--json",
            str(out),
            "--plot",
            str(tmp_path / "png"),
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0, r.stderr
    assert "losses of separation: 1" in r.stdout and "NM" in r.stdout
    doc = json.loads(out.read_text())
    assert (doc["h_nm"], doc["v_ft"], doc["lookahead_s"]) == (5.0, 1000.0, 300.0)
    (e,) = doc["los_events"]
    t0, t1 = expected(1.0 * M_PER_NM, 5 * M_PER_NM)
    assert e["pair"] == ["AC1", "AC2"]
    assert abs(e["start_s"] - t0) < 1 and abs(e["end_s"] - t1) < 1
    assert (
        abs(e["min_h_nm"] * M_PER_NM - M_PER_NM) < 10
        and e["min_v_ft"] == 0
        and abs(e["t_min_s"] - 401.3) < 1
    )
    methods = {c["method"] for c in doc["conflicts"]}
    assert methods == {"state", "intent"}
    for c in doc["conflicts"]:
        assert c["pair"] == ["AC1", "AC2"] and c["los_start_s"] == e["start_s"]
        assert 290 <= c["warning_s"] <= 302
        assert c["t_in_s"] <= 300 + 1e-6
        if c["method"] == "state":  # the CPA of the straight extrapolation: t_c, 1 M_PER_NM
            assert abs(c["t_cpa_s"] - (401.3 - c["first_detected_s"])) < 1e-6
            assert abs(c["d_cpa_nm"] - 1.0) < 1e-6 and c["t_out_s"] > 300
        else:  # intent: the closest approach within the look-ahead it samples
            assert c["t_cpa_s"] <= 300 and c["d_cpa_nm"] < 5
    ms = {tuple(m["pair"]): m for m in doc["min_separation"]}
    assert ms[("AC1", "AC3")]["min_h_nm"] < 1e-9  # right above, all along
    assert abs(ms[("AC1", "AC3")]["min_v_ft"] - 1500) < 1e-6
    assert (tmp_path / "png" / "plan_view.png").exists()
    # other minima, other events: 0.5 M_PER_NM finds none, 3 M_PER_NM a shorter one
    r = subprocess.run(
        [sys.executable, "-m", "fleet", "analyze", str(path), "--h-nm", "0.5", "--json", str(out)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0 and json.loads(out.read_text())["los_events"] == []


def test_fleet_analyze_takes_the_minima_of_the_scenario_the_log_carries(tmp_path: Path) -> None:
    from click.testing import CliRunner

    from fleet.analysis.analyze import analyze_log, log_separation
    from fleet.cli import main
    from fleet.scenario import SeparationConfig, resolve_scenario_path
    from logs.reader import read_run
    from logs.synthetic import write_synthetic_log

    text = resolve_scenario_path("thesis-sim2").read_text()
    text += "\n[separation]\nh_nm = 3\nv_ft = 2000\nlookahead_s = 120\n"
    path = write_synthetic_log(tmp_path / "s.mcap", 3, 6, horizon=3, wind_samples=0,
                               scenario_text=text)  # fmt: skip
    log = read_run(path)
    assert log_separation(log) == SeparationConfig(h_nm=3.0, v_ft=2000.0, lookahead_s=120.0)
    doc = analyze_log(log)
    assert (doc["h_nm"], doc["v_ft"], doc["lookahead_s"]) == (3.0, 2000.0, 120.0)
    doc = analyze_log(log, v_ft=1000.0)  # a value given wins, the others stay the scenario's
    assert (doc["h_nm"], doc["v_ft"], doc["lookahead_s"]) == (3.0, 1000.0, 120.0)
    r = CliRunner().invoke(main, ["analyze", str(path), "--lookahead-s", "60"])
    assert r.exit_code == 0, r.output
    assert "minima 3 NM / 2000 ft, look-ahead 60 s" in r.output
    # a log without a scenario file (synthetic): the defaults
    bare = read_run(write_synthetic_log(tmp_path / "b.mcap", 2, 4, horizon=3, wind_samples=0))
    assert log_separation(bare) == SeparationConfig()
    doc = analyze_log(bare)
    assert (doc["h_nm"], doc["v_ft"], doc["lookahead_s"]) == (5.0, 1000.0, 300.0)
