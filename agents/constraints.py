"""The convexified limits over the MPC horizon, Sec. 3.3: linear rows ``G u <= h`` on the stacked
inputs u = (u_0, ..., u_{M-1}) (3M,), plus the Vmax ball (3.34) checked on the predicted
velocities (enforced by tangent cuts, see :func:`ball_cuts`).

The predicted air-relative velocities are deterministic in u (wind only moves the position,
(3.32)): v_i = v_k + Ts sum_{j<i} u_j, i = 1..M.

Rows, with psi_k, gamma_k, V_k, z_k frozen at the current state as in the thesis:
(3.33) |u3| <= aZ; (3.38) |d_k . u| <= aL with d_k the unit velocity direction; (3.36)
d_k . v_i >= Vmin; (3.44) V^{wc-}_{k+1} sin(gamma_min) <= x6_i <= V^{wc-}_{k+1} sin(gamma_max)
((3.40) and (3.43) as options); bank (3.46) (simple) or (3.48) (complex); thrust (3.50)/(3.51)
(simple) or (3.54) with the alpha-range robustification (complex).

Departure: in our simple model K_D depends on the bank angle through the trimmed C_L
(Sec. 2.1), which u_0 sets. (3.50) is made robust to it the way (3.54) is to alpha: the upper
thrust bound uses K_D at phi_max and the lower one K_D at phi = 0, so at i = 0 the rows are
stricter than (2.6) for every admissible bank.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from agents.atmosphere import G0
from agents.linearization import inverse_complex
from agents.models import GAMMA, MASS, PSI, V, Z, complex_drag_lift, linear_state, simple_kd
from agents.params import AircraftParams

Array = NDArray[np.float64]

PATH_ANGLE_RULES = ("3.44", "3.40", "3.43")
THRUST_RULES_SIMPLE = ("3.50", "3.51")


@dataclass(frozen=True)
class Rows:
    """Linear inequalities G u <= h, each block named for the equation it implements."""

    G: Array
    h: Array
    names: tuple[str, ...]  # one per row

    def violation(self, u: Array) -> Array:
        return self.G @ u - self.h


def velocity_map(m: int, ts: float) -> Array:
    """S (3M, 3M) with v_{1..M} = 1 (x) v_k + S u: S[i, j] = Ts I3 for j < i+1."""
    low = np.tril(np.ones((m, m)))
    return ts * np.kron(low, np.eye(3))


def _frame(psi: float, gam: float) -> tuple[Array, Array]:
    """d_k (first row of Ry Rz, (3.36)) and the lateral horizontal unit vector."""
    d = np.array([np.cos(gam) * np.cos(psi), np.cos(gam) * np.sin(psi), np.sin(gam)])
    lat = np.array([-np.sin(psi), np.cos(psi), 0.0])
    return d, lat


def worst_case_speeds(v_k: float, m: int, ts: float, p: AircraftParams) -> tuple[Array, Array]:
    """(3.41)-(3.42): V^{wc-}_{k+i}, V^{wc+}_{k+i}, i = 0..M."""
    i = np.arange(m + 1)
    return np.maximum(v_k - i * ts * p.a_l_ms2, p.v_min_ms), np.minimum(
        v_k + i * ts * p.a_l_ms2, p.v_max_ms
    )


def alpha_range(state: Array, p: AircraftParams) -> tuple[float, float]:
    """[alpha_min(x_k), alpha_max(x_k)] of (3.54): alpha from (3.27) over the accelerations the
    other rows allow at i = 0 (|tau| <= aL, |u3| <= aZ, lateral acceleration up to the bank
    limit), evaluated on the corners, edges and centre of that box in the local frame, and
    widened by 2 % of its width."""
    psi, gam = state[PSI], state[GAMMA]
    d, lat = _frame(psi, gam)
    up = np.cross(d, lat)
    g_lat = G0 * np.cos(gam) * np.tan(p.phi_max_rad) * 1.2
    # the 27 points: u with d.u = tau, lat.u = a_l (horizontal lateral) and u_z = u3 exactly
    # (the 'up' coefficient c solves for the z component), tau, a_l, u3 in {-, 0, +}
    tau, a_l, u3 = (
        g.ravel()
        for g in np.meshgrid(
            [-p.a_l_ms2, 0.0, p.a_l_ms2],
            [-g_lat, 0.0, g_lat],
            [-p.a_z_ms2, 0.0, p.a_z_ms2],
            indexing="ij",
        )
    )
    c = (u3 - tau * d[2] - a_l * lat[2]) / up[2] if abs(up[2]) > 1e-12 else np.zeros_like(tau)
    u = tau[:, None] * d + a_l[:, None] * lat + c[:, None] * up
    st = np.broadcast_to(state, (len(u), state.shape[-1]))
    res = inverse_complex(st, u, p)
    a = res.inputs[:, 2][res.converged]
    lo, hi = float(a.min()), float(a.max())
    pad = 0.02 * (hi - lo)
    return lo - pad, hi + pad


def horizon_rows(
    state: Array,
    p: AircraftParams,
    m: int,
    ts: float,
    path_angle: str = "3.44",
    thrust_simple: str = "3.50",
) -> Rows:
    """All linear rows of Sec. 3.3 for one aircraft at its current state (7,)."""
    if path_angle not in PATH_ANGLE_RULES:
        raise ValueError(f"path_angle must be one of {PATH_ANGLE_RULES}")
    if thrust_simple not in THRUST_RULES_SIMPLE:
        raise ValueError(f"thrust_simple must be one of {THRUST_RULES_SIMPLE}")
    v_k, psi, gam, z, mass = state[V], state[PSI], state[GAMMA], state[Z], state[MASS]
    xk = linear_state(state)
    vk = xk[3:6]
    d, lat = _frame(psi, gam)
    eye_m = np.eye(m)
    n = 3 * m
    S = velocity_map(m, ts)
    rows_g: list[Array] = []
    rows_h: list[Array] = []
    names: list[str] = []

    def add(g: Array, h: Array, name: str) -> None:
        rows_g.append(np.atleast_2d(g))
        rows_h.append(np.atleast_1d(h))
        names.extend([name] * len(np.atleast_1d(h)))

    def per_step(c: Array) -> Array:
        return (eye_m[:, :, None] * c[None, None, :]).reshape(m, n)  # (M, 3M): c . u_i

    e3 = np.array([0.0, 0.0, 1.0])
    # (3.33) vertical acceleration
    add(per_step(e3), np.full(m, p.a_z_ms2), "3.33")
    add(-per_step(e3), np.full(m, p.a_z_ms2), "3.33")
    # (3.38) longitudinal acceleration: cos(g)(u1 cos(psi) + u2 sin(psi) + u3 tan(g)) = d . u
    add(per_step(d), np.full(m, p.a_l_ms2), "3.38")
    add(-per_step(d), np.full(m, p.a_l_ms2), "3.38")
    # velocity rows act on v_i = v_k + (S u)_i
    dv = per_step(d) @ S  # d . v_i - d . v_k
    # (3.36) Vmin: d . v_i >= Vmin
    add(-dv, -(p.v_min_ms - d @ vk) * np.ones(m), "3.36")
    # path angle (3.44) / (3.40) / (3.43) on x6_i
    z6 = per_step(e3) @ S
    v6k = vk[2] * np.ones(m)
    wc_minus, wc_plus = worst_case_speeds(v_k, m, ts, p)
    if path_angle == "3.44":
        vb = np.full(m, wc_minus[1])
    elif path_angle == "3.40":
        vb = np.full(m, v_k)
    else:
        vb = wc_minus[1:]
    add(z6, vb * np.sin(p.gamma_max_rad) - v6k, path_angle)
    add(-z6, -(vb * np.sin(p.gamma_min_rad) - v6k), path_angle)
    # x6_i for i = 0..M-1 (used by thrust rows): x6_0 = x6_k, x6_i = x6_k + Ts sum_{j<i} u3_j
    x6_prev = np.vstack([np.zeros((1, n)), z6[:-1]])  # (M, 3M)
    if p.model == "simple":
        # (3.46): |-u1 sin(psi) + u2 cos(psi)| <= g cos(gamma) tan(phi_max)
        b = G0 * np.cos(gam) * np.tan(p.phi_max_rad)
        add(per_step(lat), np.full(m, b), "3.46")
        add(-per_step(lat), np.full(m, b), "3.46")
        # (3.50)/(3.51): Tmin <= m d.u_i + (m g / V_k) x6_i + K_D V^2 <= Tmax, K_D robust in phi
        kd_hi = simple_kd(z, v_k, p.phi_max_rad, mass, p)
        kd_lo = simple_kd(z, v_k, 0.0, mass, p)
        gth = mass * per_step(d) + (mass * G0 / v_k) * x6_prev
        base = (mass * G0 / v_k) * vk[2]
        if thrust_simple == "3.50":
            drag_hi, drag_lo = kd_hi * v_k**2 * np.ones(m), kd_lo * v_k**2 * np.ones(m)
        else:  # (3.51): worst-case speeds along the horizon
            drag_hi = simple_kd(z, wc_plus[:m], p.phi_max_rad, mass, p) * wc_plus[:m] ** 2
            drag_lo = simple_kd(z, wc_minus[:m], 0.0, mass, p) * wc_minus[:m] ** 2
        add(gth, p.thrust_max_n - drag_hi - base, thrust_simple)
        add(-gth, -(p.thrust_min_n - drag_lo - base), thrust_simple)
    else:
        # (3.48): |lat . u| cos(phi)/sin(phi) cos(g) <= u3 + g cos^2 g - sin g cos g (d.u)/cos g
        # (d . u = cos g (u1 cos psi + u2 sin psi + u3 tan g)); two rows per step
        cot = np.cos(p.phi_max_rad) / np.sin(p.phi_max_rad)
        rhs_u = e3 - np.sin(gam) * d  # u3 - sin(g) (d . u)
        for sgn in (1.0, -1.0):
            add(
                per_step(sgn * cot * np.cos(gam) * lat - rhs_u),
                np.full(m, G0 * np.cos(gam) ** 2),
                "3.48",
            )
        # (3.54): alpha-robust thrust bounds
        a_lo, a_hi = alpha_range(state, p)
        alphas = np.linspace(a_lo, a_hi, 64)
        drag, _ = complex_drag_lift(z, v_k, alphas, p)
        t_min = float(np.max(p.thrust_min_n * np.cos(alphas) - drag))
        t_max = float(np.min(p.thrust_max_n * np.cos(alphas) - drag))
        gth = mass * per_step(d) + (mass * G0 / v_k) * x6_prev
        base = (mass * G0 / v_k) * vk[2]
        add(gth, np.full(m, t_max - base), "3.54")
        add(-gth, np.full(m, -(t_min - base)), "3.54")
    return Rows(np.vstack(rows_g), np.concatenate(rows_h), tuple(names))


def predicted_velocities(state: Array, u: Array, ts: float) -> Array:
    """v_1..v_M (M, 3) for stacked u (3M,)."""
    m = len(u) // 3
    vk = linear_state(state)[3:6]
    return (np.tile(vk, m) + velocity_map(m, ts) @ u).reshape(m, 3)


def ball_cuts(
    state: Array,
    u: Array,
    ts: float,
    v_max: float,
    rtol: float = 1e-9,
    near: float | None = None,
    rtol_rest: float | None = None,
) -> Rows:
    """Tangent cuts of the ball (3.34) at the predicted velocities that leave it by more than
    ``rtol`` (relative; ``rtol_rest``, if given, for steps 2..M, whose velocities are only
    predicted, never applied): n_i . v_i <= Vmax with n_i = v_i/|v_i| (valid for the ball,
    exact at the point). With ``near``, once any step leaves the ball every step faster than
    near * Vmax gets its cut too (fewer rounds of the cutting-plane loop)."""
    m = len(u) // 3
    v = predicted_velocities(state, u, ts)
    speed = np.linalg.norm(v, axis=1)
    tol = np.full(m, rtol if rtol_rest is None else rtol_rest)
    tol[0] = rtol
    bad = np.flatnonzero(speed > v_max * (1 + tol))
    if near is not None and bad.size:
        bad = np.flatnonzero(speed > near * v_max)
    vk = linear_state(state)[3:6]
    S = velocity_map(m, ts)
    g, h = [], []
    for i in bad:
        nrm = v[i] / speed[i]
        g.append(nrm @ S[3 * i : 3 * i + 3])
        h.append(v_max - nrm @ vk)
    if not g:
        return Rows(np.zeros((0, 3 * m)), np.zeros(0), ())
    return Rows(np.array(g), np.array(h), tuple("3.34" for _ in g))
