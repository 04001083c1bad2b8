"""BlueSky's Modified Voltage Potential resolution (agents/mvp.py): designed encounters whose
resolved straight-line motion is checked by its closest point of approach, one case worked by
hand from BlueSky's formulas, the envelope caps, the switches and the vectorized fleet form."""

from __future__ import annotations

import math

import numpy as np
import pytest

from agents.mvp import (
    HEAD_ON_M,
    MVPSettings,
    asas_altitude,
    detect,
    mvp_dv,
    mvp_fleet,
    mvp_velocity,
    own_share,
    still_active,
)

S = MVPSettings()  # BlueSky's defaults: 5 NM, 1000 ft, 300 s, margins 1.05, horizontal
BOTH = MVPSettings(mode="both")
H = S.h_m  # 9260 m
R = S.h_m * S.resofach  # 9723 m, the resolution zone
ALT = 10_000.0
WIDE = (100.0, 400.0, 20.0)  # v_min, v_max, vs_max that never bind in these encounters


def future_cpa(dp: np.ndarray, dv: np.ndarray) -> tuple[float, float]:
    """Time and horizontal distance of the closest approach at t >= 0 of the relative motion
    dp + dv t (the intruder relative to the own aircraft)."""
    vv = float(dv[0] ** 2 + dv[1] ** 2)
    t = max(-(dp[0] * dv[0] + dp[1] * dv[1]) / vv, 0.0) if vv > 0 else 0.0
    return t, float(math.hypot(dp[0] + dv[0] * t, dp[1] + dv[1] * t))


def resolve_pair(p1, v1, p2, v2, s=S, limits=WIDE):
    """Both aircraft of a pair resolve (each its own record, as BlueSky)."""
    n1, d1 = mvp_velocity(p1, v1, [p2], [v2], s, *limits)
    n2, d2 = mvp_velocity(p2, v2, [p1], [v1], s, *limits)
    return n1, n2, d1[0], d2[0]


def converging(track_deg, t_arrive, speed, alt=ALT):
    """Aircraft flying straight at the origin, each reaching it at its t_arrive [s]."""
    a = np.radians(np.asarray(track_deg, float))
    u = np.column_stack([np.sin(a), np.cos(a)])
    d = (np.asarray(speed, float) * np.asarray(t_arrive, float))[:, None]
    n = len(a)
    p = np.column_stack([-u * d, np.full(n, alt)])
    v = np.column_stack([u * np.asarray(speed, float)[:, None], np.zeros(n)])
    return p, v


def test_hand_worked_crossing_matches_bluesky_formulas():
    """90-degree crossing, level at 10 km. Own at the origin, north-bound at 200 m/s; the
    intruder at (24000, 20000) m, west-bound at 200 m/s.

    Detection (StateBased): drel = (24000, 20000), vrel = (-200, -200), |vrel|^2 = 80000;
    t_cpa = -(drel . vrel)/|vrel|^2 = (4.8e6 + 4.0e6)/8e4 = 110 s;
    d_cpa = drel + vrel t_cpa = (2000, -2000), |d_cpa| = 2828.427 m < h = 9260 m;
    t_in = t_cpa - sqrt(9260^2 - 8e6)/sqrt(8e4) = 110 - 8817.460/282.843 = 78.8256 s < 300 s.

    MVP: R = 9260 x 1.05 = 9723 m; |drel| = 31240.999 m > R, so the erratum applies:
    asin(9723/31240.999) = asin(0.311226) = 0.316482, asin(2828.427/31240.999) = 0.090660,
    erratum = cos(0.316482 - 0.090660) = cos(0.225823) = 0.974610;
    push = R/erratum - |d_cpa| = 9976.296 - 2828.427 = 7147.868 m;
    dv_mvp_h = push d_cpa / (t_cpa |d_cpa|) = 64.98062 (0.707107, -0.707107)
             = (45.94824, -45.94824).
    Vertical: vrel_z = 0 so tsolV = tLOS = 78.8256 s and iV = 304.8 x 1.05 - 0 = 320.04 m,
    dv_mvp_z = 320.04/78.8256 = 4.060102 m/s.
    Own share: -dv_mvp_h and -dv_mvp_z/2 = (-45.94824, 45.94824, -2.030051); in the horizontal mode
    vz stays 0, so the new velocity is (-45.94824, 245.94824, 0), ground speed 250.204 m/s.
    The erratum makes the own aircraft's resolution alone exactly tangent: against the
    unresolved intruder the new CPA is 9723 m."""
    p1, v1 = np.array([0.0, 0.0, ALT]), np.array([0.0, 200.0, 0.0])
    p2, v2 = np.array([24000.0, 20000.0, ALT]), np.array([-200.0, 0.0, 0.0])
    c = detect(p1, v1, [p2], [v2], S)
    assert c.in_conflict[0]
    assert c.t_cpa[0] == pytest.approx(110.0)
    assert c.d_cpa[0] == pytest.approx(2828.427, abs=1e-3)
    assert c.t_los[0] == pytest.approx(78.8256, abs=1e-4)
    dv_mvp, t_sol = mvp_dv(p2 - p1, v2 - v1, c.t_cpa, c.t_los, S)
    np.testing.assert_allclose(dv_mvp[0], [45.94824, -45.94824, 4.060102], rtol=1e-6)
    assert t_sol[0] == pytest.approx(78.8256, abs=1e-4)
    new_v, dv = mvp_velocity(p1, v1, [p2], [v2], S, *WIDE)
    np.testing.assert_allclose(dv[0], [-45.94824, 45.94824, -2.030051], rtol=1e-6)
    np.testing.assert_allclose(new_v, [-45.94824, 245.94824, 0.0], rtol=1e-6, atol=1e-12)
    assert math.hypot(new_v[0], new_v[1]) == pytest.approx(250.204, abs=1e-3)
    assert future_cpa(p2 - p1, v2 - new_v)[1] == pytest.approx(R, rel=1e-9)


def test_head_on_both_turn_left_and_clear():
    """Exactly opposite at the same level (d_cpa = 0): BlueSky's head-on rule takes the CPA
    direction as drel turned by -90 degrees, so each aircraft turns to its own left; the pair
    passes on opposite sides and its new CPA clears R. Each alone would reach R less about the
    10 m the head-on rule takes as d_cpa (9713.2 m here), exactly R when d_cpa > 10 m."""
    p1, v1 = np.array([0.0, 0.0, ALT]), np.array([0.0, 230.0, 0.0])
    p2, v2 = np.array([0.0, 50_000.0, ALT]), np.array([0.0, -230.0, 0.0])
    n1, n2, d1, d2 = resolve_pair(p1, v1, p2, v2)
    assert n1[0] < -50.0 and n2[0] > 50.0  # north-bound turns west, south-bound turns east
    np.testing.assert_allclose(d1[:2], -d2[:2])  # vertically a common change (level pair)
    assert future_cpa(p2 - p1, v2 - n1)[1] == pytest.approx(R, abs=HEAD_ON_M)  # own alone
    assert future_cpa(p2 - p1, n2 - n1)[1] >= R - 1e-6


@pytest.mark.parametrize(
    ("track2", "offset"),
    [(270.0, (0.0, 0.0)), (270.0, (0.0, 3000.0)), (45.0, (0.0, 0.0)), (45.0, (2000.0, -1500.0))],
)
def test_crossings_clear(track2, offset):
    """90 and 45 degree crossings (own north-bound, both reaching the crossing point at
    200 s at 210 m/s, the intruder shifted by offset): the resolved pair clears R; the own
    aircraft's resolution alone reaches R (less ~10 m for the unshifted, head-on-rule cases)."""
    p, v = converging([0.0, track2], [200.0, 200.0], [210.0, 210.0])
    p[1, :2] += offset
    c = detect(p[0], v[0], [p[1]], [v[1]], S)
    assert c.in_conflict[0]
    n1, n2, d1, d2 = resolve_pair(p[0], v[0], p[1], v[1])
    np.testing.assert_allclose(d1[:2], -d2[:2], atol=1e-12)
    assert future_cpa(p[1] - p[0], n2 - n1)[1] >= R - 1e-6
    alone = future_cpa(p[1] - p[0], v[1] - n1)[1]
    if offset == (0.0, 0.0):
        assert R - HEAD_ON_M <= alone < R
    else:
        assert alone == pytest.approx(R, rel=1e-9)


def test_overtaking_clears():
    """Same track, the faster one 20 km behind (240 vs 200 m/s): t_cpa = 500 s is beyond the
    look-ahead but the zone is entered at 500 - 9260/40 = 268.5 s, so it is a conflict; d_cpa = 0
    makes it head-on for MVP, both step aside (to their left) and clear R."""
    p1, v1 = np.array([0.0, 0.0, ALT]), np.array([0.0, 240.0, 0.0])
    p2, v2 = np.array([0.0, 20_000.0, ALT]), np.array([0.0, 200.0, 0.0])
    c = detect(p1, v1, [p2], [v2], S)
    assert c.in_conflict[0] and c.t_los[0] == pytest.approx(268.5)
    n1, n2, _, _ = resolve_pair(p1, v1, p2, v2)
    assert n1[0] < 0.0 and n2[0] > 0.0
    assert future_cpa(p2 - p1, n2 - n1)[1] >= R - 1e-6


def test_cooperative_shares_are_opposite_halves():
    """Each aircraft's change is half of the pair's relative-velocity change and opposite to its
    partner's; horizontally that total is twice dv_mvp (each aircraft does the whole horizontal
    manoeuvre), vertically it is dv_mvp (each takes half)."""
    p = np.array([[0.0, 0.0, ALT], [24000.0, 20000.0, ALT - 200.0]])
    v = np.array([[0.0, 200.0, 0.0], [-200.0, 0.0, 2.0]])
    r = mvp_fleet(p, v, BOTH, *WIDE)
    assert r.in_conflict.all()
    np.testing.assert_allclose(r.dv[0], -r.dv[1], atol=1e-12)
    total = r.dv[1] - r.dv[0]
    np.testing.assert_allclose(r.dv[1], total / 2)
    c = detect(p[0], v[0], [p[1]], [v[1]], BOTH)
    dv_mvp, _ = mvp_dv(p[1:] - p[0], v[1:] - v[0], c.t_cpa, c.t_los, BOTH)
    np.testing.assert_allclose(total[:2], 2 * dv_mvp[0, :2])
    assert total[2] == pytest.approx(dv_mvp[0, 2])
    assert future_cpa(p[1] - p[0], r.new_v[1] - r.new_v[0])[1] >= R


def test_not_cooperative_takes_full_vertical():
    """cooperative=False (deviation 3): the own aircraft takes the whole vertical part."""
    p = np.array([[0.0, 0.0, ALT], [0.0, 40_000.0, ALT - 1000.0]])
    v = np.array([[0.0, 200.0, 0.0], [0.0, -200.0, 10.0]])
    half = mvp_velocity(p[0], v[0], p[1:], v[1:], MVPSettings(mode="vertical"), *WIDE)[1]
    full = mvp_velocity(
        p[0], v[0], p[1:], v[1:], MVPSettings(mode="vertical", cooperative=False), *WIDE
    )[1]
    assert full[0, 2] == pytest.approx(2 * half[0, 2])
    np.testing.assert_allclose(full[0, :2], half[0, :2])


def test_vertical_climb_through_level():
    """Mode "vertical". Own level at 10 km, north-bound 200 m/s; the intruder 40 km ahead,
    south-bound 200 m/s, 1000 m below, climbing 10 m/s: it crosses the own level at 100 s, the
    horizontal CPA (d_cpa = 0). tsolV = 1000/10 = 100 s, dv_mvp_z = -320.04/100 = -3.2004 m/s,
    each takes half: own climbs at 1.6002 m/s, the intruder at 8.3998 m/s; at the horizontal
    CPA dz = (9000 + 839.98) - (10000 + 160.02) = -320.04 m, |dz| >= v. The tracks are kept.
    BlueSky's altitude targets alt + vz tsolV (10160.02 m and 9839.98 m) then level both off
    with that separation."""
    s = MVPSettings(mode="vertical")
    p = np.array([[0.0, 0.0, ALT], [0.0, 40_000.0, ALT - 1000.0]])
    v = np.array([[0.0, 200.0, 0.0], [0.0, -200.0, 10.0]])
    r = mvp_fleet(p, v, s, *WIDE)
    np.testing.assert_allclose(r.new_v[:, :2], v[:, :2], atol=1e-9)
    np.testing.assert_allclose(r.new_v[:, 2], [1.6002, 8.3998], rtol=1e-9)
    np.testing.assert_allclose(r.t_solve_v, [100.0, 100.0])
    t_h, d_h = future_cpa(p[1] - p[0], r.new_v[1] - r.new_v[0])
    assert t_h == pytest.approx(100.0) and d_h < H
    dz = (p[1, 2] - p[0, 2]) + (r.new_v[1, 2] - r.new_v[0, 2]) * t_h
    assert abs(dz) == pytest.approx(320.04) and abs(dz) >= s.v_m
    alt = asas_altitude(
        p[:, 2], r.new_v[:, 2], r.t_solve_v, [ALT, ALT + 1000.0], [0.0, 10.0], r.dv[:, 2], s
    )
    np.testing.assert_allclose(alt, [10160.02, 9839.98])
    # the horizontal modes keep the autopilot's selected altitude
    keep = asas_altitude(p[:, 2], v[:, 2], r.t_solve_v, [ALT, 11000.0], [0.0, 10.0], r.dv[:, 2], S)
    np.testing.assert_allclose(keep, [ALT, 11000.0])


def test_level_pair_vertical_mode_is_a_common_change():
    """BlueSky's quirk, kept: for vrel_z == 0 the vertical part iV/tLOS has the same sign for
    both records, so both aircraft change vz alike and the relative motion is unchanged."""
    p = np.array([[0.0, 0.0, ALT], [24000.0, 20000.0, ALT + 100.0]])
    v = np.array([[0.0, 200.0, 0.0], [-200.0, 0.0, 0.0]])
    r = mvp_fleet(p, v, MVPSettings(mode="vertical"), *WIDE)
    assert r.new_v[0, 2] == pytest.approx(r.new_v[1, 2]) and r.new_v[0, 2] < 0.0


def test_three_converging_symmetric_clears_all():
    """Three aircraft 120 degrees apart, reaching one point together (every pair head-on for
    MVP, d_cpa = 0): each aircraft sums two shares, and flown straight every pair clears R."""
    p, v = converging([90.0, 210.0, 330.0], [200.0] * 3, [220.0] * 3)
    r = mvp_fleet(p, v, S, *WIDE)
    assert len(r.pairs) == 6
    for i, j in [(0, 1), (0, 2), (1, 2)]:
        assert future_cpa(p[j] - p[i], v[j] - v[i])[1] < 1.0
        assert future_cpa(p[j] - p[i], r.new_v[j] - r.new_v[i])[1] >= R
    gs = np.hypot(r.new_v[:, 0], r.new_v[:, 1])
    np.testing.assert_allclose(gs, gs[0])  # the symmetry is kept


def _closed_loop(p, v, s, steps=600, dt=1.0):
    """BlueSky's cycle in its simplest form: every dt the detection runs, aircraft in conflict
    take the MVP velocity, the others keep theirs; returns the least horizontal separation."""
    i, j = np.triu_indices(len(p), k=1)
    worst = np.inf
    for _ in range(steps):
        r = mvp_fleet(p, v, s, *WIDE)
        v = np.where(r.in_conflict[:, None], r.new_v, v)
        p = p + v * dt
        worst = min(worst, float(np.hypot(*(p[j] - p[i])[:, :2].T).min()))
    return worst


def test_three_converging_one_shot_is_not_a_guarantee():
    """Three aircraft converging on one point at different times (tracks 171, 208, 190 deg,
    arriving at 211, 224, 168 s at 192, 245, 229 m/s). Pairs (0, 1) and (0, 2) are in conflict.
    The summed MVP is no pairwise guarantee: one shot clears (0, 1) but leaves (0, 2) in
    conflict (7.6 km < h: the urgent (0, 2) share, ~1/t_cpa, and the (0, 1) share add up to a
    worse geometry for it). What BlueSky relies on is re-detection every asas_dt (1 s):
    in closed loop the fleet never comes closer than h."""
    p, v = converging([171.0, 208.0, 190.0], [211.0, 224.0, 168.0], [192.0, 245.0, 229.0])
    r = mvp_fleet(p, v, S, *WIDE)
    assert sorted(map(tuple, r.pairs.tolist())) == [(0, 1), (0, 2), (1, 0), (2, 0)]
    assert future_cpa(p[1] - p[0], r.new_v[1] - r.new_v[0])[1] >= R
    assert future_cpa(p[2] - p[0], r.new_v[2] - r.new_v[0])[1] < H
    assert _closed_loop(p, v, S) >= H


def test_caps_bound_speed_and_vertical_speed():
    """The resolved ground speed is clipped to [v_min, v_max] keeping the new track, vz to
    [-vs_max, vs_max]."""
    p = np.array([[0.0, 0.0, ALT], [24000.0, 20000.0, ALT]])
    v = np.array([[0.0, 200.0, 0.0], [-200.0, 0.0, 0.0]])
    free = mvp_fleet(p, v, S, *WIDE).new_v
    gs_free = np.hypot(free[:, 0], free[:, 1])
    assert gs_free[0] > 245.0 and gs_free[1] < 165.0  # 250.2 and 160.8 m/s
    capped = mvp_fleet(p, v, S, 170.0, 240.0, 20.0).new_v
    gs = np.hypot(capped[:, 0], capped[:, 1])
    np.testing.assert_allclose(gs, [240.0, 170.0])
    np.testing.assert_allclose(
        np.arctan2(capped[:, 0], capped[:, 1]), np.arctan2(free[:, 0], free[:, 1])
    )
    # vertical: the climber of test_vertical_climb_through_level, vs_max 5 m/s
    pv = np.array([[0.0, 0.0, ALT], [0.0, 40_000.0, ALT - 1000.0]])
    vv = np.array([[0.0, 200.0, 0.0], [0.0, -200.0, 10.0]])
    r = mvp_fleet(pv, vv, MVPSettings(mode="both"), 100.0, 400.0, 5.0)
    assert np.all(np.abs(r.new_v[:, 2]) <= 5.0)
    assert r.new_v[1, 2] == pytest.approx(5.0)
    gs = np.hypot(r.new_v[:, 0], r.new_v[:, 1])
    assert np.all((gs >= 100.0) & (gs <= 400.0))
    # per-aircraft limits and an asymmetric vertical envelope
    r = mvp_fleet(pv, vv, MVPSettings(mode="vertical"), 100.0, 400.0, [5.0, 9.0], [-1.0, -9.0])
    np.testing.assert_allclose(r.new_v[:, 2], [1.6002, 8.3998])


@pytest.mark.parametrize(
    ("v1", "p2", "v2"),
    [
        # 90-degree crossing with d_cpa = 9500 m: outside h (9260), inside R (9723)
        (
            (0.0, 200.0, 0.0),
            (20000.0 + 9500 / math.sqrt(2), 20000.0 - 9500 / math.sqrt(2), ALT),
            (-200.0, 0.0, 0.0),
        ),
        # head-on 200 km apart: zone entered at (200000 - 9260)/460 = 414.7 s > 300 s
        ((0.0, 230.0, 0.0), (0.0, 200_000.0, ALT), (0.0, -230.0, 0.0)),
        # head-on 2000 ft above, both level
        ((0.0, 230.0, 0.0), (0.0, 50_000.0, ALT + 609.6), (0.0, -230.0, 0.0)),
    ],
)
def test_no_conflict_no_change(v1, p2, v2):
    """A pair that BlueSky's detection does not flag gets dv = 0 and keeps its velocity."""
    p1, v1 = np.array([0.0, 0.0, ALT]), np.array(v1)
    assert not detect(p1, v1, [p2], [v2], BOTH).in_conflict[0]
    new_v, dv = mvp_velocity(p1, v1, [p2], [v2], BOTH, *WIDE)
    np.testing.assert_array_equal(dv, 0.0)
    np.testing.assert_allclose(new_v, v1, atol=1e-12)


def test_resolution_directions():
    """RMETHH SPD keeps the track (speed = |v_new|_h), HDG keeps the ground speed, the
    horizontal modes keep vz, "vertical" keeps the horizontal velocity."""
    p1, v1 = np.array([0.0, 0.0, ALT]), np.array([0.0, 200.0, 0.0])
    p2, v2 = np.array([24000.0, 20000.0, ALT + 100.0]), np.array([-200.0, 0.0, -1.0])
    out = {
        m: mvp_velocity(p1, v1, [p2], [v2], MVPSettings(mode=m), *WIDE)[0]
        for m in ("horizontal", "speed", "heading", "vertical", "both")
    }
    hor = out["horizontal"]
    gs_new = math.hypot(hor[0], hor[1])
    np.testing.assert_allclose(out["speed"], [0.0, gs_new, 0.0], atol=1e-12)
    np.testing.assert_allclose(out["heading"][:2], np.asarray(hor[:2]) * 200.0 / gs_new, rtol=1e-12)
    assert out["heading"][2] == 0.0 and hor[2] == 0.0
    np.testing.assert_allclose(out["vertical"][:2], v1[:2], atol=1e-12)
    assert out["vertical"][2] != 0.0
    np.testing.assert_allclose(out["both"][:2], hor[:2])
    assert out["both"][2] == out["vertical"][2]


def test_priority_rules():
    """PRIORULES: FF2 the climbing aircraft solves (cruising one does nothing); FF3 the
    cruising one solves horizontally; LAY1 like FF2 without the vertical part; FF1 = none."""
    dv_mvp = np.array([[10.0, -4.0, 2.0]])
    cruise, climb = np.array([0.0]), np.array([5.0])
    base = own_share(dv_mvp, cruise, climb, S)
    np.testing.assert_allclose(base, [[-10.0, 4.0, -1.0]])
    np.testing.assert_allclose(own_share(dv_mvp, cruise, climb, MVPSettings(priority="FF1")), base)
    ff2 = MVPSettings(priority="FF2")
    np.testing.assert_array_equal(own_share(dv_mvp, cruise, climb, ff2), 0.0)
    np.testing.assert_allclose(own_share(dv_mvp, climb, cruise, ff2), base)
    ff3 = MVPSettings(priority="FF3")
    np.testing.assert_allclose(own_share(dv_mvp, cruise, climb, ff3), [[-10.0, 4.0, 0.0]])
    np.testing.assert_array_equal(own_share(dv_mvp, climb, cruise, ff3), 0.0)
    np.testing.assert_allclose(own_share(dv_mvp, climb, climb, ff3), base)
    lay1, lay2 = MVPSettings(priority="LAY1"), MVPSettings(priority="LAY2")
    np.testing.assert_array_equal(own_share(dv_mvp, cruise, climb, lay1), 0.0)
    np.testing.assert_allclose(own_share(dv_mvp, climb, cruise, lay1), [[-10.0, 4.0, 0.0]])
    np.testing.assert_allclose(own_share(dv_mvp, cruise, climb, lay2), [[-10.0, 4.0, 0.0]])
    np.testing.assert_array_equal(own_share(dv_mvp, climb, cruise, lay2), 0.0)


def test_fleet_matches_single_and_takes_given_pairs():
    """mvp_fleet = mvp_velocity for every aircraft; given the unordered pairs with their t_cpa
    and t_los (as a state-based detection returns them) it gives the same answer."""
    p, v = converging([0.0, 90.0, 200.0, 45.0], [250.0, 250.0, 150.0, 400.0], [220.0] * 4)
    p[:, 2] += [0.0, 150.0, -120.0, 0.0]
    v[:, 2] = [0.0, -1.0, 1.5, 0.0]
    r = mvp_fleet(p, v, BOTH, *WIDE)
    for k in range(len(p)):
        others = [m for m in range(len(p)) if m != k]
        nv, dv = mvp_velocity(p[k], v[k], p[others], v[others], BOTH, *WIDE)
        np.testing.assert_allclose(r.new_v[k], nv, atol=1e-12)
        np.testing.assert_allclose(r.dv[k], dv.sum(axis=0), atol=1e-12)
    i, j = np.triu_indices(len(p), k=1)
    hit = []
    for a, b in zip(i, j, strict=True):
        cab = detect(p[a], v[a], [p[b]], [v[b]], BOTH)
        if cab.in_conflict[0]:
            hit.append((a, b, cab.t_cpa[0], cab.t_los[0]))
    pairs = np.array([(a, b) for a, b, _, _ in hit])
    given = mvp_fleet(
        p,
        v,
        BOTH,
        *WIDE,
        pairs=pairs,
        t_cpa=[h[2] for h in hit],
        t_los=[h[3] for h in hit],
    )
    np.testing.assert_allclose(given.new_v, r.new_v, atol=1e-12)
    np.testing.assert_array_equal(given.in_conflict, r.in_conflict)


def test_still_active():
    """resumenav: keep resolving before the CPA, in horizontal LoS, or while bouncing."""
    own_p, own_v = np.zeros(3), np.array([0.0, 200.0, 0.0])
    ahead = ([0.0, 30_000.0, 0.0], [0.0, -200.0, 0.0])  # closing: before CPA
    behind = ([0.0, -30_000.0, 0.0], [0.0, -200.0, 0.0])  # passed, far
    inside = ([3000.0, -1000.0, 0.0], [0.0, -200.0, 0.0])  # passed, within h
    bounce = ([0.0, -9500.0, 0.0], [0.0, 190.0, 0.0])  # same track, past CPA, < R
    intr_p = np.array([ahead[0], behind[0], inside[0], bounce[0]])
    intr_v = np.array([ahead[1], behind[1], inside[1], bounce[1]])
    np.testing.assert_array_equal(
        still_active(own_p, own_v, intr_p, intr_v, S), [True, False, True, True]
    )


def test_guards_keep_results_finite():
    """Deviation 2: a pair at its CPA inside the zone (t_cpa = 0) and a climber exactly at the
    other's level (tsolV = 0) give finite, capped velocities (BlueSky: inf)."""
    p1, v1 = np.array([0.0, 0.0, ALT]), np.array([0.0, 200.0, 0.0])
    p2, v2 = np.array([2000.0, 0.0, ALT]), np.array([0.0, -200.0, 5.0])
    new_v, dv = mvp_velocity(p1, v1, [p2], [v2], BOTH, *WIDE)
    assert np.all(np.isfinite(new_v)) and np.all(np.isfinite(dv))
    assert math.hypot(new_v[0], new_v[1]) <= 400.0 and abs(new_v[2]) <= 20.0


def test_settings_validation():
    with pytest.raises(ValueError, match="mode"):
        MVPSettings(mode="sideways")
    with pytest.raises(ValueError, match="priority"):
        MVPSettings(priority="FF9")
    with pytest.raises(ValueError):
        MVPSettings(h_m=0.0)
