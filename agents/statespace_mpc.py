"""The scenario programs of Sec. 5.4 in state-space form on piqp, set up once per aircraft.

The condensed programs of agents.mpc write the positions as affine maps of the stacked inputs:
dense rows, set up anew every call. Here the states are variables, stage by stage
(i = 0..M-1): u_i (3), then e_{i+1} = p_{i+1} - p_R,i+1 (the position error against the
reference, 3), w_{i+1} = v_{i+1} - v_k (the change of the air velocity, 3) and the bounds
h_{i+1} (3 component-wise; 1, the s of the 2-norm form below). The dynamics (3.32) are the
equalities A x = b,

    e_{i+1} - e_i - Ts w_i - Ts^2/2 u_i = Ts v_k - (p_R,i+1 - p_R,i),   w_{i+1} - w_i - Ts u_i = 0,

with e_0 = p_k - p_R,k and w_0 = 0: A is constant, b changes in its position rows. (Absolute
positions and velocities would leave only b's first six entries changing, but then every row
compares numbers of 10^4 m and 250 m/s whose differences are the metres and mm/s the bounds
are about: in error coordinates every row is of the size of what it bounds, which the
solver's relative tolerances need.) Every inequality row has 1-4 non-zeros: the limits of
Sec. 3.3 on u_i and w_i (agents.constraints.step_limits; two-sided rows as h_l <= G x <= h_u,
plain bounds as x_l/x_u, thrust rows divided by the mass), the rows of (5.29) on e_i and h_i,
and pre-allocated slots: for the tangent cuts of the Vmax ball (3.34), and for the scenario
rows of the 2-norm program. The sparsity pattern never changes: values go through a
precomputed index map into one piqp solver, set up once and updated every step and between
cut rounds. An unused slot is a zero row with a finite slack bound; a step that needs more
slots than it has grows them (and the solver is set up again).

Both forms are the same program: on the same inputs they give the same u and h to solver
tolerance (tests/test_statespace_mpc.py compares them over recorded Sim 1 and Sim 2 steps).
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np
import piqp
from numpy.typing import NDArray

from agents.constraints import (
    ball_factors,
    fanned,
    limit_scalars,
    position_map,
    worst_case_speeds,
)
from agents.models import PSI
from agents.mpc import (
    BALL_RTOL,
    MAX_ROUNDS,
    S_UNIT_M2,
    SCENARIO_SEED,
    SIM1_WEIGHTS,
    SIM2_WEIGHTS,
    TWO_NORM_PIQP,
    BallRule,
    MPCResult,
    MPCWeights,
    ScenarioOffsets,
    SeparationRows,
    TwoNormWeights,
    certified_bounds,
    componentwise_bound_costs,
    configure_piqp,
    cost_upper,
    cost_weights,
    norm_rows,
    wind_extremes,
)
from agents.params import AircraftParams
from agents.sparse_pattern import SparsePattern

Array = NDArray[np.float64]
Index = NDArray[np.intp]

KKT_SOLVERS = {
    "sparse_ldlt": piqp.KKTSolver.sparse_ldlt,
    "sparse_ldlt_ineq_cond": piqp.KKTSolver.sparse_ldlt_ineq_cond,
    "sparse_ldlt_eq_cond": piqp.KKTSolver.sparse_ldlt_eq_cond,
    "sparse_ldlt_cond": piqp.KKTSolver.sparse_ldlt_cond,
    "sparse_multistage": piqp.KKTSolver.sparse_multistage,
}
DEFAULT_KKT = "sparse_ldlt_ineq_cond"  # by measurement: bench/bench_mpc.py
# 3 Ruiz equilibration passes instead of piqp's 10 at each step's update: the same iteration
# count on 200 recorded Sim 2 steps (18), 0.1-0.15 ms less per step
STATE_SPACE_PIQP: dict[str, object] = {"preconditioner_iter": 3}
# the fresh setup after a failed solve uses another backend
RETRY_KKT = {"sparse_ldlt_ineq_cond": "sparse_ldlt", "sparse_ldlt": "sparse_ldlt_ineq_cond"}
# The 2-norm program is flat near its optimum (Sim 1: a cost 2e-12 above it moves u_0 by
# 1.6e-6 m/s^2, 6e-6 relative): the duality gap is closed to 1e-13 here, which the state-space
# form reaches on every recorded step (the condensed one, whose objective carries the large
# terms of the free-motion errors, stalls there on a quarter of them and keeps 1e-11).
TWO_NORM_GAP: dict[str, object] = {"eps_duality_gap_abs": 1e-13, "eps_duality_gap_rel": 1e-14}
SHRINK_AFTER = 50  # solves without use before a family's idle slots are given back
UNUSED_SLOT_BOUND = 1.0  # 0 <= 1: an unused slot is a zero row that never binds
# The exact penalty of the separation slack, per metre: above any multiplier a separation row
# can have while it is feasible (the bounds cost at most mu_c = 8 per metre, 29 summed over
# the horizon's mu_d^i), so sigma = 0 whenever the half-spaces can be met. Each row scales it
# by its SeparationRows.penalty (agents.avoidance.slack_penalty: 0.1 and more, still exact).
SEPARATION_PENALTY = 1e4
H_REG = 1e-9  # the condensed program's regularization of h (strictly convex in h)


def _solver(kkt: str, settings: dict[str, object]) -> piqp.SparseSolver:
    s = piqp.SparseSolver()
    configure_piqp(s.settings, {"compute_timings": True, "kkt_solver": KKT_SOLVERS[kkt],
                                **settings})  # fmt: skip
    return s


class CutSlots:
    """Pre-allocated rows on one 3-vector per step (w_i or e_i), ``k`` per step: normals
    (M, k, 3), the coefficient of the step's bound s_i (M, k), right-hand sides (M, k), and how
    many are used per step."""

    def __init__(self, m: int, k: int, k_min: int | None = None) -> None:
        self.k = int(k)
        self.k_min = self.k if k_min is None else int(k_min)  # shrinks no further
        self.normals = np.zeros((m, self.k, 3))
        self.bound = np.zeros((m, self.k))
        self.rhs = np.zeros((m, self.k))
        self.used = np.zeros(m, dtype=np.intp)
        self.peaks: list[int] = []  # the most slots a step used, per solve (recent ones)

    def clear(self) -> None:
        self.normals[:] = 0.0
        self.bound[:] = 0.0
        self.used[:] = 0

    def copy(self, k: int | None = None) -> CutSlots:
        """A copy holding the same rows, with ``k`` slots per step (default: as many)."""
        out = CutSlots(len(self.used), self.k if k is None else k, self.k_min)
        out.peaks = list(self.peaks)
        out.normals[:, : self.k], out.rhs[:, : self.k] = self.normals, self.rhs
        out.bound[:, : self.k] = self.bound
        out.used[:] = self.used
        return out

    def needed(self, steps: Index) -> int:
        """Slots per step needed to add one row at each of ``steps`` (repeats allowed)."""
        if not steps.size:
            return self.k
        return int(np.max(self.used + np.bincount(steps, minlength=len(self.used))))

    def add(
        self, steps: Index, normals: Array, rhs: Array, bound: Array | float = 0.0
    ) -> tuple[Index, Index]:
        """Rows at ``steps`` (repeats fill the next slots of their step in order); returns the
        (step, slot) of each row written."""
        if steps.size < 2 or np.all(np.diff(steps) > 0):  # unique and sorted: the usual case
            st, order = steps, slice(None)
            slot = self.used[st].copy()
        else:
            order = np.argsort(steps, kind="stable")
            st = steps[order]
            slot = self.used[st] + np.arange(len(st)) - np.searchsorted(st, st)
        self.normals[st, slot] = normals[order]
        self.bound[st, slot] = np.broadcast_to(bound, st.shape)[order]
        self.rhs[st, slot] = np.broadcast_to(rhs, st.shape)[order]
        self.used += np.bincount(steps, minlength=len(self.used))
        return st, slot

    def in_use(self) -> NDArray[np.bool_]:
        return np.arange(self.k)[None, :] < self.used[:, None]


class SeparationSlots(CutSlots):
    """CutSlots whose rows also hold a 3-vector on w_i (``normals_w``): the separating
    half-spaces of agents.mpc.SeparationRows, -n . e_i - tau n . w_i - sigma_i <= rhs."""

    def __init__(self, m: int, k: int, k_min: int | None = None) -> None:
        super().__init__(m, k, k_min)
        self.normals_w = np.zeros((m, self.k, 3))
        self.penalty = np.ones((m, self.k))  # each slack's penalty, in SEPARATION_PENALTY

    def clear(self) -> None:
        super().clear()
        self.normals_w[:] = 0.0
        self.penalty[:] = 1.0

    def copy(self, k: int | None = None) -> SeparationSlots:
        out = SeparationSlots(len(self.used), self.k if k is None else k, self.k_min)
        out.peaks = list(self.peaks)
        out.normals[:, : self.k], out.rhs[:, : self.k] = self.normals, self.rhs
        out.bound[:, : self.k], out.normals_w[:, : self.k] = self.bound, self.normals_w
        out.penalty[:, : self.k] = self.penalty
        out.used[:] = self.used
        return out

    def add_rows(
        self, steps: Index, normals: Array, normals_w: Array, rhs: Array, bound: float,
        penalty: Array,
    ) -> tuple[Index, Index]:  # fmt: skip
        st, slot = self.add(steps, normals, rhs, bound)
        # add() wrote the rows in step order: the same order for the w part
        order = np.argsort(steps, kind="stable") if steps.size > 1 else slice(None)
        self.normals_w[st, slot] = normals_w[order]
        self.penalty[st, slot] = penalty[order]
        return st, slot


class _StateSpaceProgram:
    """Layout, limit rows, cut slots, the Vmax-ball loop and the piqp solver of both programs."""

    n_h = 3
    ball_rule = BallRule()

    def __init__(
        self,
        params: AircraftParams,
        horizon: int,
        ts: float,
        *,
        path_angle: str = "3.44",
        hold: str = "linearized",
        kkt_solver: str = DEFAULT_KKT,
        ball_slots: int = 1,
        scenario_slots: int = 0,
        separation_slots: int = 0,
    ) -> None:
        if kkt_solver not in KKT_SOLVERS:
            raise ValueError(f"kkt_solver must be one of {tuple(KKT_SOLVERS)}, got {kkt_solver!r}")
        self.p, self.m, self.ts = params, int(horizon), float(ts)
        self.path_angle, self.hold, self.kkt = path_angle, hold, kkt_solver
        self.stage = 9 + self.n_h
        self.retries = 0  # fresh setups on the other backend after a failed solve
        self.setups = 0
        self.settings: dict[str, object] = dict(STATE_SPACE_PIQP)  # further piqp settings
        self.retry_reason = ""
        self._seed_u: Array | None = None
        self._solver: piqp.SparseSolver | None = None
        self._reuse = False  # the solver's preconditioner_reuse_on_update
        self._c_written = False  # the cost c changed since the solver last had it
        self._inputs: tuple = ()
        self._solver_s = 0.0  # wall time in piqp's update/setup and solve, this solve
        self.v_max = np.full(self.m, float(params.v_max_ms))
        self.slots = {"ball": CutSlots(self.m, ball_slots)}
        if scenario_slots:
            self.slots["scenario"] = CutSlots(self.m, scenario_slots)
        if separation_slots:
            self.slots["separation"] = SeparationSlots(self.m, separation_slots)
        self._a_matrix = None
        self._b = np.zeros(6 * self.m)
        self._b_pos = self._b.reshape(self.m, 6)[:, 0:3]  # (M, 3) view: the position rows
        self._mu_u2 = 2 * self.mu_u[:, None]
        self._pos_map = position_map(self.m, self.ts)  # p_1..p_M = p_k + i Ts v_k + Phi u
        self._i_ts = self.ts * np.arange(1, self.m + 1)
        self._build()

    # --- layout --------------------------------------------------------------------------
    def col_u(self, i: Array | int) -> Index:
        """Columns of u_i, i = 0..M-1: (..., 3)."""
        return self.stage * np.asarray(i)[..., None] + np.arange(3)

    def col_e(self, i: Array | int) -> Index:
        """Columns of e_i = p_i - p_R,i, i = 1..M."""
        return self.stage * (np.asarray(i)[..., None] - 1) + 3 + np.arange(3)

    def col_w(self, i: Array | int) -> Index:
        """Columns of w_i = v_i - v_k, i = 1..M."""
        return self.stage * (np.asarray(i)[..., None] - 1) + 6 + np.arange(3)

    def col_h(self, i: Array | int) -> Index:
        """Columns of h_i, i = 1..M: (..., n_h)."""
        return self.stage * (np.asarray(i)[..., None] - 1) + 9 + np.arange(self.n_h)

    @property
    def n(self) -> int:
        """The variables: the M stages, then the separation slacks."""
        return self.stage * self.m + self.n_sigma

    @property
    def n_sigma(self) -> int:
        """The separation slacks: one per separation slot (row) of each step, after the
        stages, so that a half-space that cannot be met leaves the others' rows hard."""
        s = self.slots.get("separation")
        return 0 if s is None else self.m * s.k

    def col_sigma(self, i: Array | int) -> Index:
        """Columns of the separation slacks sigma_i, i = 1..M, one per slot: (..., K)."""
        k = self.slots["separation"].k
        return self.stage * self.m + k * (np.asarray(i)[..., None] - 1) + np.arange(k)

    def _equalities(self):  # noqa: ANN202
        """A of (3.32) in error coordinates: constant."""
        m, ts = self.m, self.ts
        pat = SparsePattern(6 * m, self.n)
        i = np.arange(m)
        r_e, r_w = 6 * i[:, None] + np.arange(3), 6 * i[:, None] + 3 + np.arange(3)
        blocks = [
            (r_e, self.col_e(i + 1), 1.0),
            (r_e, self.col_u(i), -0.5 * ts**2),
            (r_w, self.col_w(i + 1), 1.0),
            (r_w, self.col_u(i), -ts),
            (r_e[1:], self.col_e(i[1:]), -1.0),
            (r_e[1:], self.col_w(i[1:]), -ts),
            (r_w[1:], self.col_w(i[1:]), -1.0),
        ]
        ids = [pat.add(r, c) for r, c, _ in blocks]
        a = pat.build()
        for k, (_, _, val) in zip(ids, blocks, strict=True):
            pat.data[pat.index[k]] = val
        return a

    def _extra_rows(self, row0: int) -> int:
        """Reserve the program's own rows from ``row0``; returns their count."""
        return 0

    def _register_extra(self, g: SparsePattern, pp: SparsePattern) -> None:
        """Register the entries of the program's own rows (G) and cost (P)."""

    def _build(self) -> None:
        """The patterns of P and G with the current slot counts, the bound vectors, and the
        values that never change; the solver is set up again at the next solve."""
        m = self.m
        if self._a_matrix is None or self._a_matrix.shape[1] != self.n:
            self._a_matrix = self._equalities()  # its columns follow the slack count
        i0, i1 = np.arange(m), np.arange(1, m + 1)
        nb = 2 if self.p.model == "complex" else 1
        cu, cw, ce, ch = self.col_u(i0), self.col_w(i1), self.col_e(i1), self.col_h(i1)
        rows = 0

        def block(*shape: int) -> Index:
            nonlocal rows
            r = rows + np.arange(int(np.prod(shape))).reshape(shape)
            rows += r.size
            return r

        self._r_acc = block(m)
        self._r_bank = block(nb, m)
        self._r_thr = block(m)
        self._r_vmin = block(m)
        self._r_slot = {name: block(m, s.k) for name, s in self.slots.items()}
        rows += self._extra_rows(rows)
        g = SparsePattern(rows, self.n)
        pp = SparsePattern(self.n, self.n)
        self._tri = np.triu_indices(3)
        self._p_u = pp.add(cu[:, self._tri[0]], cu[:, self._tri[1]])  # (M, 6) upper triangles
        self._p_h = pp.add(ch, ch)  # (M, n_h)
        self._g_acc = g.add(self._r_acc[:, None], cu)  # (M, 3)
        self._g_bank = g.add(self._r_bank[:, :, None], cu[None])  # (nb, M, 3)
        self._g_thr_u = g.add(self._r_thr[:, None], cu)  # (M, 3)
        self._g_thr_w = g.add(self._r_thr[1:], cw[:-1, 2])  # (M-1,): x6_i, i = 1..M-1
        self._g_vmin = g.add(self._r_vmin[:, None], cw)  # (M, 3)
        on = {"ball": cw, "scenario": ce, "separation": ce}
        # per family: the 3-vector entries (M, K, 3), the bound's (M, K): s_i of the scenario
        # rows, sigma_i of the separation rows, and the separation rows' entries on w_i
        bound_col = {"scenario": ch[:, :1]}
        if self.n_sigma:
            bound_col["separation"] = self.col_sigma(i1)
        self._g_slot = {
            name: (
                g.add(r[:, :, None], on[name][:, None, :]),
                g.add(r, bound_col[name]) if name in bound_col else None,
                g.add(r[:, :, None], cw[:, None, :]) if name == "separation" else None,
            )
            for name, r in self._r_slot.items()
        }
        self._register_extra(g, pp)
        pp.build()
        g.build()
        self._pat_p, self._pat_g = pp, g
        # the limit entries of G take their values from a compact vector (d, bank rows, g/V_k)
        # through one index map; the limit rows are the first n_lim rows
        idx = g.index
        n_vals = 3 + 3 * nb + 1
        src_d = np.broadcast_to(np.arange(3), (m, 3))
        src_bank = np.broadcast_to(3 + np.arange(3 * nb).reshape(nb, 1, 3), (nb, m, 3))
        self._lim_pos = np.concatenate([
            idx[self._g_acc].ravel(), idx[self._g_bank].ravel(), idx[self._g_thr_u].ravel(),
            idx[self._g_thr_w].ravel(), idx[self._g_vmin].ravel(),
        ])  # fmt: skip
        self._lim_src = np.concatenate([
            src_d.ravel(), src_bank.ravel(), src_d.ravel(), np.full(m - 1, n_vals - 1),
            src_d.ravel(),
        ])  # fmt: skip
        self._n_lim = int(self._r_vmin[-1]) + 1
        assert self._r_acc[0] == 0 and self._n_lim == (3 + nb) * m  # contiguous, in order
        self._lim_vals = np.empty(n_vals)
        # the limit rows' segments of h (slices: the blocks are contiguous, in order)
        self._sl_acc = slice(0, m)
        self._sl_bank = slice(m, (1 + nb) * m)
        self._sl_thr = slice((1 + nb) * m, (2 + nb) * m)
        self._sl_vmin = slice((2 + nb) * m, (3 + nb) * m)
        self._cu_z, self._cw_z = cu[:, 2].copy(), cw[:, 2].copy()
        self._cu_flat = cu.ravel()
        self._p_u_pos = pp.index[self._p_u]  # (M, 6)
        self._p_u_vals = np.empty((m, 6))
        # the slots' entries of G (every one, to clear them) and their rows (contiguous)
        self._slot_idx = {name: tuple(None if b is None else idx[b] for b in self._g_slot[name])
                          for name in self.slots}  # fmt: skip
        self._slot_pos = {
            name: np.concatenate([b.ravel() for b in ids if b is not None])
            for name, ids in self._slot_idx.items()
        }
        self._slot_rows = {
            name: slice(int(r.flat[0]), int(r.flat[-1]) + 1) for name, r in self._r_slot.items()
        }
        self.h_l = np.full(rows, -np.inf)
        self.h_u = np.full(rows, UNUSED_SLOT_BOUND)
        self.x_l = np.full(self.n, -np.inf)
        self.x_u = np.full(self.n, np.inf)
        self._c = np.zeros(self.n)
        if self.n_sigma:  # sigma_i >= 0 at the exact-penalty cost (each row's)
            self._c[self.col_sigma(i1)] = SEPARATION_PENALTY * self.slots["separation"].penalty
            self.x_l[self.col_sigma(i1)] = 0.0
        # views of the limit rows' bounds written every step
        self._hl_bank = self.h_l[self._sl_bank].reshape(nb, m)
        self._hu_bank = self.h_u[self._sl_bank].reshape(nb, m)
        self._hl_thr, self._hu_thr = self.h_l[self._sl_thr], self.h_u[self._sl_thr]
        self._hl_vmin = self.h_l[self._sl_vmin]
        w_z = int(self._cw_z[0])  # x_l, x_u of w_z,i: strided views
        end = self.stage * m  # the stages (the separation slacks come after them)
        self._xl_wz = self.x_l[w_z : end : self.stage]
        self._xu_wz = self.x_u[w_z : end : self.stage]
        assert len(self._xl_wz) == m and np.shares_memory(self._xl_wz, self.x_l)
        self._written: dict[str, object] = {}  # the values of rarely changing entries written
        self._slots_written = True  # a slot row may be in use (or the slots not yet cleared)
        self._after_build()
        self._fill_constant()
        self._solver = None

    def _after_build(self) -> None:
        """Index maps and views of the program's own rows (after every build)."""

    def _fill_constant(self) -> None:
        """Values that never change with the state (after every build)."""

    def _grow(self, name: str, k: int) -> None:
        """``k`` slots per step for one family: rebuild, refill this step's values, keep the
        rows already made."""
        kept = {f: s.copy() for f, s in self.slots.items()}
        kept[name] = kept[name].copy(k)
        self.slots = {f: s.copy() for f, s in kept.items()}
        self._build()
        self._fill(*self._inputs)  # clears the slots
        self.slots = kept
        self._write_slots()

    def _shrink_idle_slots(self) -> None:
        """Halve a family's slots once no step has used more than a quarter of them for
        SHRINK_AFTER solves: unused slots are zero rows, yet each costs the solver (Sim 2, 20
        steps: 8 slots per step take 50 us per iteration, 2 take 43). Set up again after."""
        for name, s in self.slots.items():
            s.peaks.append(int(s.used.max()))
            del s.peaks[:-SHRINK_AFTER]
            if s.k > s.k_min and len(s.peaks) == SHRINK_AFTER and max(s.peaks) <= s.k // 4:
                self.slots[name] = type(s)(self.m, max(s.k // 2, s.k_min), s.k_min)
                self._build()

    # --- values --------------------------------------------------------------------------
    def _fill(self, *inputs: object) -> None:
        """Every value that depends on this step's inputs (the slots cleared)."""
        raise NotImplementedError

    def _fill_limits(self, state: Array, ref_pos: Array, rc: tuple[float, float, float]) -> None:
        """The rows of Sec. 3.3 at ``state``, the bounds, b and the input cost. The limits are
        the same at every horizon step but the first (agents.constraints.limit_scalars: the
        values of step_limits without its arrays): written straight into the bounds."""
        sc = limit_scalars(state, self.p, self.ts, self.path_angle, self.hold)
        ts, v_k = self.ts, sc.v_k
        vals = self._lim_vals  # (d, bank rows, g/V_k): d is vals[0:3]
        vals[:] = (*sc.d, *[a for r in sc.bank_rows for a in r], sc.thrust_v)
        self._pat_g.data[self._lim_pos] = vals[self._lim_src]
        vk = v_k * vals[0:3]  # x4..x6 of (3.3)/(3.15)
        self._v_k = vk
        vk2 = float(vk[2])
        hm = sc.margin
        v_max0 = self.p.v_max_ms if hm is None else self.p.v_max_ms - hm.dv
        written = self._written
        if written.get("v_max0") != v_max0:  # the ball's radii and the cut thresholds
            written["v_max0"] = v_max0
            self.v_max = np.full(self.m, float(self.p.v_max_ms))
            self.v_max[0] = v_max0
            rule = self.ball_rule
            self._ball_thr = self.v_max * ball_factors(self.m, rule.rtol, rule.rtol_rest)
            if rule.seed:
                self._seed_thr = self.v_max * ball_factors(self.m, rule.seed_cuts_rtol)
        h_l, h_u, x_l, x_u = self.h_l, self.h_u, self.x_l, self.x_u
        a_l, a_z = float(self.p.a_l_ms2), float(self.p.a_z_ms2)
        if written.get("a") != (a_l, a_z):  # the same at every state
            written["a"] = (a_l, a_z)
            h_l[self._sl_acc], h_u[self._sl_acc] = -a_l, a_l
            h_u[self._sl_vmin] = np.inf
            x_l[self._cu_z], x_u[self._cu_z] = -a_z, a_z
        for lo_row, hi_row, lo, hi in zip(
            self._hl_bank, self._hu_bank, sc.bank_lo, sc.bank_hi, strict=True
        ):
            if lo_row[0] != lo:  # (3.48)'s is -inf at every state
                lo_row.fill(lo)
            hi_row.fill(hi)
        x6k = sc.thrust_v * vk2  # x6_i = x6_k + w_z,i, i >= 1 (x6_0 = x6_k, the same value)
        self._hl_thr.fill(sc.thrust_lo - x6k)
        self._hu_thr.fill(sc.thrust_hi - x6k)
        v_min, vb0, s_lo, s_hi = float(self.p.v_min_ms), sc.vb0, sc.s_lo, sc.s_hi
        dvk = float(vals[0:3] @ vk)
        self._hl_vmin.fill(v_min - dvk)
        xl_wz, xu_wz = self._xl_wz, self._xu_wz
        if self.path_angle == "3.43":  # V^{wc-}_{k+i} along the horizon
            vb = worst_case_speeds(v_k, self.m, ts, self.p)[0][1:]
            np.subtract(vb * s_lo, vk2, out=xl_wz)
            np.subtract(vb * s_hi, vk2, out=xu_wz)
        else:
            xl_wz.fill(vb0 * s_lo - vk2)
            xu_wz.fill(vb0 * s_hi - vk2)
        if hm is not None:  # step 1 tightened by the drift of the held inputs
            self._hl_vmin[0] = (v_min + hm.dv) - dvk
            xl_wz[0] = ((vb0 - hm.dv) * s_lo + hm.dx6) - vk2
            xu_wz[0] = ((vb0 - hm.dv) * s_hi - hm.dx6) - vk2
        b = self._b_pos  # the position rows of b; the velocity rows stay 0
        tv = ts * vk
        np.subtract(ref_pos[:-1], ref_pos[1:], out=b[1:])
        b[1:] += tv
        b[0] = state[0:3] + tv - ref_pos[0]
        if written.get("rc") != rc:  # the cost's weights, once per program
            written["rc"], written["cost_w"] = rc, cost_weights(self.p, rc)
        # 2 mu_ud^i R(psi_k) (5.23), upper triangles
        np.multiply(self._mu_u2, cost_upper(written["cost_w"], float(state[PSI])),
                    out=self._p_u_vals)  # fmt: skip
        self._pat_p.data[self._p_u_pos] = self._p_u_vals
        self._clear_slots()

    def _clear_slots(self) -> None:
        """Empty every slot: the rows used last step become zero rows with slack bounds (when
        a slot was written since the last clear)."""
        if not self._slots_written:
            return
        data = self._pat_g.data
        for name, s in self.slots.items():
            data[self._slot_pos[name]] = 0.0
            self.h_u[self._slot_rows[name]] = UNUSED_SLOT_BOUND
            s.clear()
        self._slots_written = False

    def _write_slots(self) -> None:
        self._slots_written = True
        data, g = self._pat_g.data, self._pat_g.index
        for name, s in self.slots.items():
            g_n, g_b, g_w = self._g_slot[name]
            data[g[g_n]] = s.normals
            if g_b is not None:
                data[g[g_b]] = s.bound
            if g_w is not None:
                data[g[g_w]] = s.normals_w
            self.h_u[self._r_slot[name]] = np.where(s.in_use(), s.rhs, UNUSED_SLOT_BOUND)

    def _add_rows(
        self, name: str, steps: Index, normals: Array, rhs: Array, bound: Array | float = 0.0
    ) -> None:
        """Rows at 0-based ``steps`` (step i is e_{i+1}, w_{i+1}) into free slots; a family
        without room grows to the next power of two per step (and is set up again). Only the
        new rows' values are written."""
        s = self.slots[name]
        need = s.needed(steps)
        if need > s.k:
            self._grow(name, int(2 ** np.ceil(np.log2(need))))
            s = self.slots[name]
        step_, slot = s.add(steps, normals, rhs, bound)
        self._write_rows(name, step_, slot)

    def _write_rows(self, name: str, step_: Index, slot: Index) -> None:
        """Write the values of the given slots of one family into G and h_u."""
        self._slots_written = True
        s = self.slots[name]
        i_n, i_b, i_w = self._slot_idx[name]
        data = self._pat_g.data
        data[i_n[step_, slot]] = s.normals[step_, slot]
        if i_b is not None:
            data[i_b[step_, slot]] = s.bound[step_, slot]
        if i_w is not None:
            data[i_w[step_, slot]] = s.normals_w[step_, slot]
        self.h_u[self._r_slot[name][step_, slot]] = s.rhs[step_, slot]

    def _add_separation(self, rows: SeparationRows, ref_pos: Array, wind: Array,
                        wind_rest: Array | None) -> None:  # fmt: skip
        """The separating half-spaces ``rows`` for every wind scenario j, row-wise worst case
        as the rows of (5.29): n . (p_R,i + e_i + W_i^(j) + tau (v_k + w_i + w_{i-1}^(j))) >=
        offset - sigma_i, i.e. -n . e_i - tau n . w_i - sigma_i <= n . p_R,i + tau n . v_k +
        min_j n . (W_i^(j) + tau w_{i-1}^(j)) - offset (W_i^(j) = Ts sum_{l<i} w_l^(j); the
        straight continuation beyond the horizon keeps the last step's scenario wind)."""
        if not len(rows.steps):
            return
        if "separation" not in self.slots:
            raise ValueError("this program was set up without separation rows")
        st, tau, n = rows.steps, rows.tau, rows.normals

        def worst(w: Array, sel: NDArray[np.bool_]) -> Array:  # min_j n . (W_i + tau w_i-1)
            off = self.ts * np.cumsum(w, axis=1)[:, st[sel]] + tau[sel, None] * w[:, st[sel]]
            return np.einsum("nrc,rc->nr", off, n[sel]).min(axis=0)

        worst_j = np.empty(len(st))
        first = st == 0 if wind_rest is not None else np.ones(len(st), dtype=bool)
        worst_j[first] = worst(wind, first)
        if not first.all():  # the multi-chance (5.27): steps 2..M take the other scenarios
            worst_j[~first] = worst(wind_rest, ~first)
        rhs = np.einsum("rc,rc->r", n, ref_pos[st] + tau[:, None] * self._v_k) + worst_j
        rhs -= rows.offsets
        s = self.slots["separation"]
        need = s.needed(st)
        if need > s.k:
            self._grow("separation", int(2 ** np.ceil(np.log2(need))))
            s = self.slots["separation"]
        step_, slot = s.add_rows(st, -n, -tau[:, None] * n, rhs, -1.0, rows.penalty)
        self._write_rows("separation", step_, slot)
        cols = self.col_sigma(step_ + 1)[np.arange(len(step_)), slot]
        self._c[cols] = SEPARATION_PENALTY * s.penalty[step_, slot]
        self._c_written = True
        # each row's slack column in the order of ``rows`` (add() wrote them in step order)
        self._sep_cols = np.empty_like(cols)
        self._sep_cols[np.argsort(st, kind="stable")] = cols

    def _add_ball_cuts(self, steps: Index, normals: Array) -> None:
        """n . (v_k + w_i) <= (1 - inset) Vmax_i: the tangent cuts of (3.34) (BallRule). The
        steps are unique and sorted: where they fit, the slots are filled directly."""
        rhs = self.v_max[steps] * (1.0 - self.ball_rule.inset) - normals @ self._v_k
        s = self.slots["ball"]
        slot = s.used[steps]
        if slot.max() >= s.k:
            self._add_rows("ball", steps, normals, rhs)
            return
        self._slots_written = True
        s.normals[steps, slot], s.rhs[steps, slot] = normals, rhs
        s.used[steps] += 1
        self._pat_g.data[self._slot_idx["ball"][0][steps, slot]] = normals
        self.h_u[self._r_slot["ball"][steps, slot]] = rhs

    def velocities(self, state: Array, u: Array) -> Array:
        """v_1..v_M (M, 3) of the linear model (3.32) from the stacked u (3M,) (the velocity
        part of agents.discrete.predict; v_k of this step's fill)."""
        return self._v_k + self.ts * np.cumsum(u.reshape(self.m, 3), axis=0)

    def errors(self, state: Array, u: Array, ref_pos: Array) -> Array:
        """e_1..e_M (M, 3) of the linear model (3.32) from the stacked u (3M,): p_k + i Ts v_k
        + Phi u - p_R,i (v_k of this step's fill)."""
        e = state[0:3] + self._i_ts[:, None] * self._v_k
        e += (self._pos_map @ u).reshape(self.m, 3)
        e -= ref_pos
        return e

    # --- piqp ----------------------------------------------------------------------------
    def _run(self, cuts_only: bool = False) -> tuple[Array | None, int, float, str]:
        """Update (or set up) and solve; after a non-solved status, one fresh setup on the
        other backend. ``cuts_only``: only slot rows changed since the last solve (G, h_u).
        Returns (x or None, iterations, piqp solve ms, status)."""
        t_call = time.perf_counter()
        try:
            return self._attempts(cuts_only)
        finally:
            self._solver_s += time.perf_counter() - t_call

    def _reuse_scaling(self, reuse: bool) -> None:
        """piqp's preconditioner_reuse_on_update, set only when it changes (a setting write
        through the binding costs as much as a small update)."""
        if self._reuse != reuse:
            self._solver.settings.preconditioner_reuse_on_update = reuse
            self._reuse = reuse

    def _attempts(self, cuts_only: bool) -> tuple[Array | None, int, float, str]:
        """The body of :meth:`_run`."""
        iters, piqp_ms, status = 0, 0.0, ""
        for attempt in range(2):
            if self._solver is None or attempt == 1:
                kkt = self.kkt if attempt == 0 else RETRY_KKT.get(self.kkt, "sparse_ldlt")
                self._solver = _solver(kkt, self.settings)
                self._solver.setup(
                    P=self._pat_p.matrix, c=self._c, A=self._a_matrix, b=self._b,
                    G=self._pat_g.matrix, h_l=self.h_l, h_u=self.h_u, x_l=self.x_l,
                    x_u=self.x_u,
                )  # fmt: skip
                self.setups += 1
                self._reuse = bool(self._solver.settings.preconditioner_reuse_on_update)
            else:
                # cuts only (a few rows more): keep this step's row scaling
                self._reuse_scaling(cuts_only)
                if cuts_only:
                    self._solver.update(G=self._pat_g.matrix, h_u=self.h_u)
                else:
                    c = {"c": self._c} if self._c_written else {}
                    self._solver.update(
                        P=self._pat_p.matrix, b=self._b, G=self._pat_g.matrix, **c,
                        h_l=self.h_l, h_u=self.h_u, x_l=self.x_l, x_u=self.x_u,
                    )  # fmt: skip
            self._c_written = False
            st = self._solver.solve()
            result = self._solver.result
            info = result.info
            iters += info.iter
            piqp_ms += 1e3 * info.solve_time
            if st == piqp.PIQP_SOLVED:
                # a read-only view of the solver's result: valid until its next solve
                return result.x, iters, piqp_ms, "solved"
            status = f"piqp: {st}"
            if attempt == 0:
                self.retries += 1
                self.retry_reason = f"{status} on {self.kkt}"
        self._solver = None  # a fresh setup next time
        return None, iters, piqp_ms, status

    def _solve_rounds(
        self, state: Array, more: Callable[[Array], int] | None = None
    ) -> tuple[Array | None, Array | None, str, dict[str, float]]:
        """Solve, then add rows and solve again until none is needed: tangent cuts of (3.34)
        where a predicted velocity leaves the ball (the rule of agents.mpc.BallRule, the same
        in both forms), and what ``more(x)`` adds (it returns how many rows). Returns (x, its
        stacked u (3M,), status, counts); x and u None when unsolved."""
        rule = self.ball_rule
        cuts, iters, piqp_ms = 0, 0, 0.0
        status, x, u = "solved", None, None
        retries0 = self.retries
        self._solver_s = 0.0
        cu = self._cu_flat
        if rule.seed and self._seed_u is not None:  # the last solution, shifted, fanned out
            steps, nrm = self._ball_steps(self._seed_u, self._seed_thr, None)
            if steps.size:
                for normals in fanned(nrm, rule.fan):
                    cuts += steps.size
                    self._add_ball_cuts(steps, normals)
        for r in range(MAX_ROUNDS):
            x, it, ms, status = self._run(cuts_only=r > 0)
            iters, piqp_ms = iters + it, piqp_ms + ms
            if x is None:
                break
            u = x[cu]
            steps, nrm = self._ball_steps(u, self._ball_thr, rule.near)
            added = steps.size + (more(x) if more is not None else 0)
            if not added:
                break
            cuts += added
            if steps.size:
                self._add_ball_cuts(steps, nrm)
        else:
            status, x = "cuts did not converge", None
        if x is None:
            self._seed_u = u = None
        else:
            self._seed_u = np.concatenate((u[3:], u[-3:]))
        self._shrink_idle_slots()
        counts = {"cuts": float(cuts), "iterations": float(iters), "piqp_ms": piqp_ms,
                  "solver_ms": 1e3 * self._solver_s,
                  "retries": float(self.retries - retries0)}  # fmt: skip
        return x, u, status, counts

    def _ball_steps(self, u: Array, thr: Array, near: float | None) -> tuple[Index, Array | None]:
        """:func:`agents.constraints.ball_cut_steps` at the velocities of the stacked u, with
        the thresholds ``thr`` = v_max (1 + rtol) of this step (written at the fill)."""
        v = np.add.accumulate(u.reshape(self.m, 3), axis=0)  # as velocities() (cumsum), in place
        v *= self.ts
        v += self._v_k
        speed = np.sqrt(np.einsum("ma,ma->m", v, v))
        bad = (speed > thr).nonzero()[0]
        if not bad.size:
            return bad, None
        if near is not None:
            bad = (speed > near * self.v_max).nonzero()[0]
        return bad, v[bad] / speed[bad, None]

    def _with_slack(
        self, res: MPCResult, x: Array | None, separation: SeparationRows | None
    ) -> MPCResult:
        """``res`` with extra["separation_slack_m"]: the largest sigma_i of the solution (0
        where separation is met in every scenario), and extra["separation_slack_rows"]: each
        row's, in the order of ``separation``, when separation rows were asked."""
        if separation is not None and len(separation.steps) and x is not None:
            sig = np.asarray(x)[self.col_sigma(np.arange(1, self.m + 1))]
            res.extra["separation_slack_m"] = max(float(sig.max()), 0.0)
            res.extra["separation_slack_rows"] = np.maximum(np.asarray(x)[self._sep_cols], 0.0)
        return res

    def _result(
        self, t0: float, u: Array | None, status: str, counts: dict[str, float], h: Array
    ) -> MPCResult:
        m = self.m
        extra = {k: counts[k] for k in ("piqp_ms", "solver_ms", "retries")}
        cuts, iters = int(counts["cuts"]), int(counts["iterations"])
        if u is None:
            u, h = np.zeros((m, 3)), np.full((m, self.n_h), np.nan)
        else:
            u = u.reshape(m, 3)
        ms = (time.perf_counter() - t0) * 1e3
        return MPCResult(u, h, status, ms, cuts=cuts, iterations=iters, extra=extra)


class StateSpaceComponentwiseMPC(_StateSpaceProgram):
    """The component-wise program (5.25)/(5.29) (and the multi-chance (5.27)) in state-space
    form; the same interface and results as agents.mpc.ComponentwiseMPC."""

    n_h = 3

    def __init__(
        self,
        params: AircraftParams,
        horizon: int,
        ts: float,
        weights: MPCWeights = SIM2_WEIGHTS,
        *,
        path_angle: str = "3.44",
        hold: str = "linearized",
        kkt_solver: str = DEFAULT_KKT,
        separation_slots: int = 0,
    ) -> None:
        self.w = weights
        m = int(horizon)
        self.c_h = componentwise_bound_costs(weights, m)  # (M, 3)
        self.mu_u = weights.mu_ud ** np.arange(m)
        super().__init__(params, horizon, ts, path_angle=path_angle, hold=hold,
                         kkt_solver=kkt_solver, separation_slots=separation_slots)  # fmt: skip

    def _extra_rows(self, row0: int) -> int:
        # (5.29): per step i and component c = L, l, v a +row and a -row
        self._r_pos = row0 + np.arange(6 * self.m).reshape(self.m, 3, 2)
        return 6 * self.m

    def _register_extra(self, g: SparsePattern, pp: SparsePattern) -> None:
        i1 = np.arange(1, self.m + 1)
        ce, ch = self.col_e(i1), self.col_h(i1)
        r = self._r_pos
        # L and l rows on (e_x, e_y) (M, 2, 2 signs, 2 cols), v rows on e_z, -1 on h_c
        self._g_pos_xy = g.add(r[:, 0:2, :, None], ce[:, None, None, 0:2])
        self._g_pos_z = g.add(r[:, 2, :], ce[:, 2:3])
        self._g_pos_h = g.add(r, ch[:, :, None])

    def _after_build(self) -> None:
        # the entries of the L and l rows (M, L/l, sign, x/y) by value: (c, -c, s, -s) x 2 x M
        gi = self._pat_g.index[self._g_pos_xy]
        self._pos_xy = np.stack([
            np.stack([gi[:, 0, 0, 0], gi[:, 1, 0, 1]]), np.stack([gi[:, 0, 1, 0], gi[:, 1, 1, 1]]),
            np.stack([gi[:, 0, 0, 1], gi[:, 1, 1, 0]]), np.stack([gi[:, 0, 1, 1], gi[:, 1, 0, 0]]),
        ])  # fmt: skip
        # h_u of the +rows and of the -rows, (M, 3) views
        row0 = int(self._r_pos[0, 0, 0])
        rows = self.h_u[row0 : row0 + 6 * self.m]
        self._hu_pos = (rows[0::2].reshape(self.m, 3), rows[1::2].reshape(self.m, 3))
        assert all(np.shares_memory(v, self.h_u) for v in self._hu_pos)

    def _fill_constant(self) -> None:
        data, g = self._pat_g.data, self._pat_g.index
        data[g[self._g_pos_z]] = np.array([1.0, -1.0])
        data[g[self._g_pos_h]] = -1.0
        self._pat_p.data[self._pat_p.index[self._p_h]] = H_REG
        ch = self.col_h(np.arange(1, self.m + 1))
        self._c[ch] = self.c_h
        self.x_l[ch] = 0.0  # h >= 0

    def _fill(
        self, state: Array, ref_pos: Array, ref_psi: Array, wind: Array, wind_rest: Array | None
    ) -> None:
        """Limits, cost and (5.29): +-Rz(psi_R,i) e_i - h_i <= -max_j W_i^(j) (and min_j),
        W_i^(j) = Rz Ts sum_{l<i} w_l^(j)."""
        self._fill_limits(state, ref_pos, self.w.rc)
        cs = np.empty((4, self.m))  # c, -c, s, -s
        c, s = np.cos(ref_psi, out=cs[0]), np.sin(ref_psi, out=cs[2])
        np.negative(c, out=cs[1])
        np.negative(s, out=cs[3])
        wmax, wmin = wind_extremes(self.ts, wind, wind_rest, c, s)
        self._pos_terms = (c, s, wmax, wmin)
        # the rows of +-Rz(psi_R,i) on (e_x, e_y): each entry is one of c, -c, s, -s
        self._pat_g.data[self._pos_xy] = cs[:, None, :]
        np.negative(wmax, out=self._hu_pos[0])
        self._hu_pos[1][:] = wmin

    def solve(
        self,
        state: Array,
        ref_pos: Array,
        ref_psi: Array,
        wind: Array,
        wind_rest: Array | None = None,
        separation: SeparationRows | None = None,
    ) -> MPCResult:
        """(5.25)/(5.29); with ``separation`` also its separating half-spaces, soft."""
        t0 = time.perf_counter()
        self._inputs = (state, ref_pos, ref_psi, wind, wind_rest)
        self._fill(*self._inputs)
        if separation is not None:
            self._add_separation(separation, ref_pos, wind, wind_rest)
        x, u, status, counts = self._solve_rounds(state)
        h = None
        if u is not None:
            h = certified_bounds(self.errors(state, u, ref_pos), *self._pos_terms)
        return self._with_slack(self._result(t0, u, status, counts, h), x, separation)


class StateSpaceTwoNormMPC(_StateSpaceProgram):
    """The 2-norm program (5.14) (and the multi-chance (5.20)) in state-space form, exact (see
    agents.mpc.TwoNormMPC for the reformulation): cost c_i (||e_i||^2 + s_i), and per step the
    rows 2 cw_ij . e_i - s_i <= -|cw_ij|^2 of the scenarios that can bind, in slots."""

    n_h = 1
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
        kkt_solver: str = DEFAULT_KKT,
        scenario_slots: int = 2 * SCENARIO_SEED,
        separation_slots: int = 0,
    ) -> None:
        self.w2 = weights
        m = int(horizon)
        self.c_h = weights.bound_costs(m)
        self.mu_u = weights.mu_ud ** np.arange(m)
        super().__init__(params, horizon, ts, path_angle=path_angle, hold=hold,
                         kkt_solver=kkt_solver, scenario_slots=scenario_slots,
                         separation_slots=separation_slots)  # fmt: skip
        self.settings.update({**TWO_NORM_PIQP, **TWO_NORM_GAP})

    def _register_extra(self, g: SparsePattern, pp: SparsePattern) -> None:
        ce = self.col_e(np.arange(1, self.m + 1))
        self._p_e = pp.add(ce, ce)  # (M, 3): c_i ||e_i||^2

    def _fill_constant(self) -> None:
        # s_i: linear cost and bounded below by its rows; a regularization of s, unlike that of
        # the component-wise h, would move the optimum (s ~ 1e3 m^2 against c_i ~ 1e-5)
        self._pat_p.data[self._pat_p.index[self._p_e]] = 2 * self.c_h[:, None]
        self._c[self.col_h(np.arange(1, self.m + 1))[:, 0]] = S_UNIT_M2 * self.c_h

    def _fill(
        self, state: Array, ref_pos: Array, ref_psi: Array, wind: Array, wind_rest: Array | None
    ) -> None:
        self._fill_limits(state, ref_pos, self.w2.rc)
        self._scen = ScenarioOffsets(self.ts, wind, wind_rest)
        steps, j = self._scen.seed()
        self._add_scenarios(steps, self._scen.at(steps, j))

    def _add_scenarios(self, steps: Index, offsets: Array) -> None:
        """The rows of the scenario offsets (k, 3) at 0-based ``steps`` (k,)."""
        nrm, bound, rhs = norm_rows(offsets)
        self._add_rows("scenario", steps, nrm, rhs, S_UNIT_M2 * bound)

    def _errors(self, x: Array) -> Array:
        """e_1..e_M (M, 3) of the solution's u by the linear model (3.32)."""
        return self.errors(self._inputs[0], x[self._cu_flat], self._inputs[1])

    def _more_scenarios(self, x: Array) -> int:
        """The rows of the scenarios the solution's bounds leave out (the worst per step)."""
        e = self._errors(x)
        h = np.einsum("ma,ma->m", e, e) + S_UNIT_M2 * x[self.col_h(np.arange(1, self.m + 1))[:, 0]]
        steps, j = self._scen.violated(e, h)
        if steps.size:
            self._add_scenarios(steps, self._scen.at(steps, j))
        return int(steps.size)

    def solve(
        self,
        state: Array,
        ref_pos: Array,
        ref_psi: Array,
        wind: Array,
        wind_rest: Array | None = None,
        separation: SeparationRows | None = None,
    ) -> MPCResult:
        """(5.14); with ``wind_rest`` the multi-chance (5.20): ``wind`` for the first step,
        ``wind_rest`` for the others. ``ref_psi`` is unused (a 2-norm is rotation-invariant).
        h_i is the certified max_j ||xi_i(w^(j))||^2 of the returned u. With ``separation``
        also its separating half-spaces, soft."""
        t0 = time.perf_counter()
        self._inputs = (state, ref_pos, ref_psi, wind, wind_rest)
        self._fill(*self._inputs)
        if separation is not None:
            self._add_separation(separation, ref_pos, wind, wind_rest)
        x, u, status, counts = self._solve_rounds(state, self._more_scenarios)
        h = None if u is None else self._scen.worst(self._errors(x))[0][:, None]
        return self._with_slack(self._result(t0, u, status, counts, h), x, separation)
