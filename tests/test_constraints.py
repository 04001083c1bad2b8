"""Convexified limits of Sec. 3.3: at i = 0 every row implies the original limit (2.4)-(2.10)."""

import numpy as np
import pytest

from agents import linearization as fl
from agents.constraints import (
    ball_cuts,
    horizon_rows,
    predicted_velocities,
    turned_about_vertical,
    velocity_map,
)
from agents.limits import Limits
from agents.models import linear_state
from agents.params import preset

M, TS = 20, 2.0


def states(p, rng, n):
    s = np.zeros((n, 7))
    s[:, 2] = rng.uniform(500, 11000, n)
    s[:, 3] = rng.uniform(p.v_min_ms + 5, p.v_max_ms - 5, n)
    s[:, 4] = rng.uniform(0, 2 * np.pi, n)
    s[:, 5] = rng.uniform(p.gamma_min_rad * 0.9, p.gamma_max_rad * 0.9, n)
    s[:, 6] = rng.uniform(1.2e5, 1.6e5, n)
    return s


@pytest.mark.parametrize("name", ["thesis-sim1", "thesis-sim2"])
def test_first_step_rows_guarantee_the_original_limits(name):
    """Any u_0 satisfying the rows gives inputs within (2.5)-(2.10) at the current state."""
    p = preset(name)
    rng = np.random.default_rng(4)
    checked = 0
    for st in states(p, rng, 40):
        rows = horizon_rows(st, p, M, TS)
        psi, gam = st[4], st[5]
        d = np.array([np.cos(gam) * np.cos(psi), np.cos(gam) * np.sin(psi), np.sin(gam)])
        lat = np.array([-np.sin(psi), np.cos(psi), 0.0])
        up = np.cross(d, lat)
        # sample beyond every limit in the local frame, so that each row actually cuts
        n = 6000
        tau = rng.uniform(-1.3, 1.3, n) * p.a_l_ms2
        a_lat = rng.uniform(-1.4, 1.4, n) * 9.81 * np.tan(p.phi_max_rad)
        u3 = rng.uniform(-1.3, 1.3, n) * p.a_z_ms2
        c = (u3 - tau * d[2]) / up[2]
        cand = np.zeros((n, 3 * M))
        cand[:, :3] = tau[:, None] * d + a_lat[:, None] * lat + c[:, None] * up
        ok = np.all(cand @ rows.G.T <= rows.h + 1e-9, axis=1)
        assert 0 < ok.sum() < n  # the rows cut the sampled box
        u0 = cand[ok, :3]
        inv = fl.inverse(np.repeat(st[None], len(u0), axis=0), u0, p)
        assert inv.valid.all()
        rep = Limits(p, rtol=1e-9).report(np.repeat(st[None], len(u0), axis=0), inv.inputs)
        bad = [c for c in rep if not c.satisfied and c.name not in ("tas_min", "tas_max")]
        assert not bad, bad
        # the bank rows bind: accepted samples reach close to phi_max
        bank = max(abs(inv.inputs[:, 1]))
        assert bank > 0.9 * p.phi_max_rad
        checked += len(u0)
    assert checked > 2000


def test_rows_are_exact_at_their_bound_for_i0():
    """(3.38) and (3.33) are the original limits at i = 0: u on the bound is accepted."""
    p = preset("thesis-sim2")
    st = np.array([0.0, 0.0, 6000.0, 230.0, 0.4, 0.01, 150e3])
    rows = horizon_rows(st, p, M, TS)
    d = np.array([np.cos(0.01) * np.cos(0.4), np.cos(0.01) * np.sin(0.4), np.sin(0.01)])
    u = np.zeros(3 * M)
    u[:3] = p.a_l_ms2 * d
    lon = np.array([n == "3.38" for n in rows.names])
    assert np.max(rows.violation(u)[lon]) == pytest.approx(0.0, abs=1e-12)
    u[:3] *= 1.001
    assert np.max(rows.violation(u)[lon]) > 0


def test_vmin_and_path_angle_rows_on_predicted_velocities():
    p = preset("thesis-sim2")
    st = np.array([0.0, 0.0, 6000.0, p.v_min_ms + 1.0, 0.0, 0.0, 150e3])
    rows = horizon_rows(st, p, M, TS)
    u = np.zeros(3 * M)
    u[0] = -0.6  # decelerate 1.2 m/s in the first step: below Vmin at i = 1
    names = np.array(rows.names)
    assert np.max(rows.violation(u)[names == "3.36"]) > 0
    u[0] = 0.0
    u[2] = 1.4  # climb: x6 after 3 steps = 8.4 m/s < V sin(5 deg) = 15.8: allowed
    u[5] = 1.4
    u[8] = 1.4
    assert np.max(rows.violation(u)[names == "3.44"]) <= 0
    u[11] = u[14] = u[17] = 1.4  # 6 steps: 16.8 m/s > V^{wc-} sin(5 deg)
    assert np.max(rows.violation(u)[names == "3.44"]) > 0


def test_ball_cuts_are_tangent_and_only_where_violated():
    p = preset("thesis-sim2")
    st = np.array([0.0, 0.0, 6000.0, p.v_max_ms - 1.0, 0.3, 0.0, 150e3])
    u = np.zeros(3 * M)
    v = predicted_velocities(st, u, TS)
    assert np.allclose(np.linalg.norm(v, axis=1), p.v_max_ms - 1.0)
    assert ball_cuts(st, u, TS, p.v_max_ms).G.shape[0] == 0
    d = np.array([np.cos(0.3), np.sin(0.3), 0.0])
    u[:3] = 0.5 * d  # +1 m/s at i = 1: just on the ball, then beyond for i >= 2 if repeated
    u[3:6] = 0.5 * d
    cuts = ball_cuts(st, u, TS, p.v_max_ms)
    assert cuts.G.shape[0] == M - 1  # from i = 2 on
    assert np.all(cuts.violation(u) > 0)
    np.testing.assert_allclose(velocity_map(2, 1.0)[3:, :3], np.eye(3))


def test_ball_cuts_hold_the_applied_step_tighter_than_the_predicted_ones():
    """rtol_rest loosens steps 2..M only. Every step 5e-7 over Vmax: step 1 (applied) is cut
    at rtol 1e-9, steps 2..M are not at rtol_rest 1e-6, and are at rtol_rest 1e-7."""
    p = preset("thesis-sim2")
    vmax = p.v_max_ms
    st = np.array([0.0, 0.0, 6000.0, vmax, 0.3, 0.0, 150e3])
    d = np.array([np.cos(0.3), np.sin(0.3), 0.0])
    u = np.zeros(3 * M)
    u[:3] = vmax * 5e-7 / TS * d  # v_1 = v_k + Ts u_0, then u = 0 keeps it
    v = predicted_velocities(st, u, TS)
    over = np.linalg.norm(v, axis=1) / vmax - 1
    np.testing.assert_allclose(over, 5e-7, rtol=1e-3)  # every step 5e-7 over
    assert ball_cuts(st, u, TS, vmax, rtol=1e-9, rtol_rest=1e-6).G.shape[0] == 1  # step 1
    assert ball_cuts(st, u, TS, vmax, rtol=1e-6, rtol_rest=1e-6).G.shape[0] == 0
    assert ball_cuts(st, u, TS, vmax, rtol=1e-9, rtol_rest=1e-7).G.shape[0] == M


def test_unknown_rule_names_are_rejected():
    p = preset("thesis-sim2")
    st = np.array([0.0, 0.0, 6000.0, 230.0, 0.0, 0.0, 150e3])
    with pytest.raises(ValueError, match="path_angle"):
        horizon_rows(st, p, M, TS, path_angle="3.99")


def test_alpha_range_on_six_points_equals_the_27_point_inverse():
    """alpha_range solves (3.27) at the 6 points that can hold its extremes (alpha grows with
    (3.26) for each tau); the general bracketed inverse on all 27 points gives the same range."""
    from agents.constraints import _alpha_range_bracketed, alpha_range

    p = preset("thesis-sim2")
    rng = np.random.default_rng(1)
    for st in states(p, rng, 300):
        np.testing.assert_allclose(alpha_range(st, p), _alpha_range_bracketed(st, p), atol=1e-15)


def test_thrust_bounds_are_the_exact_extremes_over_the_alpha_range():
    """(3.54)'s bounds: the minimum of Tmax cos(alpha) - D at an end of the range, the maximum
    of Tmin cos(alpha) - D at its stationary point; checked against 20001 samples."""
    from agents.constraints import alpha_range, thrust_bounds_354
    from agents.models import complex_drag_lift

    p = preset("thesis-sim2")
    rng = np.random.default_rng(0)
    for st in states(p, rng, 200):
        lo, hi = alpha_range(st, p)
        t_min, t_max = thrust_bounds_354(st[2], st[3], lo, hi, p)
        al = np.linspace(lo, hi, 20001)
        drag, _ = complex_drag_lift(st[2], st[3], al, p)
        s_min = np.max(p.thrust_min_n * np.cos(al) - drag)
        s_max = np.min(p.thrust_max_n * np.cos(al) - drag)
        assert s_min - 1e-6 <= t_min <= s_min + 1e-3  # exact max >= sampled, barely
        assert s_max - 1e-6 <= t_max <= s_max + 1e-6


def test_a_fanned_cut_is_a_tangent_plane_of_the_same_ball():
    """ball_cuts' fan: each cut step thrice, the normals turned +-angle about the vertical
    (unit, same vertical part, the horizontal parts that angle apart); every row is tangent
    to the inset ball: its right-hand side puts the ball's point along its normal on it."""
    rng = np.random.default_rng(4)
    n = rng.normal(size=(6, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    t = turned_about_vertical(n, 0.04)
    assert np.allclose(np.linalg.norm(t, axis=1), 1.0) and np.array_equal(t[:, 2], n[:, 2])
    cos = np.einsum("ka,ka->k", n[:, :2], t[:, :2]) / np.hypot(n[:, 0], n[:, 1]) ** 2
    assert np.allclose(cos, np.cos(0.04))
    p = preset("thesis-sim2")
    state = np.array([0.0, 0.0, 9000.0, p.v_max_ms - 1.0, 0.3, 0.0, 60000.0])
    u = np.tile([0.5, 0.2, 0.0], M)  # speeds up through Vmax
    plain = ball_cuts(state, u, TS, p.v_max_ms, inset=1e-4)
    fan = ball_cuts(state, u, TS, p.v_max_ms, inset=1e-4, fan=0.04)
    k = len(plain.h)
    assert k > 0 and len(fan.h) == 3 * k and np.array_equal(fan.G[:k], plain.G[:k])
    v_k = linear_state(state)[3:6]
    for g, h in zip(fan.G, fan.h, strict=True):  # n . (v_k + Ts sum_j<=i u_j) <= r
        nrm = g[0:3] / TS
        assert np.isclose(np.linalg.norm(nrm), 1.0)
        assert np.isclose(h, (1 - 1e-4) * p.v_max_ms - nrm @ v_k, rtol=0.0, atol=1e-9)
