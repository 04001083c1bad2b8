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

import time
from dataclasses import dataclass, field

import numpy as np
import piqp
from numpy.typing import NDArray
from scipy import sparse

from agents.atmosphere import G0
from agents.constraints import ball_cuts, horizon_rows
from agents.models import PSI, linear_state
from agents.params import AircraftParams

Array = NDArray[np.float64]
BALL_ITER = 25
BALL_NEAR = 0.98  # once a step leaves the ball, cut every step above 0.98 Vmax
# The applied velocity (step 1) must keep TAS <= Vmax (1 + 1e-9) in closed loop: cut to 1e-9.
# Steps 2..M are predictions, re-planned next step: 1e-6 (0.25 mm/s at 910 km/h) takes fewer
# cutting-plane rounds at the Vmax-bound steps (Sim 2, 150 steps: p95 30 -> 18 ms, mean 9.3 ->
# 7.6 ms) and leaves the applied u_0 the same to 3e-10 m/s^2.
BALL_RTOL_REST = 1e-6
PIQP_MAX_ITER = 500


@dataclass(frozen=True)
class MPCWeights:
    """Weights of (5.23) (Sec. 5.5.2 values by default)."""

    rc: tuple[float, float, float] = (0.125, 1.0, 0.25)
    mu_ud: float = 0.72
    mu_c: tuple[float, float, float] = (8.0, 6.0, 6.0)  # mu_Lc, mu_lc, mu_vc
    mu_d: tuple[float, float, float] = (0.72, 0.72, 0.72)  # mu_Ld, mu_ld, mu_vd


@dataclass
class MPCResult:
    u: Array  # (M, 3)
    h: Array  # (M, 3): bounds for steps 1..M
    status: str  # "solved" | a failure reason
    solve_ms: float
    cuts: int = 0
    iterations: int = 0
    extra: dict[str, float] = field(default_factory=dict)


def rz(psi: Array) -> Array:
    """Rz(psi) of Sec. 5.1 for an array of headings: (..., 3, 3)."""
    c, s = np.cos(psi), np.sin(psi)
    out = np.zeros(np.shape(psi) + (3, 3))
    out[..., 0, 0], out[..., 0, 1] = c, s
    out[..., 1, 0], out[..., 1, 1] = -s, c
    out[..., 2, 2] = 1.0
    return out


SIM2_WEIGHTS = MPCWeights()


class ComponentwiseMPC:
    """One aircraft's component-wise MPC (5.25)/(5.29)."""

    dense_qp = False  # sparse piqp: the condensed rows are ~9 % dense

    def __init__(
        self,
        params: AircraftParams,
        horizon: int,
        ts: float,
        weights: MPCWeights = SIM2_WEIGHTS,
        path_angle: str = "3.44",
    ) -> None:
        self.p, self.m, self.ts, self.w = params, int(horizon), float(ts), weights
        self.path_angle = path_angle
        m = self.m
        # condensed position map: p_i - p_k - i Ts v_k = Phi[i] u, i = 1..M
        coef = np.zeros((m, m))
        for i in range(1, m + 1):
            for l in range(i):
                coef[i - 1, l] = ts**2 / 2 + (i - 1 - l) * ts**2
        self.phi = np.kron(coef, np.eye(3))  # (3M, 3M)
        steps = np.arange(1, m + 1)
        self.c_h = np.concatenate(
            [[weights.mu_c[c] * weights.mu_d[c] ** (i - 1) for c in range(3)] for i in steps]
        )
        self.mu_u = weights.mu_ud ** np.arange(m)

    def cost_matrix(self, psi: float) -> Array:
        """Hessian block of (5.23): blockdiag(2 mu_ud^i R), R = Rrot' Rnor' Rc Rnor Rrot."""
        p = self.p
        rrot = rz(np.asarray(psi))
        rnor = np.diag([1 / p.a_l_ms2, 1 / (G0 * np.tan(p.phi_max_rad)), 1 / p.a_n_ms2])
        r = rrot.T @ rnor.T @ np.diag(self.w.rc) @ rnor @ rrot
        return np.kron(np.diag(2 * self.mu_u), r)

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
        m, ts = self.m, self.ts
        p0 = self.free_motion(state)  # (M, 3)
        R = rz(ref_psi)  # (M, 3, 3)
        cum = ts * np.cumsum(wind, axis=1)  # (N, M, 3): Ts sum_{l<i} w_l at i = 1..M
        wr = np.einsum("mab,nmb->nma", R, cum)
        wmax, wmin = wr.max(axis=0), wr.min(axis=0)  # (M, 3)
        if wind_rest is not None:
            wr2 = np.einsum("mab,nmb->nma", R, ts * np.cumsum(wind_rest, axis=1))
            wmax[1:], wmin[1:] = wr2.max(axis=0)[1:], wr2.min(axis=0)[1:]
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
        lim = horizon_rows(state, self.p, m, self.ts, path_angle=self.path_angle)
        g_pos, b_pos = self.position_rows(state, ref_pos, ref_psi, wind, wind_rest)
        g_lim = np.hstack([lim.G, np.zeros((lim.G.shape[0], 3 * m))])
        G = np.vstack([g_lim, g_pos])
        hu = np.concatenate([lim.h, b_pos])
        P = np.zeros((n, n))
        P[: 3 * m, : 3 * m] = self.cost_matrix(state[PSI])
        P[3 * m :, 3 * m :] = 1e-9 * np.eye(3 * m)  # strictly convex in h too (well-posed)
        c = np.concatenate([np.zeros(3 * m), self.c_h])
        x_l = np.concatenate([np.full(3 * m, -np.inf), np.zeros(3 * m)])
        cuts = 0
        status = "solved"
        z = None
        iters = 0
        seed = getattr(self, "_seed_u", None)
        if seed is not None:  # the last solution, shifted: its near-Vmax steps get their cuts now
            cut = ball_cuts(state, seed, self.ts, self.p.v_max_ms, rtol=BALL_NEAR - 1.0)
            if cut.G.shape[0]:
                cuts += cut.G.shape[0]
                G = np.vstack([G, np.hstack([cut.G, np.zeros((cut.G.shape[0], 3 * m))])])
                hu = np.concatenate([hu, cut.h])
        for _ in range(BALL_ITER):
            res = self._solve_qp(P, c, G, hu, x_l)
            iters += int(res.info.iter)
            if res.info.status != piqp.PIQP_SOLVED:
                status = f"piqp: {res.info.status}"
                z = None
                break
            z = np.asarray(res.x).copy()
            cut = ball_cuts(
                state,
                z[: 3 * m],
                self.ts,
                self.p.v_max_ms,
                near=BALL_NEAR,
                rtol_rest=BALL_RTOL_REST,
            )
            if cut.G.shape[0] == 0:
                break
            cuts += cut.G.shape[0]
            G = np.vstack([G, np.hstack([cut.G, np.zeros((cut.G.shape[0], 3 * m))])])
            hu = np.concatenate([hu, cut.h])
        else:
            status = "ball cuts did not converge"
        ms = (time.perf_counter() - t0) * 1e3
        if z is None or status != "solved":
            self._seed_u = None
            return MPCResult(np.zeros((m, 3)), np.full((m, 3), np.nan), status, ms, cuts, iters)
        u = z[: 3 * m].reshape(m, 3)
        # cuts are tangent planes of the ball: valid anywhere, so seeding the next solve with
        # those of this solution (shifted one step) changes no optimum, only saves re-solves
        self._seed_u = np.concatenate([u[1:], u[-1:]]).ravel()
        return MPCResult(u, z[3 * m :].reshape(m, 3), status, ms, cuts, iters)

    def _solve_qp(self, P: Array, c: Array, G: Array, hu: Array, x_l: Array):  # noqa: ANN202
        """piqp: the sparse solver for the component-wise rows (~9 % dense, ~1.6x faster than
        the dense one), the dense solver for the 2-norm cuts (dense rows). Set up anew each
        call: the pattern changes with the state (zero sines) and with the cuts."""
        hl = np.full(len(hu), -np.inf)
        if self.dense_qp:
            s = piqp.DenseSolver()
            s.settings.verbose = False
            s.settings.max_iter = PIQP_MAX_ITER
            s.setup(P=np.asfortranarray(P), c=c, G=np.asfortranarray(G), h_l=hl, h_u=hu, x_l=x_l)
        else:
            s = piqp.SparseSolver()
            s.settings.verbose = False
            s.settings.max_iter = PIQP_MAX_ITER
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
    length_unit_m: float = 1000.0  # h in km^2 for mu_hc, as in the thesis


SIM1_WEIGHTS = TwoNormWeights()
CUT_RTOL = 1e-6  # stop when the cost of the certified bounds is within 1e-6 of the relaxation's
CUT_ATOL_M = 1e-3  # ... or every scenario lies within 1 mm of its relaxed bound
MAX_CUT_ROUNDS = 60
BALL_RTOL = 1e-10  # the Vmax ball (3.34) to 1e-10: the closed loop must keep TAS <= Vmax (1 + 1e-9)


class TwoNormMPC(ComponentwiseMPC):
    """The 2-norm scenario program (5.14): ||xi_i(w^(j))||^2 <= h_i for every scenario j,
    h_i (i = 1..M) squared-distance bounds, cost (5.2).

    Rz does not change a 2-norm, so xi_i(w) = p_i^0(u) - p_R,i + Ts sum_{l<i} w_l. The QP is
    written in the distances r_i = sqrt(h_i) >= 0: cost (5.2) becomes
    sum mu_ud^i u' R u + sum mu_hc mu_hd^(i-1) r_i^2 and the scenario constraints
    ||xi_i(w^(j))|| <= r_i, the same program (h <-> r is a bijection on h >= 0) but with
    supporting planes that do not degenerate: at the current u*, the most violated scenario
    of every step gets the cut n' xi_i(u) <= r_i, n = xi_i(u*)/||xi_i(u*)|| (exact along n,
    valid everywhere). The tangent cuts of the squared norm used before vanish as
    xi_i(u*) -> 0 (gradient 2 xi_i), so the loop crawled and never met its stopping rule
    when the errors were small (calm air: 60 rounds without convergence).

    The loop stops when the cost with the certified bounds r_bar_i = max_j ||xi_i(w^(j))||
    (feasible for every scenario at u*) exceeds the relaxation's (a lower bound) by at most
    CUT_RTOL relative, or every r_bar_i <= r_i + 1 mm, and the Vmax ball (3.34) holds. It
    returns u* and h_i = r_bar_i^2, so every scenario satisfies its bound exactly.
    """

    dense_qp = True  # the tangent cuts are dense rows: piqp's dense solver is faster here

    def __init__(
        self,
        params: AircraftParams,
        horizon: int,
        ts: float,
        weights: TwoNormWeights = SIM1_WEIGHTS,
        path_angle: str = "3.44",
    ) -> None:
        super().__init__(
            params, horizon, ts, MPCWeights(rc=weights.rc, mu_ud=weights.mu_ud), path_angle
        )
        self.w2 = weights
        # cost of h_i in m^2: mu_hc mu_hd^(i-1) per length_unit^2
        self.c_h = weights.mu_hc * weights.mu_hd ** np.arange(self.m) / weights.length_unit_m**2

    def scenario_errors(self, state: Array, u: Array, ref_pos: Array, wind: Array) -> Array:
        """d_ij = p_i^0(u) - p_R,i + Ts sum w^(j): (N, M, 3)."""
        p = self.free_motion(state) + (self.phi @ u).reshape(self.m, 3)
        return (p - ref_pos)[None] + self.ts * np.cumsum(wind, axis=1)

    def _worst(
        self, state: Array, u: Array, ref_pos: Array, wind: Array, wind_rest: Array | None
    ) -> tuple[Array, Array]:
        """max_j ||d_ij(u)|| (M,) and the maximizing error vectors (M, 3); with ``wind_rest``
        steps 2..M take their maximum over those scenarios instead, (5.20)."""
        m = self.m
        d = self.scenario_errors(state, u, ref_pos, wind)
        f = np.einsum("nma,nma->nm", d, d)
        j = np.argmax(f, axis=0)
        dsel = d[j, np.arange(m)]
        if wind_rest is not None:
            d2 = self.scenario_errors(state, u, ref_pos, wind_rest)
            j2 = np.argmax(np.einsum("nma,nma->nm", d2, d2), axis=0)
            dsel[1:] = d2[j2, np.arange(m)][1:]
        return np.linalg.norm(dsel, axis=1), dsel

    def solve(
        self,
        state: Array,
        ref_pos: Array,
        ref_psi: Array,
        wind: Array,
        wind_rest: Array | None = None,
    ) -> MPCResult:
        """(5.14); with ``wind_rest`` the multi-chance (5.20): ``wind`` for the first step,
        ``wind_rest`` for the others."""
        t0 = time.perf_counter()
        m, nu = self.m, 3 * self.m
        n = nu + m
        lim = horizon_rows(state, self.p, m, self.ts, path_angle=self.path_angle)
        rows_g = [np.hstack([lim.G, np.zeros((lim.G.shape[0], m))])]
        rows_h = [lim.h]
        P = np.zeros((n, n))
        P[:nu, :nu] = self.cost_matrix(state[PSI])
        P[nu:, nu:] = np.diag(2 * self.c_h)  # c_i r_i^2 = c_i h_i
        c = np.zeros(n)
        x_l = np.concatenate([np.full(nu, -np.inf), np.zeros(m)])
        phi = self.phi.reshape(m, 3, nu)
        u = np.zeros(nu)
        cuts, iters, status = 0, 0, "solved"
        z = None
        for _ in range(MAX_CUT_ROUNDS):
            rbar, dsel = self._worst(state, u, ref_pos, wind, wind_rest)
            ball = (
                ball_cuts(state, u, self.ts, self.p.v_max_ms, rtol=BALL_RTOL)
                if z is not None
                else None
            )
            if z is not None:
                r = z[nu:]
                j_lb = 0.5 * z @ P @ z
                j_ub = j_lb + self.c_h @ (rbar**2 - r**2)
                gap_ok = j_ub - j_lb <= CUT_RTOL * j_ub
                viol = rbar > r + CUT_ATOL_M
                if ball.G.shape[0] == 0 and (gap_ok or not np.any(viol)):
                    break
                viol &= rbar > r * (1 + 1e-9)  # a cut that the solution already meets adds nothing
            else:
                viol = rbar > 0
            new_g, new_h = [], []
            for i in np.flatnonzero(viol):
                nrm = dsel[i] / rbar[i]
                g_u = nrm @ phi[i]
                row = np.zeros(n)
                row[:nu] = g_u
                row[nu + i] = -1.0
                scale = np.linalg.norm(row)  # unit-norm rows keep the IPM well conditioned
                new_g.append(row / scale)
                new_h.append((g_u @ u - rbar[i]) / scale)
            if new_g:
                rows_g.append(np.array(new_g))
                rows_h.append(np.array(new_h))
            cuts += len(new_g)
            if ball is not None and ball.G.shape[0]:
                rows_g.append(np.hstack([ball.G, np.zeros((ball.G.shape[0], m))]))
                rows_h.append(ball.h)
            res = self._solve_qp(P, c, np.vstack(rows_g), np.concatenate(rows_h), x_l)
            iters += int(res.info.iter)
            if res.info.status != piqp.PIQP_SOLVED:
                status, z = f"piqp: {res.info.status}", None
                break
            z = np.asarray(res.x).copy()
            u = z[:nu]
        else:
            status = "cutting planes did not converge"
        ms = (time.perf_counter() - t0) * 1e3
        if z is None or status != "solved":
            return MPCResult(np.zeros((m, 3)), np.full((m, 1), np.nan), status, ms, cuts, iters)
        return MPCResult(u.reshape(m, 3), (rbar**2).reshape(m, 1), status, ms, cuts, iters)
