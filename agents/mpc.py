"""The component-wise scenario MPC (5.23)-(5.25) reduced by (5.29), solved with piqp.

Decision variables z = (u_0..u_{M-1}, h_1..h_M), u_i in R^3 (FL accelerations) and
h_i = (h_L, h_l, h_v) the bounds on the longitudinal, lateral and vertical position error; the
dynamics (3.32) are condensed, so positions are affine in u:

    p_i = p_k + i Ts v_k + sum_{l<i} (Ts^2/2 + (i-1-l) Ts^2) u_l + Ts sum_{l<i} w_l.

With xi_i = Rz(psi_R,i)(p_i - p_R,i) (Sec. 5.1) the N scenario constraints |xi_i(w^(j))| <= h_i
are equivalent to the row-wise worst case (5.29):

    Rz (p_i^0(u) - p_R,i) - h_i <= -max_j W_i^(j),   -Rz (p_i^0(u) - p_R,i) - h_i <= min_j W_i^(j),

W_i^(j) = Rz Ts sum_{l<i} w_l^(j). Cost (5.23): sum mu_ud^i u_i' R u_i + sum_c mu_cc mu_cd^(i-1)
h_c,i with R = Rrot' Rnor' Rc Rnor Rrot (Sec. 5.1). The limits are the rows of
agents.constraints; the Vmax ball (3.34) is enforced exactly by a loop of tangent cuts.
The constant matrices (condensation, cost structure) are built once; each step rebuilds the
parts that depend on (psi_k, gamma_k, V_k), the reference and the scenarios, and solves.
"""

from __future__ import annotations

import functools
import math
import time
from collections.abc import Callable
from dataclasses import KW_ONLY, dataclass, field

import numpy as np
import piqp
from numpy.typing import NDArray
from scipy import sparse

from agents.atmosphere import G0
from agents.constraints import (
    Rows,
    ball_cut_steps,
    ball_cuts,
    condensed_rows,
    position_map,
    step_limits,
)
from agents.models import PSI, linear_state
from agents.params import AircraftParams

Array = NDArray[np.float64]
BALL_NEAR = 0.98  # once a step leaves the ball, cut every step above 0.98 Vmax
# The applied velocity (step 1) must keep TAS <= Vmax (1 + 1e-9) in closed loop: cut to 1e-9.
# Steps 2..M are predictions, re-planned next step: 1e-6 (0.25 mm/s at 910 km/h) takes fewer
# cutting-plane rounds at the Vmax-bound steps (Sim 2, 150 steps: p95 30 -> 18 ms, mean 9.3 ->
# 7.6 ms) and leaves the applied u_0 the same to 3e-10 m/s^2.
BALL_RTOL_REST = 1e-6
# The component-wise programs' cuts are tangent to the ball of radius (1 - 1e-4) Vmax, not
# Vmax: a re-solve slides along a cut, and on the exact tangent plane any slide leaves the ball
# (by ~theta^2 / 2, above the 1e-9 of step 1 for theta > 5e-5 rad), so it took another round.
# Inset, a cut covers slides up to sqrt(2e-4) = 0.014 rad. Sim 2, 500 steps: 894 -> 714
# solves, 3.13 -> 2.64 s per run; the speed where a cut binds is 2.5 cm/s (at 910 km/h) below
# Vmax. Both forms cut alike (the same rule).
BALL_INSET = 1e-4
# The seed's cuts (the last solution, shifted) fan out: at each seeded step also the tangent
# planes whose normals are turned +-0.04 rad about the vertical. In Sim 2 the far steps'
# directions turn by 0.014-0.05 rad from one step to the next (their excess after the seed was
# 1e-4..1e-3 of Vmax), beyond the inset's cover, so the seeded cut alone took another round.
# 500 steps: 1.45 -> 1.27 solves and 27.7 -> 24.3 piqp iterations per step (+-0.03: 1.36;
# +-0.05: 1.25 / 24.1; +-0.06: 1.32; turned up and down as well, +-0.04: 1.27 / 24.8). They
# are tangent to the inset ball, as the seed's own cut: the optimum moves only within the
# inset's band (120 recorded Sim 2 steps: u_0 within 1.6e-5 relative, the far steps' bounds
# within 9e-4 of the largest; tests/test_statespace_mpc.py). What it saves is small: piqp's own
# solve time 0.88 x, the solve rounds' wall time 0.95 x (1.51, 1.43 -> 1.42, 1.38 ms a step,
# 2 pairs of 3 runs): each iteration costs more with three seeded cuts a step.
BALL_FAN_RAD = 0.04
BALL_RTOL = 1e-10  # the 2-norm programs: (3.34) to 1e-10 on every step
PIQP_MAX_ITER = 500
# piqp's tolerances for both forms. The far horizon steps weigh little in (5.23) (mu_d^19 ~
# 2e-3 of the first), so at piqp's defaults (1e-8, 1e-9) their bounds are determined to only
# ~1e-4 relative and two correct solvers of the same program disagree there by as much;
# at 1e-11 / 1e-12 every bound agrees to 1e-6 for about one more iteration (Sim 2: 18 -> 19).
PIQP_EPS_ABS = 1e-11
PIQP_EPS_REL = 1e-12
PIQP_GAP_ABS = 1e-11
PIQP_GAP_REL = 1e-12


def configure_piqp(settings: object, extra: dict[str, object] | None = None) -> None:
    """The piqp settings of every program, in both forms: quiet, the iteration cap, the
    tolerances above, then ``extra``."""
    settings.verbose = False
    settings.max_iter = PIQP_MAX_ITER
    settings.eps_abs, settings.eps_rel = PIQP_EPS_ABS, PIQP_EPS_REL
    settings.eps_duality_gap_abs, settings.eps_duality_gap_rel = PIQP_GAP_ABS, PIQP_GAP_REL
    for key, value in (extra or {}).items():
        setattr(settings, key, value)


@dataclass(frozen=True)
class BallRule:
    """When the loop of tangent cuts of the Vmax ball (3.34) cuts, in both QP forms.

    ``seed``: start from the cuts of the last solution, shifted one step (tangent planes of the
    ball are valid anywhere: they change no optimum, they only save re-solves). A predicted
    velocity is cut when it leaves the ball by more than ``rtol`` (step 1) or ``rtol_rest``
    (steps 2..M); with ``near``, once any step leaves it every step above near * Vmax is cut.
    A cut is tangent to the ball of radius (1 - ``inset``) Vmax (valid for the ball too); a
    seeded step also gets the cuts of its normal turned by +-``fan`` rad about the vertical."""

    seed: bool = True
    near: float | None = BALL_NEAR
    rtol: float = 1e-9
    rtol_rest: float | None = BALL_RTOL_REST
    inset: float = BALL_INSET
    fan: float = BALL_FAN_RAD

    @property
    def seed_cuts_rtol(self) -> float:
        """The seed cuts every step of the shifted solution above ``near`` Vmax."""
        return (BALL_NEAR if self.near is None else self.near) - 1.0

    def cuts(self, v: Array, v_max: Array) -> tuple[NDArray[np.intp], Array]:
        """The steps to cut at the predicted velocities v (M, 3) and their normals."""
        return ball_cut_steps(v, v_max, self.rtol, self.near, self.rtol_rest)


S_UNIT_M2 = 1e3  # the unit of the 2-norm programs' s_i
SCENARIO_SEED = 16  # 2-norm programs: the scenarios per step whose rows are written first
SCENARIO_RTOL = 1e-9  # ... and one more is added while it lies beyond its bound by this
SCENARIO_ATOL_M2 = 1e-6
MAX_ROUNDS = 60  # solves per step (Vmax-ball cuts, scenario rows) before giving up
# The 2-norm programs weigh h in km^2 (c_i ~ 1e-5 per m^2) against an input cost of order 1:
# piqp converges only with its cost scaled (at its defaults it stalls at a duality gap of
# ~1e-5 and reaches max_iter on most Sim 1 steps).
TWO_NORM_PIQP: dict[str, object] = {"preconditioner_scale_cost": True}


class ScenarioOffsets:
    """The offsets cw_ij = Ts sum_{l<i} w_l^(j) of the 2-norm programs, step by step: from
    ``wind`` (N, M, 3), or for steps 2..M from ``wind_rest`` (N', M, 3) (the multi-chance
    (5.20)). The exact program needs only the rows of the scenarios that bind; they are found
    by an active-set loop: start from the SCENARIO_SEED farthest from the step's mean, then
    add, per step, the scenario farthest from the solution while it lies beyond its bound."""

    def __init__(self, ts: float, wind: Array, wind_rest: Array | None = None) -> None:
        self.first = ts * np.cumsum(wind, axis=1)
        self.rest = None if wind_rest is None else ts * np.cumsum(wind_rest, axis=1)
        self.m = wind.shape[1]

    def _sets(self) -> list[tuple[Array, slice]]:
        """(offsets (n, M', 3), the steps they serve)."""
        if self.rest is None:
            return [(self.first, slice(0, self.m))]
        return [(self.first[:, :1], slice(0, 1)), (self.rest[:, 1:], slice(1, self.m))]

    def at(self, steps: NDArray[np.intp], j: NDArray[np.intp]) -> Array:
        """The offsets of scenarios j (k,) at 0-based steps (k,): (k, 3)."""
        out = self.first[j, steps] if self.rest is None else np.where(
            (steps == 0)[:, None], self.first[np.where(steps == 0, j, 0), steps],
            self.rest[np.where(steps > 0, j, 0), steps],
        )  # fmt: skip
        return np.asarray(out)

    def seed(self) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
        """(steps, scenarios) of the first rows: per step the SCENARIO_SEED scenarios farthest
        from the step's mean offset (all of them when there are fewer)."""
        steps, js = [], []
        for cum, sl in self._sets():
            d = cum - cum.mean(axis=0)
            d2 = np.einsum("nma,nma->nm", d, d)
            k = min(SCENARIO_SEED, len(cum))
            j = np.argpartition(-d2, k - 1, axis=0)[:k] if k < len(cum) else np.arange(k)[:, None]
            j = np.broadcast_to(j, (k, d2.shape[1]))
            steps.append(np.broadcast_to(np.arange(sl.start, sl.stop), j.shape).ravel())
            js.append(j.ravel())
        return np.concatenate(steps), np.concatenate(js)

    def worst(self, e: Array) -> tuple[Array, NDArray[np.intp]]:
        """max_j ||e_i + cw_ij||^2 (M,) and the maximizing scenarios (M,), for errors e (M, 3)."""
        h, arg = np.empty(self.m), np.empty(self.m, dtype=np.intp)
        for cum, sl in self._sets():
            d = cum + e[None, sl]
            d2 = np.einsum("nma,nma->nm", d, d)
            arg[sl] = np.argmax(d2, axis=0)
            h[sl] = d2[arg[sl], np.arange(d2.shape[1])]
        return h, arg

    def violated(self, e: Array, h: Array) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
        """(steps, scenarios): per step the farthest scenario, where it exceeds the bound h."""
        worst, arg = self.worst(e)
        steps = np.flatnonzero(worst > h * (1 + SCENARIO_RTOL) + SCENARIO_ATOL_M2)
        return steps, arg[steps]


def norm_rows(cw: Array) -> tuple[Array, Array, Array]:
    """The rows of the exact 2-norm form for the scenario offsets cw (k, 3) of one step:
    ||e + cw_j||^2 <= ||e||^2 + s  <=>  2 cw_j . e - s <= -|cw_j|^2, each divided by
    max(2 |cw_j|, 1 m) (rows of unit size). Returns (coefficients of e (k, 3), of s (k,),
    right-hand sides (k,))."""
    sq = np.einsum("ja,ja->j", cw, cw)
    scale = 1.0 / np.maximum(2.0 * np.sqrt(sq), 1.0)
    return 2.0 * scale[:, None] * cw, -scale, -scale * sq


@dataclass(frozen=True)
class MPCWeights:
    """Weights of (5.23) (Sec. 5.5.2 values by default)."""

    rc: tuple[float, float, float] = (0.125, 1.0, 0.25)
    mu_ud: float = 0.72
    mu_c: tuple[float, float, float] = (8.0, 6.0, 6.0)  # mu_Lc, mu_lc, mu_vc
    mu_d: tuple[float, float, float] = (0.72, 0.72, 0.72)  # mu_Ld, mu_ld, mu_vd


def componentwise_bound_costs(w: MPCWeights, m: int) -> Array:
    """The cost of the bounds in (5.23): mu_cc mu_cd^(i-1), i = 1..M, c = L, l, v: (M, 3)."""
    return np.asarray(w.mu_c)[None, :] * np.asarray(w.mu_d)[None, :] ** np.arange(m)[:, None]


@dataclass
class MPCResult:
    u: Array  # (M, 3)
    h: Array  # (M, 3): bounds for steps 1..M
    status: str  # "solved" | a failure reason
    solve_ms: float
    _: KW_ONLY
    cuts: int = 0
    iterations: int = 0
    extra: dict[str, float] = field(default_factory=dict)


@dataclass(frozen=True)
class SeparationRows:
    """Separating half-spaces for the scenario program (agents.avoidance makes them): row r
    asks n_r . (p^(j)(t_r) - o_r) >= 0 for every wind scenario j, with o_r folded into
    ``offsets``: n_r . p^(j)(t_r) >= offsets_r - sigma_r, sigma_r >= 0 the row's exact-penalty
    slack. p^(j)(t_r) is the own ground position at the horizon step ``steps``_r (0-based:
    step 0 is k+1) continued straight for ``tau``_r >= 0 seconds at that step's ground
    velocity (tau = 0 inside the horizon; a conflict beyond it is asked at its own time).
    ``normals`` (R, 3) are unit vectors, horizontal or vertical; offsets [m] in ENU.
    ``penalty`` (R,) scales each slack's exact penalty (1 by default; agents.avoidance makes
    it heavier for the rows nearer in time)."""

    steps: NDArray[np.intp]
    tau: Array
    normals: Array
    offsets: Array
    penalty: Array | None = None

    def __post_init__(self) -> None:
        r = len(self.steps)
        if self.normals.shape != (r, 3) or self.tau.shape != (r,) or self.offsets.shape != (r,):
            raise ValueError("SeparationRows: steps (R,), tau (R,), normals (R, 3), offsets (R,)")
        if self.penalty is None:
            object.__setattr__(self, "penalty", np.ones(r))
        elif np.shape(self.penalty) != (r,) or np.any(np.asarray(self.penalty) <= 0):
            raise ValueError("SeparationRows: penalty (R,), positive")

    @classmethod
    def none(cls) -> SeparationRows:
        return cls(np.zeros(0, np.intp), np.zeros(0), np.zeros((0, 3)), np.zeros(0))


def rz(psi: Array) -> Array:
    """Rz(psi) of Sec. 5.1 for an array of headings: (..., 3, 3)."""
    c, s = np.cos(psi), np.sin(psi)
    out = np.zeros(np.shape(psi) + (3, 3))
    out[..., 0, 0], out[..., 0, 1] = c, s
    out[..., 1, 0], out[..., 1, 1] = -s, c
    out[..., 2, 2] = 1.0
    return out


SIM2_WEIGHTS = MPCWeights()


@functools.lru_cache(maxsize=16)
def _cumulation(m: int, ts: float) -> Array:
    """Ts L' (M, M), L lower triangular of ones: row l, column i is Ts where l <= i, so that
    column i of w (., M) @ it is Ts (w_0 + ... + w_i)."""
    out = ts * np.triu(np.ones((m, m)))
    out.flags.writeable = False
    return out


def rotated_extremes(wind: Array, ts: float, c: Array, s: Array) -> tuple[Array, Array]:
    """max_j and min_j over the scenarios of W_i^(j) = Rz(psi_R,i) Ts sum_{l<i} w_l^(j),
    i = 1..M, (M, 3) each, for winds (N, M, 3) at k..k+M-1 and cos/sin of psi_R,i (M,). The
    cumulation and the rotation are one product: per component block, the columns of Ts L'
    scaled by the row of Rz(psi_R,i) (0-based: column i - 1 sums w_0..w_{i-1}). The rows of
    the product's matrix follow the winds' own layout (step l, component b), so the winds
    enter as they are, (N, 3M), without a transposed copy."""
    n, m = wind.shape[0], wind.shape[1]
    lt = _cumulation(m, ts)
    k = np.zeros((m, 3, 3, m))  # rows (step l, component b), columns (component a, step i)
    np.multiply(lt, c, out=k[:, 0, 0, :])
    k[:, 1, 1, :] = k[:, 0, 0, :]
    np.multiply(lt, s, out=k[:, 1, 0, :])
    np.negative(k[:, 1, 0, :], out=k[:, 0, 1, :])
    k[:, 2, 2, :] = lt
    r = wind.reshape(n, 3 * m) @ k.reshape(3 * m, 3 * m)
    return r.max(axis=0).reshape(3, m).T, r.min(axis=0).reshape(3, m).T


def wind_extremes(
    ts: float, wind: Array, wind_rest: Array | None, c: Array, s: Array
) -> tuple[Array, Array]:
    """The right-hand sides of (5.29): max_j and min_j of W_i^(j) = Rz(psi_R,i) Ts sum_{l<i}
    w_l^(j), (M, 3) each; with ``wind_rest`` steps 2..M take those scenarios, (5.27)."""
    wmax, wmin = rotated_extremes(wind, ts, c, s)
    if wind_rest is not None:
        rmax, rmin = rotated_extremes(wind_rest, ts, c, s)
        wmax[1:], wmin[1:] = rmax[1:], rmin[1:]
    return wmax, wmin


def certified_bounds(e: Array, c: Array, s: Array, wmax: Array, wmin: Array) -> Array:
    """The bounds (5.25) that the returned plan meets exactly: h_i = max_j |Rz(psi_R,i)
    (e_i + Ts sum_{l<i} w_l^(j))| per component, for the nominal errors e (M, 3) of its u.
    The solver's own h equals this to its tolerance; at the far steps, whose bounds weigh
    mu_d^(M-1) ~ 2e-3 of the first, that tolerance leaves ~1e-6 relative."""
    er = np.column_stack([e[:, 0] * c + e[:, 1] * s, e[:, 1] * c - e[:, 0] * s, e[:, 2]])
    return np.maximum(er + wmax, -(er + wmin))


def cost_weights(p: AircraftParams, rc: tuple[float, float, float]) -> tuple[float, float, float]:
    """Rnor' Rc Rnor = diag(w) of (5.23), Sec. 5.1: w_c = rc_c / nor_c^2, nor = (aL, g
    tan(phi_max), aN) (the same at every state)."""
    w1 = rc[0] / p.a_l_ms2**2
    w2 = rc[1] / (G0 * math.tan(p.phi_max_rad)) ** 2
    w3 = rc[2] / p.a_n_ms2**2
    return w1, w2, w3


def cost_upper(w: tuple[float, float, float], psi: float) -> tuple[float, ...]:
    """The upper triangle (r00, r01, r02, r11, r12, r22) of :func:`cost_block` from the weights
    of :func:`cost_weights`: diag(w) rotated about z by Rrot = Rz(psi), in closed form."""
    w1, w2, w3 = w
    c, s = math.cos(psi), math.sin(psi)
    cs = c * s * (w1 - w2)
    return c * c * w1 + s * s * w2, cs, 0.0, s * s * w1 + c * c * w2, 0.0, w3


def cost_block(p: AircraftParams, rc: tuple[float, float, float], psi: float) -> Array:
    """R = Rrot' Rnor' Rc Rnor Rrot of (5.23), Sec. 5.1: the input weight of one step (3, 3),
    Rc in the aircraft's frame at heading psi_k, normalized by the acceleration limits."""
    r00, r01, r02, r11, r12, r22 = cost_upper(cost_weights(p, rc), psi)
    return np.array([[r00, r01, r02], [r01, r11, r12], [r02, r12, r22]])


class ComponentwiseMPC:
    """One aircraft's component-wise MPC (5.25)/(5.29)."""

    dense_qp = False  # sparse piqp: the condensed rows are ~9 % dense
    piqp_settings: dict[str, object] = {}

    def __init__(
        self,
        params: AircraftParams,
        horizon: int,
        ts: float,
        weights: MPCWeights = SIM2_WEIGHTS,
        *,
        path_angle: str = "3.44",
        hold: str = "linearized",
    ) -> None:
        self.p, self.m, self.ts, self.w = params, int(horizon), float(ts), weights
        self.path_angle, self.hold = path_angle, hold
        m = self.m
        self.phi = position_map(m, ts)  # condensed positions: p_i - p_k - i Ts v_k = Phi[i] u
        self.c_h = componentwise_bound_costs(weights, m).ravel()
        self.mu_u = weights.mu_ud ** np.arange(m)

    def cost_matrix(self, psi: float) -> Array:
        """Hessian block of (5.23): blockdiag(2 mu_ud^i R), R of :func:`cost_block`."""
        return np.kron(np.diag(2 * self.mu_u), cost_block(self.p, self.w.rc, psi))

    def free_motion(self, state: Array) -> Array:
        """p_k + i Ts v_k, i = 1..M (M, 3): the positions with u = 0 and no wind."""
        x = linear_state(state)
        i = np.arange(1, self.m + 1)
        return x[None, 0:3] + (i * self.ts)[:, None] * x[None, 3:6]

    def position_rows(
        self,
        state: Array,
        ref_pos: Array,
        ref_psi: Array,
        wind: Array,
        wind_rest: Array | None = None,
    ) -> tuple[Array, Array]:
        """Rows of (5.29) on z = (u, h): G (6M, 6M), bound (6M,).

        ``ref_pos`` (M, 3) and ``ref_psi`` (M,) at k+1..k+M; ``wind`` (N, M, 3) scenario winds
        at k..k+M-1 (forecast average included). With ``wind_rest`` (N', M, 3) the program is
        the multi-chance (5.27): ``wind`` bounds the first step only, ``wind_rest`` the others."""
        m = self.m
        p0 = self.free_motion(state)  # (M, 3)
        R = rz(ref_psi)  # (M, 3, 3)
        wmax, wmin = wind_extremes(self.ts, wind, wind_rest, R[:, 0, 0], R[:, 0, 1])
        e0 = np.einsum("mab,mb->ma", R, p0 - ref_pos)  # (M, 3)
        rphi = np.einsum("mab,mbk->mak", R, self.phi.reshape(m, 3, 3 * m)).reshape(3 * m, 3 * m)
        eye = np.eye(3 * m)
        g = np.block([[rphi, -eye], [-rphi, -eye]])
        b = np.concatenate([(-wmax - e0).ravel(), (wmin + e0).ravel()])
        return g, b

    def solve(
        self,
        state: Array,
        ref_pos: Array,
        ref_psi: Array,
        wind: Array,
        wind_rest: Array | None = None,
    ) -> MPCResult:
        t0 = time.perf_counter()
        m, n = self.m, 6 * self.m
        limits = step_limits(state, self.p, m, self.ts, self.path_angle, hold=self.hold)
        lim = condensed_rows(limits, m, self.ts)
        g_pos, b_pos = self.position_rows(state, ref_pos, ref_psi, wind, wind_rest)
        g_lim = np.hstack([lim.G, np.zeros((lim.G.shape[0], 3 * m))])
        P = np.zeros((n, n))
        P[: 3 * m, : 3 * m] = self.cost_matrix(state[PSI])
        P[3 * m :, 3 * m :] = 1e-9 * np.eye(3 * m)  # strictly convex in h too (well-posed)
        c = np.concatenate([np.zeros(3 * m), self.c_h])
        x_l = np.concatenate([np.full(3 * m, -np.inf), np.zeros(3 * m)])
        z, status, cuts, iters = self._solve_rounds(
            state, P, c, np.vstack([g_lim, g_pos]), np.concatenate([lim.h, b_pos]), x_l,
            limits.v_max,
        )  # fmt: skip
        ms = (time.perf_counter() - t0) * 1e3
        if z is None:
            return MPCResult(
                np.zeros((m, 3)), np.full((m, 3), np.nan), status, ms, cuts=cuts, iterations=iters
            )
        u = z[: 3 * m]
        c, s = np.cos(ref_psi), np.sin(ref_psi)
        e = self.free_motion(state) + (self.phi @ u).reshape(m, 3) - ref_pos
        h = certified_bounds(e, c, s, *wind_extremes(self.ts, wind, wind_rest, c, s))
        return MPCResult(u.reshape(m, 3), h, status, ms, cuts=cuts, iterations=iters)

    ball_rule = BallRule()

    def _solve_rounds(
        self,
        state: Array,
        P: Array,
        c: Array,
        G: Array,
        hu: Array,
        x_l: Array,
        v_max: Array,
        more: Callable[[Array], Rows] | None = None,
        u_offset: Array | None = None,
    ) -> tuple[Array | None, str, int, int]:
        """Solve, then add rows and solve again until none is needed: tangent cuts of (3.34)
        by the rule ``ball_rule`` (the same in the state-space form), and the rows ``more(z)``
        returns. The first 3M variables are u - ``u_offset`` (default 0). Returns (z or
        None, status, rows added, iterations)."""
        m, n_extra, rule = self.m, len(c) - 3 * self.m, self.ball_rule
        cuts, iters, status, z = 0, 0, "solved", None
        off = np.zeros(3 * m) if u_offset is None else u_offset

        def add(rows: Rows, on_u: bool = True) -> None:
            """Rows on u (on_u: padded, shifted to u - off) or on z as they are."""
            nonlocal G, hu, cuts
            cuts += rows.G.shape[0]
            g, h = rows.G, rows.h
            if on_u:
                g, h = np.hstack([g, np.zeros((g.shape[0], n_extra))]), h - g @ off
            G = np.vstack([G, g])
            hu = np.concatenate([hu, h])

        seed = getattr(self, "_seed_u", None)
        if rule.seed and seed is not None:  # the last solution, shifted
            add(ball_cuts(state, seed, self.ts, v_max, rtol=rule.seed_cuts_rtol,
                          inset=rule.inset, fan=rule.fan))  # fmt: skip
        for _ in range(MAX_ROUNDS):
            res = self._solve_qp(P, c, G, hu, x_l)
            iters += int(res.info.iter)
            if res.info.status != piqp.PIQP_SOLVED:
                status, z = f"piqp: {res.info.status}", None
                break
            z = np.asarray(res.x).copy()
            cut = ball_cuts(state, off + z[: 3 * m], self.ts, v_max, rtol=rule.rtol,
                            near=rule.near, rtol_rest=rule.rtol_rest,
                            inset=rule.inset)  # fmt: skip
            extra = more(z) if more is not None else None
            if cut.G.shape[0] == 0 and (extra is None or extra.G.shape[0] == 0):
                break
            add(cut)
            if extra is not None and extra.G.shape[0]:
                add(extra, on_u=False)
        else:
            status, z = "cuts did not converge", None
        if z is None:
            self._seed_u = None
        else:
            u = (off + z[: 3 * m]).reshape(m, 3)
            self._seed_u = np.concatenate([u[1:], u[-1:]]).ravel()
        return z, status, cuts, iters

    def _solve_qp(self, P: Array, c: Array, G: Array, hu: Array, x_l: Array):  # noqa: ANN202
        """piqp: the sparse solver for the component-wise rows (~9 % dense, ~1.6x faster than
        the dense one), the dense solver for the 2-norm program (dense rows). Set up anew each
        call: the pattern changes with the state (zero sines) and with the cuts."""
        hl = np.full(len(hu), -np.inf)
        if self.dense_qp:
            s = piqp.DenseSolver()
            configure_piqp(s.settings, self.piqp_settings)
            s.setup(P=np.asfortranarray(P), c=c, G=np.asfortranarray(G), h_l=hl, h_u=hu, x_l=x_l)
        else:
            s = piqp.SparseSolver()
            configure_piqp(s.settings, self.piqp_settings)
            s.setup(
                P=sparse.csc_matrix(np.triu(P)),
                c=c,
                G=sparse.csc_matrix(G),
                h_l=hl,
                h_u=hu,
                x_l=x_l,
            )
        s.solve()
        return s.result


@dataclass(frozen=True)
class TwoNormWeights:
    """Weights of (5.2) (Sec. 5.5.1 values by default): Rc, mu_ud, mu_hc, mu_hd, and the length
    unit that h is measured in for mu_hc.

    The thesis works in km (Figs. 5.1-5.4: positions in km, velocities in km/s, u in km/s^2,
    the bounds of Fig. 5.4 in km), so mu_hc = 10 weighs h in km^2, against the dimensionless
    u' R u (Rnor divides by the acceleration limits). Read with h in m^2 it is 1e6 times
    larger: the input term drops to ~1e-6 of the cost, u is left nearly undetermined (bang-
    bang lateral and vertical slaloms that inflate the TAS under the held u of (3.32)) and the
    closed loop turns chaotic (Sim 1 median |xi| 163-211 m for solver tolerances 1e-10..1e-9
    on the Vmax ball; 126.3 +- 0.1 m with km^2)."""

    rc: tuple[float, float, float] = (0.02, 0.02, 0.02)
    mu_ud: float = 1.0
    mu_hc: float = 10.0
    mu_hd: float = 0.64
    _: KW_ONLY
    length_unit_m: float = 1000.0  # h in km^2 for mu_hc, as in the thesis

    def bound_costs(self, m: int) -> Array:
        """The cost of h_i in m^2 in (5.2): mu_hc mu_hd^(i-1) per length_unit^2, (M,)."""
        return self.mu_hc * self.mu_hd ** np.arange(m) / self.length_unit_m**2


SIM1_WEIGHTS = TwoNormWeights()


class TwoNormMPC(ComponentwiseMPC):
    """The 2-norm scenario program (5.14): ||xi_i(w^(j))||^2 <= h_i for every scenario j,
    h_i (i = 1..M) squared-distance bounds, cost (5.2); with a second scenario set for steps
    2..M, the multi-chance (5.20).

    Rz does not change a 2-norm, so xi_i(w) = e_i(u) + cw_ij with e_i(u) = p_i^0(u) - p_R,i
    the nominal error and cw_ij = Ts sum_{l<i} w_l^(j). The quadratic constraints have one
    quadratic term in common, ||e_i||^2, so with h_i = ||e_i||^2 + s_i they are linear in
    (e_i, s_i):

        ||e_i + cw_ij||^2 <= h_i   <=>   2 cw_ij . e_i - s_i <= -|cw_ij|^2,

    and the cost c_i h_i becomes c_i ||e_i(u)||^2 + c_i s_i: (5.14) is exactly a QP with one
    row per scenario and step (no relaxation). Only the few scenarios farthest from e_i bind,
    so only their rows are written, found by the active-set loop of :class:`ScenarioOffsets`
    (at termination every scenario of every step lies within its bound: the optimum is that
    of all N M rows). The earlier form, tangent cuts of the distances, stopped at a cost gap
    of 1e-6 relative, ~1e-3 relative in u: this program is flat near its optimum. h_i is
    returned certified: max_j ||e_i(u) + cw_ij||^2 at the solution."""

    dense_qp = True  # the condensed scenario rows are dense
    piqp_settings = TWO_NORM_PIQP
    ball_rule = BallRule(seed=False, near=None, rtol=BALL_RTOL, rtol_rest=None, inset=0.0)

    def __init__(
        self,
        params: AircraftParams,
        horizon: int,
        ts: float,
        weights: TwoNormWeights = SIM1_WEIGHTS,
        *,
        path_angle: str = "3.44",
        hold: str = "linearized",
    ) -> None:
        super().__init__(
            params,
            horizon,
            ts,
            MPCWeights(rc=weights.rc, mu_ud=weights.mu_ud),
            path_angle=path_angle,
            hold=hold,
        )
        self.w2 = weights
        self.c_h = weights.bound_costs(self.m)

    def scenario_errors(self, state: Array, u: Array, ref_pos: Array, wind: Array) -> Array:
        """d_ij = p_i^0(u) - p_R,i + Ts sum w^(j): (N, M, 3)."""
        p = self.free_motion(state) + (self.phi @ u).reshape(self.m, 3)
        return (p - ref_pos)[None] + self.ts * np.cumsum(wind, axis=1)

    def solve(
        self,
        state: Array,
        ref_pos: Array,
        ref_psi: Array,
        wind: Array,
        wind_rest: Array | None = None,
    ) -> MPCResult:
        """(5.14); with ``wind_rest`` the multi-chance (5.20): ``wind`` for the first step,
        ``wind_rest`` for the others. ``ref_psi`` is unused."""
        t0 = time.perf_counter()
        m, nu = self.m, 3 * self.m
        n = nu + m
        limits = step_limits(state, self.p, m, self.ts, self.path_angle, hold=self.hold)
        lim = condensed_rows(limits, m, self.ts)
        phi = self.phi.reshape(m, 3, nu)
        e0 = self.free_motion(state) - ref_pos  # e_i(0)
        sc = S_UNIT_M2  # s_i = sc t_i: t is the variable (rows and cost of unit size)
        P = np.zeros((n, n))
        P[:nu, :nu] = self.cost_matrix(state[PSI]) + 2 * np.einsum(
            "i,iak,ial->kl", self.c_h, phi, phi
        )  # + sum c_i ||e_i(u)||^2; t_i needs no regularization (linear cost, bounded below)
        c = np.concatenate([2 * np.einsum("i,iak,ia->k", self.c_h, phi, e0), sc * self.c_h])
        scen = ScenarioOffsets(self.ts, wind, wind_rest)

        def rows(steps: NDArray[np.intp], j: NDArray[np.intp]) -> Rows:
            g_e, g_s, rhs = norm_rows(scen.at(steps, j))  # rows on e_i = e0_i + phi_i u
            g = np.zeros((len(steps), n))
            g[:, :nu] = np.einsum("ka,kab->kb", g_e, phi[steps])
            g[np.arange(len(steps)), nu + steps] = sc * g_s
            return Rows(g, rhs - np.einsum("ka,ka->k", g_e, e0[steps]), ())

        def errors(z: Array) -> Array:
            return e0 + (self.phi @ z[:nu]).reshape(m, 3)

        def more(z: Array) -> Rows:
            e = errors(z)
            return rows(*scen.violated(e, np.einsum("ma,ma->m", e, e) + sc * z[nu:]))

        first = rows(*scen.seed())
        g_lim = np.hstack([lim.G, np.zeros((lim.G.shape[0], m))])
        z, status, cuts, iters = self._solve_rounds(
            state, P, c, np.vstack([g_lim, first.G]), np.concatenate([lim.h, first.h]),
            np.full(n, -np.inf), limits.v_max, more,
        )  # fmt: skip
        ms = (time.perf_counter() - t0) * 1e3
        if z is None:
            return MPCResult(
                np.zeros((m, 3)), np.full((m, 1), np.nan), status, ms, cuts=cuts, iterations=iters
            )
        h = scen.worst(errors(z))[0]
        return MPCResult(z[:nu].reshape(m, 3), h[:, None], status, ms, cuts=cuts, iterations=iters)
