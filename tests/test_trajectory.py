"""The TW trajectory generator (thesis Chapter 4): Table 4.1 and random sequences."""

from __future__ import annotations

import numpy as np
import pytest

from agents.atmosphere import G0
from agents.params import preset
from agents.trajectory import TW, PlanError, Trajectory, design_limits, plan
from agents.trajectory import leg as leg_mod
from agents.trajectory.export import trajectory_document
from agents.trajectory.leg import LegEnds, PathLimits
from agents.trajectory.primitives import PATH_ANGLE, PrimitiveArrays, evaluate
from agents.trajectory.random_tws import random_tws
from agents.trajectory.roots import find_root
from fleet.scenario import load_scenario, parse_scenario, resolve_scenario_path
from fleet.scenario.planning import plan_aircraft
from fleet.scenario.traffic import TrafficSpec, generate

TABLES = ["table41a", "table41b", "table41c", "table41c-shortest"]
DISC = 1e-6  # relative discretization tolerance of sampled limits


def planned(name: str) -> tuple[Trajectory, object]:
    ac = load_scenario(resolve_scenario_path(name)).aircraft[0]
    return plan_aircraft(ac), ac


@pytest.fixture(scope="module")
def tables() -> dict[str, tuple[Trajectory, object]]:
    return {name: planned(name) for name in TABLES}


def check_properties(traj: Trajectory, params) -> None:  # noqa: ANN001
    """Every property of the issue: TW centres, continuity, limits along the trajectory."""
    lim = traj.limits
    # TW centres: within 1 m at the TW time (the time law is exact: the time error is 0 s)
    centres = np.array([tw.position for tw in traj.tws])
    ref = traj.reference(np.array([tw.t_s for tw in traj.tws]))
    assert np.linalg.norm(ref["position"] - centres, axis=1).max() < 1.0
    # continuity at every primitive joint
    prims = traj.primitives
    arr = PrimitiveArrays.of(prims)
    idx = np.arange(len(prims) - 1)
    if idx.size:
        end = evaluate(arr, idx, arr.length[:-1])
        start = evaluate(arr, idx + 1, np.zeros(len(idx)))
        assert np.linalg.norm(end.position - start.position, axis=1).max() < 1e-3
        cos = np.clip(np.sum(end.tangent * start.tangent, axis=1), -1.0, 1.0)
        assert np.arccos(cos).max() < 1e-6
    # speed continuous: at every speed-piece boundary, left and right limits agree
    tb = traj._t[1:]  # noqa: SLF001
    if tb.size:
        _, v_left, _ = traj.distance(tb - 1e-7)
        _, v_right, _ = traj.distance(tb + 1e-7)
        assert np.abs(v_left - v_right).max() < 1e-5
    # limits along the sampled trajectory
    t = np.linspace(traj.t_start, traj.t_end, 20001)
    r = traj.reference(t)
    v, acc, vel = r["speed"], r["acceleration"], r["velocity"]
    assert v.min() >= lim.v_min_ms * (1 - DISC) and v.max() <= params.v_max_ms * (1 + DISC)
    assert r["gamma"].min() >= params.gamma_min_rad - 1e-9
    assert r["gamma"].max() <= params.gamma_max_rad + 1e-9
    vdot = np.sum(acc * vel, axis=1) / v
    assert np.abs(vdot).max() <= params.a_l_ms2 * (1 + DISC)
    assert np.abs(acc[:, 2]).max() <= params.a_z_ms2 * (1 + DISC)
    # horizontal turn radius >= R and implied bank angle tan(phi) = V psi' / g <= tan(phi_max)
    vxy = vel[:, :2]
    cross = np.abs(vxy[:, 0] * acc[:, 1] - vxy[:, 1] * acc[:, 0])
    speed_h = np.linalg.norm(vxy, axis=1)
    turning = cross > 1e-9
    if np.any(turning):
        radius_h = speed_h[turning] ** 3 / cross[turning]
        assert radius_h.min() >= lim.path.turn_radius_m * (1 - DISC)
    tan_phi = cross / speed_h / G0
    assert tan_phi.max() <= np.tan(params.phi_max_rad) * (1 + DISC)
    # vertical radius >= R_gamma on every path-angle arc: |d gamma / d sigma| <= 1/R_gamma
    on_cz = arr.kind[r["primitive"]] == PATH_ANGLE
    if np.any(on_cz):
        normal = np.linalg.norm(np.cross(vel[on_cz], acc[on_cz]), axis=1) / v[on_cz] ** 3
        assert normal.max() <= (1 + DISC) / lim.path.vertical_radius_m
    for p in prims:
        if p.kind == PATH_ANGLE:
            assert p.radius >= lim.path.vertical_radius_m


@pytest.mark.parametrize("name", TABLES)
def test_table_4_1_properties(tables, name):
    traj, ac = tables[name]
    check_properties(traj, ac.params)


def test_table_4_1_uses_the_thesis_radii(tables):
    for name in TABLES:
        traj, _ = tables[name]
        assert traj.limits.path.turn_radius_m == 8000.0
        assert traj.limits.path.vertical_radius_m == 41000.0


def test_speed_profiles_of_table_4_1(tables):
    kinds = {n: [leg.profile.kind for leg in tables[n][0].legs] for n in TABLES}
    assert set(kinds["table41a"]) == {"constant"}  # Fig. 4.3: constant speed is feasible
    assert set(kinds["table41c"]) == {"constant"}  # Fig. 4.6: constant velocity profile
    pwa = {
        (leg.from_tw, leg.to_tw) for leg in tables["table41b"][0].legs if leg.profile.kind == "pwa"
    }
    # Fig. 4.4-4.5: 4-5 is a straight line too long for V, 6-7 almost straight, both sped up
    assert {(4, 5), (6, 7)} <= pwa
    b = tables["table41b"][0].legs
    a = tables["table41a"][0].legs
    # "the path between point 8 and 9 is longer than the one designed in Figure 4.3"
    assert b[7].path.length_m > a[7].path.length_m
    assert all(
        leg.profile.vc > leg.profile.speeds[0]
        for leg in b
        if (leg.from_tw, leg.to_tw) in {(4, 5), (6, 7)}
    )
    # Dref = 0: PWA everywhere and a shorter path than (c)
    short = tables["table41c-shortest"][0]
    assert set(kinds["table41c-shortest"]) == {"pwa"}
    assert short.total_length < tables["table41c"][0].total_length


def test_constant_legs_have_length_dref_exactly(tables):
    for name in ("table41a", "table41c"):
        for leg in tables[name][0].legs:
            assert leg.path.length_m == pytest.approx(leg.path.dref_m, abs=1e-5)
            assert leg.path.dref_m == pytest.approx(850 / 3.6 * (leg.t1 - leg.t0), rel=1e-12)


def test_reference_is_consistent_with_its_own_derivatives(tables):
    traj, _ = tables["table41b"]
    t = np.linspace(traj.t_start + 1, traj.t_end - 1, 5001)
    h = 1e-3
    r0, rp, rm = traj.reference(t), traj.reference(t + h), traj.reference(t - h)
    np.testing.assert_allclose(
        (rp["position"] - rm["position"]) / (2 * h), r0["velocity"], atol=2e-4
    )
    fd_acc = (rp["velocity"] - rm["velocity"]) / (2 * h)
    ok = np.all(np.abs(fd_acc - r0["acceleration"]) < 1e-3, axis=1)
    assert ok.mean() > 0.995  # all but the samples straddling a joint
    heading = np.arctan2(r0["velocity"][:, 1], r0["velocity"][:, 0])
    np.testing.assert_allclose(np.cos(heading - r0["psi"]), 1.0, atol=1e-12)


def test_reference_beyond_the_ends_continues_straight(tables):
    traj, _ = tables["table41a"]
    end = traj.reference(np.array([traj.t_end]))
    later = traj.reference(np.array([traj.t_end + 10.0]))
    np.testing.assert_allclose(
        later["position"], end["position"] + 10.0 * end["velocity"], atol=1e-6
    )


def test_json_document_contract(tables):
    traj, ac = tables["table41b"]
    doc = trajectory_document(ac.id, traj)
    assert doc["id"] == "AC1"
    assert [(leg["from_tw"], leg["to_tw"]) for leg in doc["legs"]] == [
        (i, i + 1) for i in range(1, 9)
    ]
    assert {leg["speed_profile"] for leg in doc["legs"]} == {"constant", "pwa"}
    assert {s["kind"] for s in doc["segments"]} <= {"straight", "heading", "path_angle"}
    total = sum(s["length_m"] for s in doc["segments"])
    assert total == pytest.approx(sum(leg["length_m"] for leg in doc["legs"]), rel=1e-12)
    s = doc["samples"]
    assert s["t_s"][0] == 0.0 and s["t_s"][-1] == 1820.0
    assert np.all(np.diff(s["t_s"]) == 1.0)
    assert all(len(s[k]) == len(s["t_s"]) for k in ("x_m", "y_m", "z_m", "vx_ms", "vy_ms", "vz_ms"))
    assert s["x_m"][0] == pytest.approx(-40000.0, abs=1e-6)


def _tws(points):
    return [TW(np.array(p[:3], dtype=float), float(p[3])) for p in points]


def test_impossible_sets_get_a_clear_error_naming_the_pair():
    lim = design_limits(preset("thesis-sim2"), 850 / 3.6, 8000.0, 41000.0)
    # TW 2 -> TW 3 needs 3000 km/h
    with pytest.raises(PlanError) as exc:
        plan(_tws([(0, 0, 5000, 0), (40e3, 0, 5000, 170), (140e3, 0, 5000, 290)]), lim, 0.0)
    assert (exc.value.from_tw, exc.value.to_tw) == (2, 3)
    assert "km/h" in str(exc.value) and str(exc.value).startswith("TW 2 -> TW 3:")
    # "too slow" is not impossible: the path is lengthened (R3 and R5 nearly parallel) and
    # flown at V, as (4.39) asks; 40 km in 1830 s becomes a 432 km constant-speed leg
    slow = plan(_tws([(0, 0, 5000, 0), (40e3, 0, 5000, 170), (80e3, 0, 5000, 2000)]), lim, 0.0)
    assert slow.legs[1].profile.kind == "constant"
    assert slow.legs[1].path.length_m == pytest.approx(850 / 3.6 * 1830, abs=1e-5)
    # behind the aircraft and 3 km away: the turn-around (radius R) makes an 88 km path
    with pytest.raises(PlanError) as exc:
        plan(_tws([(0, 0, 5000, 0), (-3e3, 1e3, 5000, 60)]), lim, 0.0)
    assert (exc.value.from_tw, exc.value.to_tw) == (1, 2)
    assert "88.43 km in 60 s" in exc.value.reason
    # a TW 60 km behind, with time for the turn-around, plans (a reversal, no crash)
    back = plan(_tws([(0, 0, 5000, 0), (-60e3, 0, 5000, 2.0 * 60e3 / (850 / 3.6))]), lim, 0.0)
    check_properties(back, preset("thesis-sim2"))
    # directly above: only a spiral would do, which seven primitives cannot close exactly
    with pytest.raises(PlanError, match="0.0 km apart horizontally, too close"):
        plan(_tws([(0, 0, 5000, 0), (0, 0, 6000, 300)]), lim, 0.0)
    with pytest.raises(PlanError, match="same position"):
        plan(_tws([(0, 0, 5000, 0), (0, 0, 5000, 300)]), lim, 0.0)
    with pytest.raises(PlanError, match="not finite"):
        plan(_tws([(0, 0, 5000, 0), (np.nan, 0, 5000, 300)]), lim, 0.0)
    # a 6 km climb over 30 km: at gamma_max the path must be 80 km long, which 130 s can't fly
    with pytest.raises(PlanError) as exc:
        plan(_tws([(0, 0, 3000, 0), (30e3, 0, 9000, 130)]), lim, 0.0)
    assert (exc.value.from_tw, exc.value.to_tw) == (1, 2)
    assert "80.49 km in 130 s" in exc.value.reason
    with pytest.raises(PlanError, match="increase"):
        plan(_tws([(0, 0, 3000, 0), (30e3, 0, 3000, 0)]), lim, 0.0)


def test_nominal_speed_and_initial_path_angle_are_checked():
    p = preset("thesis-sim1")
    tws = _tws([(0, 0, 5000, 0), (40e3, 0, 5000, 170)])
    with pytest.raises(PlanError, match="nominal speed 950 km/h outside"):
        plan(tws, design_limits(p, 950 / 3.6), 0.0)
    with pytest.raises(PlanError, match="R_gamma = 41.0 km exceed aZ above"):
        plan(tws, design_limits(p, 900 / 3.6, 8000.0, 41000.0), 0.0)
    with pytest.raises(PlanError, match="initial path angle"):
        plan(tws, design_limits(p, 850 / 3.6), 0.0, gamma0=np.radians(10.0))


def test_derived_radii_follow_the_limits():
    p = preset("thesis-sim2")
    lim = design_limits(p, 850 / 3.6)
    assert lim.path.turn_radius_m == pytest.approx(p.v_max_ms**2 / (G0 * np.tan(p.phi_max_rad)))
    assert lim.path.turn_radius_m == pytest.approx(7765.0, abs=0.5)  # (910 km/h)^2 / (g tan 40)
    az = p.a_z_ms2 - p.a_l_ms2 * np.sin(p.gamma_max_rad)
    assert lim.path.vertical_radius_m == pytest.approx(p.v_max_ms**2 / az)
    assert lim.path.vertical_radius_m >= p.v_max_ms**2 / p.a_z_ms2  # (4.14)


@pytest.mark.slow
def test_random_feasible_sequences_all_plan_and_hold_every_property():
    results = []
    for name in ("thesis-sim2", "thesis-sim1"):
        p = preset(name)
        lim = design_limits(p, 850 / 3.6)
        for seed in range(50):
            tws, psi0 = random_tws(np.random.default_rng(seed), 850 / 3.6)
            assert 5 <= len(tws) <= 12
            try:
                traj = plan(tws, lim, psi0)
            except PlanError as exc:
                results.append((name, seed, str(exc)))
                continue
            check_properties(traj, p)
            results.append((name, seed, None))
    failures = [r for r in results if r[2] is not None]
    rate = 1 - len(failures) / len(results)
    print(
        f"random TW sequences: {len(results) - len(failures)}/{len(results)} planned ({rate:.0%})"
    )
    assert not failures, failures


# --- the fast search (issue 12): the same outcome as the whole-grid, SciPy-solved search ---


@pytest.fixture(scope="module")
def sample_legs(tables) -> list[tuple[LegEnds, PathLimits, float]]:
    """Every leg of Table 4.1 and of a small generated scenario (mostly legs with no exact
    path: their TW times are the straight-line distance at V)."""
    legs = []
    gen = parse_scenario(generate(TrafficSpec(4, 3)), "<generated>")
    trajs = [tables[name][0] for name in TABLES] + [plan_aircraft(ac) for ac in gen.aircraft]
    for traj in trajs:
        legs += [(leg.ends, traj.limits.path, leg.path.dref_m) for leg in traj.legs]
    return legs


def _grid(ends: LegEnds, lim: PathLimits, lr1: float, rows: int = 25):
    d1 = np.arange(0.0, 2 * np.pi, leg_mod.DPSI1_STEP)[None, :]
    g7 = leg_mod._grid7(leg_mod.DPSI7_STEP)[:rows]  # noqa: SLF001
    lr7 = np.array([g[0] for g in g7])[:, None]
    d7 = np.array([g[1] for g in g7])[:, None]
    return d1, lr7, d7


def test_root_finder_takes_scipys_steps():
    from scipy.optimize import elementwise

    rng = np.random.default_rng(0)
    c, k = rng.uniform(-3, 3, 500), rng.uniform(0.1, 5, 500)

    def f(x, c, k):  # NaN beyond x = c, as the inadmissible candidates of the length roots
        return np.where(x > c, np.nan, np.sin(k * x) + 0.3 * x**3 - c)

    a, b = np.full(500, -2.0), np.full(500, 2.5)
    tol = {"xatol": 1e-15, "xrtol": 1e-15, "fatol": 1e-9}
    ref = elementwise.find_root(f, (a, b), args=(c, k), tolerances={**tol, "frtol": 0.0})
    got = find_root(f, a, b, (c, k), **tol)
    np.testing.assert_array_equal(got.success, ref.success)
    np.testing.assert_array_equal(got.x, ref.x)
    np.testing.assert_array_equal(got.f_x, ref.f_x)


def test_closed_form_gamma2_is_the_root_of_4_31(sample_legs):
    for ends, lim, _ in sample_legs:
        lr1 = leg_mod.turn_direction_1(ends)
        d1, lr7, d7 = (x.ravel() for x in np.broadcast_arrays(*_grid(ends, lim, lr1, rows=9)))
        hz = leg_mod._horizontal(ends, lim, lr1, d1, lr7, d7)  # noqa: SLF001
        got = leg_mod._solve_gamma2(ends, lim, hz)  # noqa: SLF001
        # the whole bracket by Chandrupatla's method, as before the closed form
        ref = find_root(
            lambda g, e, m, ends=ends, lim=lim: leg_mod._ez(g, e, m, ends, lim),  # noqa: SLF001
            np.full(d1.size, lim.gamma_min_rad),
            np.full(d1.size, lim.gamma_max_rad),
            (hz.e0, hz.m),
            **leg_mod.Z_TOL,
        )
        want = np.where(ref.success, ref.x, np.nan)
        np.testing.assert_array_equal(np.isfinite(got), np.isfinite(want))
        # the same root (the bracketed one stops at |eps_Z| <= 1e-9 m, a few 1e-12 rad off),
        # except where the bracket holds several and neither gives an admissible path
        adm = [
            leg_mod._admissible(lim, *leg_mod._straights(ends, lim, hz, g))  # noqa: SLF001
            for g in (got, want)
        ]
        same = np.isclose(got, want, rtol=0, atol=1e-10, equal_nan=True)
        assert np.all(same | ~(adm[0] | adm[1]))
        assert np.mean(same) > 0.95
        # and a root to rounding: |eps_Z| within 1e-9 m, or gamma2 within 1e-15 rad where
        # R3 + Cxy4 + R5 is thousands of km long (inadmissible there, h3 and h5 < 0)
        ez = np.abs(leg_mod._ez(got, hz.e0, hz.m, ends, lim))  # noqa: SLF001
        assert np.all(
            ez[np.isfinite(got)]
            <= (leg_mod.Z_TOL["fatol"] + 1e-15 * np.abs(hz.m))[np.isfinite(got)]
        )


def test_length_bound_is_below_every_admissible_length(sample_legs):
    for ends, lim, _ in sample_legs:
        for lr1 in (1.0, -1.0):
            d1, lr7, d7 = _grid(ends, lim, lr1)
            c = leg_mod._candidates(ends, lim, lr1, d1, lr7, d7)  # noqa: SLF001
            bound = leg_mod._length_bound(ends, lim, lr1, d1, lr7, d7)  # noqa: SLF001
            adm = c["admissible"]
            assert np.all(c["length"][adm] >= bound[adm] - 1e-6)
            assert np.all(np.diff(bound, axis=1) >= -1e-9)  # grows with dpsi1


def test_pruned_search_finds_what_the_whole_grid_finds(sample_legs):
    exact = closest = 0
    for ends, lim, dref in sample_legs:
        for lr1 in (1.0, -1.0):
            fast = leg_mod._search(ends, lim, lr1, dref)  # noqa: SLF001
            full = leg_mod._search(ends, lim, lr1, dref, prune=False)  # noqa: SLF001
            assert (fast.exact is None) == (full.exact is None)
            if full.exact is not None:
                exact += 1
                assert fast.exact.detail == pytest.approx(full.exact.detail, rel=0, abs=1e-9)
                kinds = [[p.kind for p in s.exact.primitives] for s in (fast, full)]
                assert kinds[0] == kinds[1]
            else:
                closest += 1
                assert fast.best == pytest.approx(full.best, rel=0, abs=1e-9)
                assert fast.best_length == pytest.approx(full.best_length, rel=0, abs=1e-9)
    assert exact > 5 and closest > 5  # both kinds of outcome were compared


def test_track_is_the_position_and_heading_of_the_reference():
    """Trajectory.track (what the MPC reads every step) equals reference()'s position and, as a
    direction, its heading, inside the plan and beyond its ends."""
    from fleet.scenario import load_scenario, resolve_scenario_path
    from fleet.scenario.planning import plan_aircraft

    traj = plan_aircraft(load_scenario(resolve_scenario_path("table41c")).aircraft[0])
    t = np.linspace(traj.t_start - 100, traj.t_end + 100, 997)
    pos, psi = traj.track(t)
    ref = traj.reference(t)
    np.testing.assert_array_equal(pos, ref["position"])
    np.testing.assert_allclose(np.cos(psi), np.cos(ref["psi"]), atol=1e-12)
    np.testing.assert_allclose(np.sin(psi), np.sin(ref["psi"]), atol=1e-12)
