"""The Agent: one aircraft's controller. It holds its TW plan (Chapter 4), its wind models
(Sec. 5.2), its scenario MPC (Sec. 5.4) and the inverse feedback linearization (Sec. 3.1-3.2),
and turns a measured state into the original inputs once every Ts.

It never reads the truth wind: past winds are reconstructed from its own states by (5.6), and
the forecast (public information, like the RAP) is reached through a callable.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from dataclasses import KW_ONLY, dataclass, field

import numpy as np
from numpy.typing import NDArray

from agents import linearization as fl
from agents import programs
from agents.avoidance import (
    AvoidanceStep,
    Minima,
    OtherAircraft,
    OwnDetections,
    Picture,
    Reach,
    SeparationAssurance,
)
from agents.constraints import condensed_rows, step_limits
from agents.discrete import predict
from agents.models import GAMMA, MASS, PSI, V, linear_state
from agents.mpc import SIM2_WEIGHTS, ComponentwiseMPC, MPCResult, MPCWeights, TwoNormMPC
from agents.params import AircraftParams
from agents.statespace_mpc import StateSpaceComponentwiseMPC, StateSpaceTwoNormMPC
from agents.trajectory.planner import PlanError, Trajectory
from agents.trajectory.replan import replan
from agents.wind_ar import ARRLS, impulse_matrices, reconstruct_wind
from agents.wind_field_models import FieldModel, FieldReconstruction, ar1_scenarios

WIND_MODELS = ("ar-rls", "field", "ar1", "none", "ensemble")
SEPARATION_SLOTS = 4  # rows per horizon step set up for avoidance "mpc" (more grow them)
SLACK_EVENT_M = 1e-3  # a separation slack above this is an event
# once its resolutions are over, an aircraft this far from its plan [m] re-plans through its
# remaining TWs (agents.trajectory.replan): the MPC would otherwise chase a reference it
# lags by kilometres, and detect conflicts on a plan it no longer flies
REPLAN_M = 500.0
REPLAN_LEAD_S = 30.0  # a TW closer in time than this is not planned through
# how the scenario programs are written for piqp: states as variables (the default) or
# condensed on the inputs (the reference the tests compare against)
FORMULATIONS = ("state-space", "condensed")

Array = NDArray[np.float64]
# (A point sets (A, K, 3), times (T,)) -> the forecast wind averaged over each set at each
# time, (A, T, 3) [m/s] (fleet.world.wind.forecast.Forecast.box_means); a set's row must not
# depend on the others given with it (a process averages all its agents' boxes in one call)
ForecastFn = Callable[[Array, Array], Array]
# (positions (M, 3), times (M,)) -> the ensemble members' deviations from the forecast at each
# position at its time, (n_members, M, 3) [m/s] (Forecast.member_deviations)
EnsembleFn = Callable[[Array, Array], Array]


@functools.lru_cache(maxsize=32)
def _unit_box(m: int, ts: float, gamma_min: float, gamma_max: float, n: int) -> Array:
    """The points of the box of (5.4) for V = 1 m/s in the aircraft's frame, (n^3, 3)."""
    a = np.linspace(-ts, m * ts, n)
    b = np.linspace(-ts * m / 2, ts * m / 2, n)
    c = np.linspace(ts * m * np.sin(gamma_min), ts * m * np.sin(gamma_max), n)
    box = np.stack(np.meshgrid(a, b, c, indexing="ij"), axis=-1).reshape(-1, 3)
    box.flags.writeable = False
    return box


def box_points(
    states: Array, m: int, ts: float, gamma_min: float, gamma_max: float, n: int = 4
) -> Array:
    """The grid of n^3 points of the box of (5.4) around each aircraft, (A, n^3, 3), for the
    states (A, 7): [-V Ts, V M Ts] x [-V Ts M/2, V Ts M/2] x [V Ts M sin(gamma_min), V Ts M
    sin(gamma_max)] in the aircraft's frame, rotated by Rz(psi_k) Ry(gamma_k). One (n^3, 3) x
    (3, 3) product per aircraft: each one's points are the same bits alone or among others."""
    box = _unit_box(m, ts, gamma_min, gamma_max, n)
    rot_t = np.empty((len(states), 3, 3))  # each rotation transposed, contiguous
    for r, (psi, gam) in zip(rot_t, states[:, [PSI, GAMMA]].tolist(), strict=True):
        cp, sp, cg, sg = math.cos(psi), math.sin(psi), math.cos(gam), math.sin(gam)
        r[:] = ((cp * cg, sp * cg, sg), (-sp, cp, 0.0), (-cp * sg, -sp * sg, cg))  # (Rz Ry)^T
    return states[:, None, 0:3] + (states[:, V, None, None] * box) @ rot_t


def box_average_forecast(
    forecast: ForecastFn,
    states: Array,
    t: float,
    m: int,
    ts: float,
    gamma_min: float,
    gamma_max: float,
    n: int = 4,
) -> Array:
    """(5.4): the forecast averaged over the box of :func:`box_points` around each aircraft of
    the states (A, 7) at each time k+i, i = 0..M-1. Returns (A, M, 3)."""
    return forecast(box_points(states, m, ts, gamma_min, gamma_max, n), t + ts * np.arange(m))


def forecast_models(agents: list[Agent], states: list[Array], t: float) -> list[Array | None]:
    """Each agent's :meth:`Agent.forecast_model` at its state (7,) and time t, (M, 3) each, in
    one forecast call per forecast and horizon shared (the same bits as one by one); None for
    an agent without a forecast (it makes its own zeros)."""
    out: list[Array | None] = [None] * len(agents)
    groups: dict[tuple, list[int]] = {}
    for i, ag in enumerate(agents):
        if ag.forecast is not None:
            key = (ag.forecast, ag.m, ag.ts, ag.p.gamma_min_rad, ag.p.gamma_max_rad)
            groups.setdefault(key, []).append(i)
    for (fn, m, ts, g_lo, g_hi), members in groups.items():
        st = np.array([states[i] for i in members], dtype=float).reshape(-1, 7)
        for i, w in zip(members, box_average_forecast(fn, st, t, m, ts, g_lo, g_hi), strict=True):
            out[i] = w
    return out


@dataclass
class Ahead:
    """What a host made for an agent's step together with its other agents' (the same bits as
    the agent's own): its forecast model (5.4), its AR model's impulse-response matrices and
    its picture's reach mask and detections (the host makes those: it holds the pictures)."""

    wf: Array | None = None
    psi: Array | None = None
    near: NDArray[np.bool_] | None = None  # the reach mask of its picture (agents.avoidance)
    found: OwnDetections | None = None  # the detections on those candidates


def steps_ahead(agents: list[Agent], states: list[Array], t: float) -> list[Ahead]:
    """Start every agent's step at t from its state (7,) (:meth:`Agent.observe`: the RLS and
    field updates), then make their forecast models and their AR models' Psi in one call each
    (:func:`forecast_models`, agents.wind_ar.impulse_matrices); hand each its Ahead."""
    for ag, st in zip(agents, states, strict=True):
        ag.observe(t, st)
    out = [Ahead(wf) for wf in forecast_models(agents, states, t)]
    by_m: dict[int, list[int]] = {}
    for i, ag in enumerate(agents):
        if ag.uses_ar_scenarios:
            by_m.setdefault(ag.m, []).append(i)
    for m, members in by_m.items():
        for i, psi in zip(members, impulse_matrices([agents[i].ar for i in members], m),
                          strict=True):  # fmt: skip
            out[i].psi = psi
    return out


@dataclass
class AgentStep:
    inputs: Array  # (4,) original inputs (agents.models layout)
    u: Array  # (3,) applied FL input
    mpc: MPCResult
    fallback: str | None  # reason, when u = 0 (or the previous tail) replaced the MPC's u
    _: KW_ONLY
    n_scenarios: int
    wind_scenarios: Array  # (N, M, 3)
    predicted: Array  # (M, 3) positions at k+1..k+M: (3.32) with u and the mean scenario wind
    wind_forecast: Array  # (M, 3) the deterministic wind model (5.4) the step used
    events: list[tuple[str, str]] = field(default_factory=list)  # (kind, detail), fallback aside
    avoidance: AvoidanceStep | None = None  # detection and resolution (with a traffic picture)
    spread: Array | None = None  # (M, 3) the scenario positions' spread about ``predicted``

    @property
    def first_bound(self) -> float:
        """The step-1 bound [m]: h_1 of |xi_L| (component-wise, (5.25)) or of ||xi|| (the square
        root of h_1, 2-norm programs, (5.14)); NaN when the MPC gave none."""
        h = self.mpc.h
        if h.size == 0:
            return float("nan")
        b = float(h[0, 0]) if h.shape[1] == 3 else math.sqrt(max(float(h[0, 0]), 0.0))
        return b if math.isfinite(b) else float("nan")


class Agent:
    def __init__(
        self,
        params: AircraftParams,
        plan: Trajectory,
        ts: float,
        horizon: int,
        *,
        n_scenarios: int,
        rng: np.random.Generator,
        forecast: ForecastFn | None,
        program: str = "componentwise",
        wind_model: str = "ar-rls",
        ar_order: int = 3,
        forgetting: float = 0.992,
        noise_variance: str = "innovations",
        mass_error: float = 1.0,
        n_rest: int = 0,
        weights: MPCWeights = SIM2_WEIGHTS,
        field_model: FieldModel = FieldModel(),  # noqa: B008 (frozen, immutable)
        hold: str = "inputs",
        formulation: str = "state-space",
        avoidance: str = "none",
        minima: Minima = Minima(),  # noqa: B008 (frozen, immutable)
        key: str = "",
        ensemble: EnsembleFn | None = None,
    ) -> None:
        prog = programs.program(program)
        if wind_model not in WIND_MODELS:
            raise ValueError(f"unknown wind model {wind_model!r} (known: {', '.join(WIND_MODELS)})")
        if wind_model == "ensemble" and ensemble is None:
            raise ValueError('wind model "ensemble" needs a forecast with ensemble members')
        self.ensemble = ensemble
        if formulation not in FORMULATIONS:
            raise ValueError(f"formulation must be one of {FORMULATIONS}, got {formulation!r}")
        self.p, self.plan, self.ts, self.m = params, plan, float(ts), int(horizon)
        self.n_scenarios, self.rng, self.forecast = int(n_scenarios), rng, forecast
        self.program, self.wind_model, self.hold = program, wind_model, hold
        space = formulation == "state-space"
        if avoidance == "mpc" and not space:
            raise ValueError('avoidance "mpc" needs the state-space formulation')
        sep = {"separation_slots": SEPARATION_SLOTS} if avoidance == "mpc" else {}
        if prog.two_norm:
            cls = StateSpaceTwoNormMPC if space else TwoNormMPC
            self.mpc = cls(params, horizon, ts, hold=hold, **sep)
        else:
            cls = StateSpaceComponentwiseMPC if space else ComponentwiseMPC
            self.mpc = cls(params, horizon, ts, weights, hold=hold, **sep)
        vs_max = params.v_max_ms * math.sin(params.gamma_max_rad)
        envelope = (params.v_min_ms, params.v_max_ms, vs_max)
        self.assurance = SeparationAssurance(avoidance, minima, key, horizon, ts, envelope)
        self.n_rest = int(n_rest) if prog.multi_chance else 0
        self.ar = ARRLS(ar_order, forgetting, variance=noise_variance)
        if not mass_error > 0:
            raise ValueError(f"mass error delta_m must be positive, got {mass_error}")
        self.mass_error = float(mass_error)  # delta_m = m / m_hat (Ch. 6)
        self.field_model = field_model
        self.field = FieldReconstruction(field_model)
        self._ws_last = np.zeros(3)
        self._prev: tuple[Array, Array, Array] | None = None  # (x_lin, u, w_f used for [k-1, k))
        self._observed: tuple[float, Array, Array] | None = None  # (t, state, x): observe()
        self._last: MPCResult | None = None
        self._age = 0  # steps since the last solved MPC
        self.tws = list(plan.tws)  # the scenario's TWs (a re-plan starts from the state)
        self._resolved = False  # resolutions since the last (re)plan
        # the plan's track every Ts from its start (positions, headings)
        self._plan_grid: tuple[Array, Array] | None = None
        self._plan_grid_of: Trajectory | None = None

    def _tail(self, state: Array) -> Array:
        """The next input of the last solution if it still satisfies the first-step limits at
        the current state, the linear rows and the Vmax ball (3.34), else u = 0 (always
        feasible, Sec. 3.4)."""
        k = self._age + 1
        if self._last is None or k >= self.m:
            return np.zeros(3)
        u = self._last.u[k]
        lim = step_limits(state, self.p, 1, self.ts, hold=self.hold)
        rows = condensed_rows(lim, 1, self.ts)
        speed = np.linalg.norm(linear_state(state)[3:6] + self.ts * u)
        ok = np.all(rows.G @ u <= rows.h + 1e-9) and speed <= lim.v_max[0]
        return u if ok else np.zeros(3)

    def forecast_model(self, state: Array, t: float) -> Array:
        """The deterministic wind model of the horizon, (5.4): (M, 3)."""
        if self.forecast is None:
            return np.zeros((self.m, 3))
        return box_average_forecast(self.forecast, np.asarray(state, dtype=float)[None], t,
                                    self.m, self.ts, self.p.gamma_min_rad,
                                    self.p.gamma_max_rad)[0]  # fmt: skip

    def _future_positions(self, state: Array) -> Array:
        """Positions at k..k+M-1 under the previous solution (shifted by one step), the
        approximation of Sec. 5.2.2.2; straight flight before the first solution."""
        u = np.zeros((self.m, 3))
        if self._last is not None:
            u[: self.m - 1] = self._last.u[1:]
        return np.vstack([state[None, 0:3], predict(linear_state(state), u, self.ts)[0][:-1]])

    def _winds(self, wf: Array, state: Array, t: float, psi: Array | None = None) -> Array:
        m, n = self.m, self.n_scenarios + self.n_rest
        if not programs.program(self.program).uses_wind:
            return np.zeros((1, m, 3))
        if self.wind_model == "none":
            return wf[None]
        if self.wind_model == "ensemble":  # the members' deviations along the predicted path
            assert self.ensemble is not None
            pos = self._future_positions(state)
            return wf[None] + self.ensemble(pos, t + self.ts * np.arange(m))
        ar = None
        if self.uses_ar_scenarios:
            ar = self.ar.scenarios(n, m, self.rng, psi)  # None while the fit is explosive
        if self.wind_model == "ar1" or (self.wind_model == "ar-rls" and ar is None):
            # (5.12) from the field's known parameters; for "ar-rls" also the prior of the
            # first order + 1 steps, before RLS has the data to identify (5.7) (without it
            # those steps had the forecast as their only scenario, a bound with no margin),
            # and of any step whose identified model is explosive (ARRLS.scenarios)
            p1 = state[0:3] + self.ts * linear_state(state)[3:6]
            ws = ar1_scenarios(
                self.field_model, self._ws_last, state[0:3], p1, self.ts, n, m, self.rng
            )
            return wf[None] + ws
        if self.wind_model == "ar-rls":
            return wf[None] + ar
        if not self.field.ready:  # "field"
            return wf[None]
        pos = self._future_positions(state)
        return wf[None] + self.field.scenarios(pos, t + self.ts * np.arange(m), n, self.rng)

    def _assure(
        self,
        t: float,
        state: Array,
        wf: Array,
        traffic: Picture | list[OtherAircraft],
        ahead: Ahead | None = None,
    ) -> AvoidanceStep:
        """Detection and resolution on the traffic picture (agents.avoidance), with its reach
        mask and detections if the host made them (:meth:`reach`)."""
        x = linear_state(state)
        near, found = (None, None) if ahead is None else (ahead.near, ahead.found)
        return self.assurance.step(t, x[0:3], self._ground_velocity(x, wf), self.plan_at,
                                   traffic, near, found)  # fmt: skip

    def _ground_velocity(self, x: Array, wf: Array) -> Array:
        """The air velocity plus the wind estimate: the forecast's now and the last
        reconstructed stochastic wind."""
        return x[3:6] + wf[0] + self._ws_last

    def reach(self, t: float, wf: Array) -> Reach:
        """The query of agents.avoidance.reach_masks of this step (after :meth:`observe`):
        a host asks it for all its agents at once."""
        assert self._observed is not None and self._observed[0] == t
        x = self._observed[2]
        return self.assurance.reach(t, x[0:3], self._ground_velocity(x, wf), self.plan_at)

    def _replan(self, t: float, state: Array, wf: Array) -> tuple[str, str] | None:
        """Re-plan from the state through the remaining TWs when it is over REPLAN_M from the
        plan; the event ("replanned" or "replan_failed", detail), None when near enough."""
        x = linear_state(state)
        off = float(np.linalg.norm(x[0:3] - self.plan.track(np.array([t]))[0][0]))
        if off <= REPLAN_M:
            return None
        ground_v = self._ground_velocity(x, wf)
        try:
            new, index = replan(self.tws, self.plan, t, x[0:3], ground_v, REPLAN_LEAD_S)
        except PlanError as exc:
            return "replan_failed", f"{off:.0f} m from the plan: {exc}"
        self.plan = new
        left = [i + 1 for i, tw in enumerate(self.tws) if tw.t_s >= t + REPLAN_LEAD_S]
        missed = [i for i in left if i not in index]
        return "replanned", (f"{off:.0f} m from the plan: from ({x[0]:.0f}, {x[1]:.0f}, "
                             f"{x[2]:.0f}) m through TW {index[0]}..{index[-1]}"
                             + (f"; TW {', '.join(map(str, missed))} out of reach, missed"
                                if missed else ""))  # fmt: skip

    def plan_at(self, tt: Array) -> Array:
        """The plan's positions at times tt (the assurance's look-ahead, every Ts)."""
        return self._plan_track(tt)[0]

    def _plan_track(self, tt: Array) -> tuple[Array, Array]:
        """The plan's positions and headings at times tt (``Trajectory.track``): from its
        samples every Ts from its start, made once per plan, when tt lies on them (the MPC's
        reference and the assurance's look-ahead, every step)."""
        p = self.plan
        if self._plan_grid_of is not p:
            n = int(np.ceil((p.t_end - p.t_start + self.assurance.minima.lookahead_s) / self.ts))
            self._plan_grid = p.track(p.t_start + self.ts * np.arange(n + 2))
            self._plan_grid_of = p
        pos, psi = self._plan_grid
        k0 = (tt[0] - p.t_start) / self.ts
        i0 = round(k0)
        on_grid = (abs(k0 - i0) <= 1e-9 and 0 <= i0 and i0 + len(tt) <= len(pos)
                   and abs(tt[-1] - tt[0] - self.ts * (len(tt) - 1)) <= 1e-6)  # fmt: skip
        return (pos[i0 : i0 + len(tt)], psi[i0 : i0 + len(tt)]) if on_grid else p.track(tt)

    def observe(self, t: float, state: Array) -> tuple[Array, Array]:
        """The start of the step at t from the measured state (7,): the state as the controller
        knows it (m_hat, Ch. 6) and its linear state, with the wind of the last step
        reconstructed by (5.6) and taken in by the RLS (5.7)-(5.8) and the field. The step at
        t (:meth:`step`) takes these; a host may call it first for all its agents."""
        if self.mass_error != 1.0:
            state = state.copy()
            state[MASS] = state[MASS] / self.mass_error
        x = linear_state(state)
        if self._prev is not None:
            # (5.6), minus the deterministic model that was used for that step, so that the
            # stochastic model identifies exactly what the deterministic one left out
            x_prev, u_prev, wf_prev = self._prev
            ws = reconstruct_wind(x_prev, x, u_prev, self.ts) - wf_prev
            self.ar.update(ws)
            self.field.update(x_prev[0:3], t - self.ts, ws)
            self._ws_last = ws
        self._observed = (t, state, x)
        return state, x

    @property
    def uses_ar_scenarios(self) -> bool:
        """Whether this step draws its scenarios from the identified AR model (5.7)."""
        return (self.wind_model == "ar-rls" and self.ar.ready
                and programs.program(self.program).uses_wind)  # fmt: skip

    def step(
        self,
        t: float,
        state: Array,
        traffic: Picture | list[OtherAircraft] | None = None,
        ahead: Ahead | None = None,
    ) -> AgentStep:
        """The control for [t, t + Ts) from the measured state (7,), and with ``traffic`` (the
        other aircraft of the picture) conflict detection and resolution. ``ahead``: what the
        host made for this step with its other agents' (:func:`steps_ahead`, which observed
        the state already).

        With a mass error (Ch. 6) the controller only knows m_hat = m / delta_m: the feedback
        linearization (6.1) and the limits use it, and the mismatch acts as an extra
        disturbance that the AR-RLS model of the reconstructed winds absorbs, as in (6.7)."""
        if self._observed is None or self._observed[0] != t:
            self.observe(t, state)
        _, state, x = self._observed
        self._observed = None
        events: list[tuple[str, str]] = []
        wf = ahead.wf if ahead is not None else None
        if wf is None:
            wf = self.forecast_model(state, t)
        winds = self._winds(wf, state, t, None if ahead is None else ahead.psi)
        ref_pos, psi_r = self._plan_track(t + self.ts * np.arange(1, self.m + 1))
        rest = None
        if self.n_rest and self.wind_model == "ensemble":  # the members serve every step
            rest = winds
        elif self.n_rest and len(winds) > 1:  # multi-chance: N for step 1, N' for the others
            winds, rest = winds[: self.n_scenarios], winds[self.n_scenarios :]
        assured = None if traffic is None else self._assure(t, state, wf, traffic, ahead)
        sep = None
        if assured is not None:
            events += assured.events
            if assured.active:
                self._resolved = True
            elif self._resolved:  # its resolutions are over: back to the plan, or a new one
                self._resolved = False
                ev = self._replan(t, state, wf)
                if ev is not None:
                    events.append(ev)
                    if ev[0] == "replanned":
                        ref_pos, psi_r = self._plan_track(t + self.ts * np.arange(1, self.m + 1))
            if assured.reference is not None:  # mvp: its velocity is the reference
                ref_pos, psi_r = assured.reference
            if len(assured.rows.steps):
                sep = assured.rows
        res = (self.mpc.solve(state, ref_pos, psi_r, winds, rest) if sep is None
               else self.mpc.solve(state, ref_pos, psi_r, winds, rest, separation=sep))  # fmt: skip
        if assured is not None and self.assurance.mode == "mpc":  # its rows' shortfalls
            self.assurance.note_slack(res.extra.get("separation_slack_rows") if sep is not None
                                      and res.status == "solved" else None)  # fmt: skip
        slack = res.extra.get("separation_slack_m", 0.0)
        if slack > SLACK_EVENT_M:
            events.append(("separation_slack", f"{slack:.1f} m short of the half-spaces of "
                                               f"{', '.join(assured.active)}"))  # fmt: skip
        if res.extra.get("retries", 0) > 0:  # solved (or not) after a fresh setup
            why = getattr(self.mpc, "retry_reason", "")
            events.append(("solver_retry", f"{why}; fresh setup on another KKT backend: "
                                           f"{res.status}"))  # fmt: skip
        fallback = None
        u = res.u[0] if res.status == "solved" else None
        if u is None:
            fallback = f"mpc {res.status}"
            u = self._tail(state)
        inputs, valid = fl.inverse_one(state, u, self.p)
        if not valid:
            if fallback is None:
                fallback = "inverse FL invalid"
            u = np.zeros(3)
            inputs, _ = fl.inverse_one(state, u, self.p)
        if fallback is not None:
            self._age += 1
        else:
            self._last, self._age = res, 0
        self._prev = (x, u, wf[0])
        offsets = self.ts * np.cumsum(winds, axis=1)  # (N, M, 3): W_i^(j) of (5.29)
        pred = predict(x, res.u, self.ts)[0] + offsets.mean(axis=0)
        spread = scenario_spread(offsets, psi_r, programs.program(self.program).two_norm)
        return AgentStep(
            inputs,
            u,
            res,
            fallback,
            n_scenarios=len(winds),
            wind_scenarios=winds,
            predicted=pred,
            wind_forecast=wf,
            events=events,
            avoidance=assured,
            spread=spread,
        )


def scenario_spread(offsets: Array, psi_r: Array, two_norm: bool) -> Array:
    """How far the scenario positions lie from the predicted (mean) one at each step, (M, 3):
    max_j |Rz(psi_R,i) (W_i^(j) - mean_j W_i^(j))| per component (L, l, v), or for a 2-norm
    program max_j ||W_i^(j) - mean|| in all three. What an intent's bounds carry: the
    program's own h also holds the planned deviation from the reference (a resolution's
    kilometres), which is no uncertainty of the predicted position."""
    dev = offsets - offsets.mean(axis=0)
    if two_norm:
        return np.repeat(np.linalg.norm(dev, axis=2).max(axis=0)[:, None], 3, axis=1)
    c, s = np.cos(psi_r), np.sin(psi_r)
    along = np.abs(c * dev[..., 0] + s * dev[..., 1]).max(axis=0)
    across = np.abs(c * dev[..., 1] - s * dev[..., 0]).max(axis=0)
    return np.column_stack([along, across, np.abs(dev[..., 2]).max(axis=0)])


def lost_step(state: Array, params: AircraftParams) -> tuple[Array, Array]:
    """The control of an aircraft whose agent is lost: u = 0 (straight at constant TAS, always
    feasible, Sec. 3.4) and the original inputs that realize it at ``state``. The world calls
    this for every step from the loss on."""
    u = np.zeros(3)
    return fl.inverse_one(state, u, params)[0], u
