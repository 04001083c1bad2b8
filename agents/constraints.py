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

import functools
import math
from dataclasses import KW_ONLY, dataclass
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from agents.atmosphere import G0, isa_density_at
from agents.hold_margin import HoldMargin, hold_margin
from agents.linearization import alpha_coefficients, alpha_root, inverse_complex
from agents.models import GAMMA, MASS, PSI, V, Z, linear_state, simple_kd
from agents.params import AircraftParams

Array = NDArray[np.float64]

PATH_ANGLE_RULES = ("3.44", "3.40", "3.43")
HOLDS = ("inputs", "linearized")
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


def position_map(m: int, ts: float) -> Array:
    """Phi (3M, 3M) with p_{1..M} = p_k + i Ts v_k + Phi u (3.32): Phi[i, l] = (Ts^2/2 +
    (i - l) Ts^2) I3 for l <= i (0-based rows: position i + 1)."""
    lag = np.subtract.outer(np.arange(m), np.arange(m))
    coef = np.where(lag >= 0, ts**2 / 2 + lag * ts**2, 0.0)
    return np.kron(coef, np.eye(3))


_NO_LOWER_2 = np.full(2, -np.inf)
_NO_LOWER_2.flags.writeable = False


def _frame(psi: float, gam: float) -> tuple[Array, Array]:
    """d_k (first row of Ry Rz, (3.36)) and the lateral horizontal unit vector."""
    cp, sp, cg = math.cos(psi), math.sin(psi), math.cos(gam)
    return np.array([cg * cp, cg * sp, math.sin(gam)]), np.array([-sp, cp, 0.0])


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
    widened by 2 % of its width.

    In the local frame u = tau d + a_lat lat + c up with u_z = u3, so (3.23)-(3.24) give
    tau, nu2 = a_lat and nu1 = u3 - tau sin(gamma) + g cos^2(gamma) directly: the 27 points
    need no rotation. For a given tau, (3.27) makes alpha increase with its left-hand side
    (3.26), which grows with u3 (nu1 > 0) and with |nu2|: of the 9 points of each tau only
    (u3, |nu2|) = (aZ, max) and (-aZ, 0) can hold the extremes, 6 points in all, solved in
    scalar arithmetic by Newton's method from the linearization of (3.27) at alpha = 0 (three
    steps to 1e-15 rad); where it does not converge, the bracketed inverse decides."""
    gam, v, z, mass = float(state[GAMMA]), float(state[V]), float(state[Z]), float(state[MASS])
    cg, sg = math.cos(gam), math.sin(gam)
    g_lat = G0 * cg * math.tan(p.phi_max_rad) * 1.2
    qs = 0.5 * isa_density_at(z) * p.wing_area_m2 * v * v
    coefs = alpha_coefficients(qs, p)
    alphas = []
    a_z, g_c2, g_s, cg2, g_lat2 = p.a_z_ms2, G0 * cg * cg, G0 * sg, cg * cg, g_lat**2
    for tau in (-p.a_l_ms2, 0.0, p.a_l_ms2):
        hi_nu1 = a_z - tau * sg + g_c2
        lo_nu1 = -a_z - tau * sg + g_c2
        if lo_nu1 <= 0:
            return _alpha_range_bracketed(state, p)
        m_tau_g = mass * (tau + g_s)
        for lhs in (mass * math.sqrt(hi_nu1**2 / cg2 + g_lat2), mass * lo_nu1 / cg):
            a = alpha_root(lhs, qs, m_tau_g, p, coefs=coefs)
            if a is None:
                return _alpha_range_bracketed(state, p)
            alphas.append(a)
    lo, hi = min(alphas), max(alphas)
    pad = 0.02 * (hi - lo)
    return lo - pad, hi + pad


def _alpha_range_bracketed(state: Array, p: AircraftParams) -> tuple[float, float]:
    """:func:`alpha_range` through the general bracketed inverse (3.23)-(3.27) on the 27
    points in the world frame; the points whose root it cannot find are left out."""
    psi, gam = state[PSI], state[GAMMA]
    d, lat = _frame(psi, gam)
    up = np.cross(d, lat)
    g_lat = G0 * np.cos(gam) * np.tan(p.phi_max_rad) * 1.2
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


def thrust_bounds_354(
    z: float, v: float, a_lo: float, a_hi: float, p: AircraftParams
) -> tuple[float, float]:
    """The alpha-robust bounds of (3.54) over [a_lo, a_hi]: T cos(alpha) - D(alpha) must lie
    in [max_alpha (Tmin cos(alpha) - D), min_alpha (Tmax cos(alpha) - D)] for every alpha of
    the range. Both functions are concave in alpha (second derivative -T cos(alpha) - 2 q S Cd
    b2 < 0), so the minimum is at an end of the range and the maximum at the stationary point
    -Tmin sin(alpha) = q S Cd (b1 + 2 b2 alpha) clipped to it (Newton from -b1 / (2 b2), where
    it lies with Tmin = 0): exact, where sampling the range could miss the maximum."""
    qsc = 0.5 * isa_density_at(float(z)) * p.wing_area_m2 * float(v) ** 2 * p.cd

    def tcos_minus_drag(t: float, a: float) -> float:
        return t * math.cos(a) - qsc * (1.0 + p.b1 * a + p.b2 * a * a)

    t_max = min(tcos_minus_drag(p.thrust_max_n, a_lo), tcos_minus_drag(p.thrust_max_n, a_hi))
    a = -p.b1 / (2.0 * p.b2)
    for _ in range(8):
        step = (-p.thrust_min_n * math.sin(a) - qsc * (p.b1 + 2 * p.b2 * a)) / (
            -p.thrust_min_n * math.cos(a) - 2 * qsc * p.b2
        )
        a -= step
        if abs(step) < 1e-15:
            break
    t_min = tcos_minus_drag(p.thrust_min_n, min(max(a, a_lo), a_hi))
    return t_min, t_max


@dataclass(frozen=True)
class StepLimits:
    """The coefficients of Sec. 3.3's rows at one state, step by step over the horizon: what
    both QP forms (condensed rows on u, state-space rows on u_i and v_i) are written from.

    Rows on u_i (i = 0..M-1): (3.38) |d . u_i| <= aL; (3.33) |u3_i| <= aZ; the bank rows
    ``bank_lo <= bank_rows . u_i <= bank_hi`` ((3.46): one two-sided row, (3.48): two one-
    sided rows); thrust, scaled by the mass, ``thrust_lo[i] <= d . u_i + thrust_v x6_i <=
    thrust_hi[i]`` with x6_0 = x6_k folded into the bounds of step 0 ((3.50)/(3.51)/(3.54)
    divided by m). Rows on the velocities v_i (i = 1..M): (3.36) d . v_i >= v_min[i-1], the
    path angle ``vz_lo[i-1] <= x6_i <= vz_hi[i-1]`` ((3.44)/(3.40)/(3.43)), and the ball
    |v_i| <= v_max[i-1] (3.34). With held original inputs the bounds of step 1 are tightened
    by the drift of agents.hold_margin."""

    d: Array  # (3,) unit velocity direction d_k (first row of Ry Rz)
    lat: Array  # (3,) lateral horizontal unit vector
    v_k: Array  # (3,) air-relative velocity x4..x6 at k
    a_l: float
    _: KW_ONLY
    a_z: float
    v_min: Array  # (M,) the (3.36) bound of each step
    v_max: Array  # (M,) the radius of the ball (3.34) at each step
    vz_lo: Array  # (M,)
    vz_hi: Array  # (M,)
    bank_rows: Array  # (nb, 3)
    bank_lo: Array  # (nb,)
    bank_hi: Array  # (nb,)
    bank_name: str
    thrust_v: float  # g / V_k: the coefficient of x6_i in the mass-scaled thrust rows
    thrust_lo: Array  # (M,)
    thrust_hi: Array  # (M,)
    thrust_name: str
    path_name: str


class LimitScalars(NamedTuple):
    """The coefficients of Sec. 3.3's rows at one state as Python floats, where they are the
    same at every horizon step (the fields of :class:`StepLimits` without the arrays): what
    a program with preallocated bounds writes straight in. ``thrust_lo``/``thrust_hi`` are
    the mass-scaled bounds of (3.50) (K_D at V_k, robust in phi) or (3.54) before the x6 term;
    ``vb0`` the speed of the path-angle bounds, V^{wc-}_{k+1} (3.41) ((3.44), and step 1 of
    (3.43)) or V_k (3.40); ``margin`` the drift of held original inputs (agents.hold_margin),
    by which step 1 is tightened (None with the linearized hold)."""

    d: tuple[float, float, float]  # unit velocity direction d_k (first row of Ry Rz, (3.36))
    lat: tuple[float, float, float]  # lateral horizontal unit vector
    v_k: float  # the speed V_k (x4..x6 = V_k d)
    bank_rows: tuple[tuple[float, float, float], ...]
    bank_lo: tuple[float, ...]
    bank_hi: tuple[float, ...]
    bank_name: str
    thrust_v: float  # g / V_k
    x6_0: float  # (g / V_k) x6_k: the thrust rows' constant at i = 0
    thrust_lo: float
    thrust_hi: float
    vb0: float
    s_lo: float  # sin(gamma_min), sin(gamma_max)
    s_hi: float
    margin: HoldMargin | None


_NO_LOWER_2_T = (-math.inf, -math.inf)


def limit_scalars(
    state: Array, p: AircraftParams, ts: float, path_angle: str = "3.44", hold: str = "linearized"
) -> LimitScalars:
    """The horizon-uniform coefficients of :func:`step_limits` at ``state`` (7,), in scalar
    arithmetic (the same operations, so the same values); (3.51)'s and (3.43)'s per-step
    parts are left to it."""
    x = state.tolist() if isinstance(state, np.ndarray) else [float(a) for a in state]
    v_k, psi, gam, z, mass = x[V], x[PSI], x[GAMMA], x[Z], x[MASS]
    cp, sp, cg, sg = math.cos(psi), math.sin(psi), math.cos(gam), math.sin(gam)
    d = (cg * cp, cg * sp, sg)  # d_k (first row of Ry Rz, (3.36)) and the lateral unit vector
    lat = (-sp, cp, 0.0)
    # V^{wc-}_{k+1} (3.41): the bound of (3.44)
    vb0 = v_k if path_angle == "3.40" else max(v_k - ts * p.a_l_ms2, p.v_min_ms)
    thrust_v = G0 / v_k
    x6_0 = thrust_v * (v_k * sg)  # (g / V_k) x6_k: the thrust rows' constant at i = 0
    a_range = (0.0, 0.0)
    if p.model == "simple":
        # (3.46): |-u1 sin(psi) + u2 cos(psi)| <= g cos(gamma) tan(phi_max)
        b = G0 * cg * math.tan(p.phi_max_rad)
        bank_rows, bank_lo, bank_hi, bank_name = (lat,), (-b,), (b,), "3.46"
        # (3.50): Tmin <= m d.u_i + (m g / V_k) x6_i + K_D V^2 <= Tmax, K_D robust in phi
        drag_hi = simple_kd(z, v_k, p.phi_max_rad, mass, p) * v_k**2
        drag_lo = simple_kd(z, v_k, 0.0, mass, p) * v_k**2
        t_hi = float((p.thrust_max_n - drag_hi) / mass)
        t_lo = float((p.thrust_min_n - drag_lo) / mass)
    else:
        # (3.48): |lat . u| cos(phi)/sin(phi) cos(g) <= u3 + g cos^2 g - sin g cos g (d.u)/cos g
        # (d . u = cos g (u1 cos psi + u2 sin psi + u3 tan g)); two rows per step, with
        # u3 - sin(g) (d . u) = rhs . u and the side term cot(phi_max) cos(g) lat . u
        cot = math.cos(p.phi_max_rad) / math.sin(p.phi_max_rad)
        rhs_u = (0.0 - sg * d[0], 0.0 - sg * d[1], 1.0 - sg * d[2])
        side = (cot * cg * lat[0], cot * cg * lat[1], cot * cg * lat[2])
        bank_rows = (
            (side[0] - rhs_u[0], side[1] - rhs_u[1], side[2] - rhs_u[2]),
            (-side[0] - rhs_u[0], -side[1] - rhs_u[1], -side[2] - rhs_u[2]),
        )
        bank_hi = (G0 * cg * cg,) * 2
        bank_lo, bank_name = _NO_LOWER_2_T, "3.48"
        # (3.54): alpha-robust thrust bounds
        a_range = alpha_range(state, p)
        t_min, t_max = thrust_bounds_354(z, v_k, *a_range, p)
        t_hi, t_lo = t_max / mass, t_min / mass
    margin = hold_margin(state, p, ts, *a_range) if hold == "inputs" else None
    return LimitScalars(
        d, lat, v_k, bank_rows, bank_lo, bank_hi, bank_name, thrust_v, x6_0, t_lo, t_hi, vb0,
        float(_sin(p.gamma_min_rad)), float(_sin(p.gamma_max_rad)), margin,
    )  # fmt: skip


def step_limits(
    state: Array,
    p: AircraftParams,
    m: int,
    ts: float,
    path_angle: str = "3.44",
    thrust_simple: str = "3.50",
    hold: str = "linearized",
) -> StepLimits:
    """The row coefficients of Sec. 3.3 for one aircraft at its current state (7,): the
    coefficients of :func:`limit_scalars`, step by step.

    ``hold`` is how the world applies the control over [kTs, (k+1)Ts): "linearized" (u, the
    double integrator exactly) or "inputs" (the original inputs held: step 1 tightened by
    :func:`agents.hold_margin.hold_margin`)."""
    if path_angle not in PATH_ANGLE_RULES:
        raise ValueError(f"path_angle must be one of {PATH_ANGLE_RULES}")
    if thrust_simple not in THRUST_RULES_SIMPLE:
        raise ValueError(f"thrust_simple must be one of {THRUST_RULES_SIMPLE}")
    if hold not in HOLDS:
        raise ValueError(f"hold must be one of {HOLDS}, got {hold!r}")
    sc = limit_scalars(state, p, ts, path_angle, hold)
    d = np.array(sc.d)
    vk = sc.v_k * d  # x4..x6 of (3.3)/(3.15)
    if p.model == "simple" and thrust_simple == "3.51":
        # (3.51): worst-case speeds along the horizon, K_D robust in phi
        z, mass = float(state[Z]), float(state[MASS])
        wc_minus, wc_plus = worst_case_speeds(sc.v_k, m, ts, p)
        drag_hi = simple_kd(z, wc_plus[:m], p.phi_max_rad, mass, p) * wc_plus[:m] ** 2
        drag_lo = simple_kd(z, wc_minus[:m], 0.0, mass, p) * wc_minus[:m] ** 2
        t_hi = (p.thrust_max_n - drag_hi) / mass
        t_lo = (p.thrust_min_n - drag_lo) / mass
    else:
        t_hi, t_lo = np.full(m, sc.thrust_hi), np.full(m, sc.thrust_lo)
    t_hi[0] -= sc.x6_0  # x6_0 = x6_k folded into the bounds of step 0
    t_lo[0] -= sc.x6_0
    v_min, v_max = np.full(m, float(p.v_min_ms)), np.full(m, float(p.v_max_ms))
    s_lo, s_hi = _sin(p.gamma_min_rad), _sin(p.gamma_max_rad)
    vb0 = sc.vb0
    if path_angle == "3.43":
        vb = worst_case_speeds(sc.v_k, m, ts, p)[0][1:]
        vz_lo, vz_hi = vb * s_lo, vb * s_hi
    else:
        vz_lo, vz_hi = np.full(m, vb0 * s_lo), np.full(m, vb0 * s_hi)
    hm = sc.margin
    if hm is not None:
        v_min[0] += hm.dv
        v_max[0] -= hm.dv
        vz_lo[0] = (vb0 - hm.dv) * s_lo + hm.dx6
        vz_hi[0] = (vb0 - hm.dv) * s_hi - hm.dx6
    return StepLimits(
        d=d,
        lat=np.array(sc.lat),
        v_k=vk,
        a_l=float(p.a_l_ms2),
        a_z=float(p.a_z_ms2),
        v_min=v_min,
        v_max=v_max,
        vz_lo=vz_lo,
        vz_hi=vz_hi,
        bank_rows=np.array(sc.bank_rows),
        bank_lo=_NO_LOWER_2 if sc.bank_lo is _NO_LOWER_2_T else np.array(sc.bank_lo),
        bank_hi=np.array(sc.bank_hi),
        bank_name=sc.bank_name,
        thrust_v=float(sc.thrust_v),
        thrust_lo=t_lo,
        thrust_hi=t_hi,
        thrust_name="3.54" if p.model == "complex" else thrust_simple,
        path_name=path_angle,
    )


@functools.lru_cache(maxsize=64)
def _sin(angle: float) -> np.float64:
    """np.sin of a parameter angle (the path-angle limits), once."""
    return np.sin(angle)


def horizon_rows(
    state: Array,
    p: AircraftParams,
    m: int,
    ts: float,
    path_angle: str = "3.44",
    thrust_simple: str = "3.50",
    hold: str = "linearized",
) -> Rows:
    """All linear rows of Sec. 3.3 for one aircraft at its current state (7,), condensed on the
    stacked inputs u (the velocities v_i = v_k + (S u)_i); see :func:`step_limits`."""
    return condensed_rows(step_limits(state, p, m, ts, path_angle, thrust_simple, hold), m, ts)


def condensed_rows(lim: StepLimits, m: int, ts: float) -> Rows:
    """The rows of ``lim`` on the stacked inputs u (3M,)."""
    d, vk = lim.d, lim.v_k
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

    def two_sided(g: Array, lo: Array, hi: Array, name: str) -> None:
        add(g, hi, name)
        if np.all(np.isfinite(lo)):
            add(-g, -lo, name)

    e3 = np.array([0.0, 0.0, 1.0])
    two_sided(per_step(e3), np.full(m, -lim.a_z), np.full(m, lim.a_z), "3.33")
    two_sided(per_step(d), np.full(m, -lim.a_l), np.full(m, lim.a_l), "3.38")
    # velocity rows act on v_i = v_k + (S u)_i
    dv = per_step(d) @ S  # d . v_i - d . v_k
    add(-dv, -(lim.v_min - d @ vk), "3.36")
    z6 = per_step(e3) @ S  # x6_i - x6_k
    two_sided(z6, lim.vz_lo - vk[2], lim.vz_hi - vk[2], lim.path_name)
    # x6_i for i = 0..M-1 (used by thrust rows): x6_0 = x6_k, x6_i = x6_k + Ts sum_{j<i} u3_j
    x6_prev = np.vstack([np.zeros((1, n)), z6[:-1]])  # (M, 3M)
    x6_const = lim.thrust_v * vk[2] * np.r_[0.0, np.ones(m - 1)]  # step 0's is in the bounds
    for r, lo, hi in zip(lim.bank_rows, lim.bank_lo, lim.bank_hi, strict=True):
        two_sided(per_step(r), np.full(m, lo), np.full(m, hi), lim.bank_name)
    gth = per_step(d) + lim.thrust_v * x6_prev
    two_sided(gth, lim.thrust_lo - x6_const, lim.thrust_hi - x6_const, lim.thrust_name)
    return Rows(np.vstack(rows_g), np.concatenate(rows_h), tuple(names))


def predicted_velocities(state: Array, u: Array, ts: float) -> Array:
    """v_1..v_M (M, 3) for stacked u (3M,)."""
    m = len(u) // 3
    vk = linear_state(state)[3:6]
    return (np.tile(vk, m) + velocity_map(m, ts) @ u).reshape(m, 3)


@functools.lru_cache(maxsize=32)
def ball_factors(m: int, rtol: float, rtol_rest: float | None = None) -> Array:
    """1 + rtol for step 1 and 1 + rtol_rest (default rtol) for steps 2..M, (M,): a predicted
    speed above v_max times these leaves the ball (3.34) (see :func:`ball_cut_steps`)."""
    out = np.full(m, 1.0 + (rtol if rtol_rest is None else rtol_rest))
    out[0] = 1.0 + rtol
    out.flags.writeable = False
    return out


def ball_cut_steps(
    v: Array,
    v_max: float | Array,
    rtol: float = 1e-9,
    near: float | None = None,
    rtol_rest: float | None = None,
) -> tuple[NDArray[np.intp], Array]:
    """The steps whose predicted velocity v (M, 3) leaves the ball (3.34) by more than ``rtol``
    (relative; ``rtol_rest``, if given, for steps 2..M, whose velocities are only predicted,
    never applied), and the unit normals n_i = v_i/|v_i| of their tangent cuts n_i . v_i <= Vmax
    (valid for the ball, exact at the point); ``v_max`` is one radius or one per step. With
    ``near``, once any step leaves the ball every step faster than near * Vmax gets its cut
    too (fewer rounds of the cutting-plane loop). Returns (steps (k,), normals (k, 3)), steps
    0-based (step 0 is v_1)."""
    speed = np.sqrt(np.einsum("ma,ma->m", v, v))
    bad = np.flatnonzero(speed > v_max * ball_factors(len(v), rtol, rtol_rest))
    if near is not None and bad.size:
        bad = np.flatnonzero(speed > near * v_max)
    return bad, v[bad] / speed[bad, None]


def turned_about_vertical(normals: Array, angle: float) -> Array:
    """Unit normals (k, 3) turned by ``angle`` [rad] about the vertical (counter-clockwise
    seen from above): still unit, the same vertical component."""
    c, s = math.cos(angle), math.sin(angle)
    out = normals.copy()
    out[:, 0] = c * normals[:, 0] - s * normals[:, 1]
    out[:, 1] = s * normals[:, 0] + c * normals[:, 1]
    return out


def fanned(normals: Array, fan: float) -> tuple[Array, ...]:
    """The cuts' normals (k, 3) and, with ``fan`` [rad], the same turned by +-fan about the
    vertical (agents.mpc.BallRule.fan)."""
    if not fan:
        return (normals,)
    return normals, turned_about_vertical(normals, fan), turned_about_vertical(normals, -fan)


def ball_cuts(
    state: Array,
    u: Array,
    ts: float,
    v_max: float | Array,
    rtol: float = 1e-9,
    near: float | None = None,
    rtol_rest: float | None = None,
    inset: float = 0.0,
    fan: float = 0.0,
) -> Rows:
    """The tangent cuts of :func:`ball_cut_steps` as rows on the stacked inputs u (3M,),
    tangent to the ball of radius (1 - inset) v_max; with ``fan`` also, at each of those
    steps, the cuts whose normals are turned by +-fan rad about the vertical."""
    m = len(u) // 3
    v = predicted_velocities(state, u, ts)
    bad, nrm = ball_cut_steps(v, v_max, rtol, near, rtol_rest)
    if not bad.size:
        return Rows(np.zeros((0, 3 * m)), np.zeros(0), ())
    fans = fanned(nrm, fan)
    bad, nrm = np.tile(bad, len(fans)), np.vstack(fans)
    vk = linear_state(state)[3:6]
    S = velocity_map(m, ts)
    g = np.array([n @ S[3 * i : 3 * i + 3] for i, n in zip(bad, nrm, strict=True)])
    radius = np.broadcast_to(v_max, (m,))[bad] * (1.0 - inset)
    return Rows(g, radius - nrm @ vk, tuple("3.34" for _ in bad))
