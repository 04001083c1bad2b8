"""The single-aircraft closed loop: the world flies one aircraft, its Agent controls it at Ts."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from agents.agent import Agent
from agents.limits import Limits
from agents.mpc import rz
from agents.scenario_count import n_finite_horizon, n_receding
from agents.trajectory import Trajectory
from fleet.planning import plan_aircraft
from fleet.scenario import AircraftConfig, Scenario
from fleet.seeding import stream
from fleet.wind.build import build_truth_wind
from fleet.wind.truth import TruthWind
from fleet.world import world_from_scenario

# variables per step: u (3) plus the bound(s) h (3 component-wise, 1 for the 2-norm)
ZETA = {
    "componentwise": 6,
    "no-wind": 6,
    "two-norm": 4,
    "multi-chance": 4,
    "componentwise-multi-chance": 6,
}
D_PER_STEP = ZETA


def scenario_count_rest(ac: AircraftConfig) -> int:
    """N' of the multi-chance programs (5.20)/(5.27): the scenarios for steps 2..M, by (5.15)
    with d the variables of those steps (zeta (M - 1)) and epsilon' = epsilon; 0 otherwise."""
    c = ac.controller
    if c.program not in ("multi-chance", "componentwise-multi-chance"):
        return 0
    return n_finite_horizon(c.epsilon, c.beta, ZETA[c.program] * (c.horizon - 1))


def scenario_count(ac: AircraftConfig) -> int:
    """N of the controller: an integer, (5.15) ('finite-horizon') or (5.21) ('receding'); for
    the multi-chance programs the N of the first step."""
    c = ac.controller
    if isinstance(c.scenarios, int):
        return c.scenarios
    if c.scenarios == "finite-horizon":
        return n_finite_horizon(c.epsilon, c.beta, D_PER_STEP[c.program] * c.horizon)
    return n_receding(c.epsilon, ZETA[c.program])


@dataclass
class RunRecord:
    t: np.ndarray  # (K+1,)
    states: np.ndarray  # (K+1, 7) true
    inputs: np.ndarray  # (K, 4)
    u: np.ndarray  # (K, 3)
    xi: np.ndarray  # (K+1, 3) true position error in (L, l, v)
    bounds: np.ndarray  # (K, 3) first-step bound h_1 computed at step k (for step k+1)
    solve_ms: np.ndarray  # (K,)
    fallbacks: list[tuple[int, str]]
    n_scenarios: int
    mass_error: float = 1.0


def position_error(plan: Trajectory, t: np.ndarray, pos: np.ndarray) -> np.ndarray:
    """xi = Rz(psi_R)(p - p_R) (Sec. 5.1), (n, 3)."""
    ref = plan.reference(t)
    psi_r = np.arctan2(ref["velocity"][:, 1], ref["velocity"][:, 0])
    return np.einsum("nab,nb->na", rz(psi_r), pos - ref["position"])


def run_single(
    scenario: Scenario,
    steps: int | None = None,
    seed: int | None = None,
    truth_wind: TruthWind | None = None,
) -> RunRecord:
    """Fly the scenario's first aircraft under its MPC for ``steps`` steps (default: duration).

    ``truth_wind`` replaces the scenario's truth wind (e.g. with a gust the models do not
    know); the agent's forecast stays the scenario's."""
    if seed is not None:
        scenario = dataclasses.replace(scenario, seed=int(seed))
    ac = scenario.aircraft[0]
    ts = ac.controller.ts_s
    k_steps = int(steps if steps is not None else round(scenario.duration_s / ts))
    wind = truth_wind if truth_wind is not None else build_truth_wind(scenario)
    world = world_from_scenario(scenario, wind)
    plan = plan_aircraft(ac)
    fc = wind.forecast
    forecast = (lambda p, t: fc.sample(p, t)) if fc is not None else None
    n = scenario_count(ac)
    delta_m = 1.0
    if ac.mass_error_std > 0:  # Ch. 6: m = delta_m m_hat, delta_m ~ N(1, std^2)
        g = stream(scenario.seed, "aircraft", ac.id, "mass")
        delta_m = float(np.clip(1.0 + ac.mass_error_std * g.standard_normal(), 0.5, 1.5))
    agent = Agent(
        ac.params,
        plan,
        ts,
        ac.controller.horizon,
        n,
        stream(scenario.seed, "aircraft", ac.id, "mpc"),
        forecast,
        program=ac.controller.program,
        wind_model=ac.controller.wind_model,
        ar_order=ac.controller.ar_order,
        forgetting=ac.controller.forgetting,
        noise_variance=ac.controller.noise_variance,
        mass_error=delta_m,
        n_rest=scenario_count_rest(ac),
    )
    t0 = ac.tws[0].t_s
    states = [world.state[0].copy()]
    meas = world.measure()
    inputs, us, bounds, solve, fb = [], [], [], [], []
    for k in range(k_steps):
        t = t0 + k * ts
        st = agent.step(t, meas[0])
        inputs.append(st.inputs)
        us.append(st.u)
        bounds.append(st.mpc.h[0])
        solve.append(st.mpc.solve_ms)
        if st.fallback:
            fb.append((k, st.fallback))
        meas = (
            world.advance(st.inputs[None], ts)
            if world.hold == "inputs"
            else world.advance(st.u[None], ts)
        )
        states.append(world.state[0].copy())
    t_all = t0 + ts * np.arange(k_steps + 1)
    states_a = np.array(states)
    xi = position_error(plan, t_all, states_a[:, 0:3])
    return RunRecord(
        t_all,
        states_a,
        np.array(inputs),
        np.array(us),
        xi,
        np.array(bounds),
        np.array(solve),
        fb,
        n,
        delta_m,
    )


LIMIT_NAMES = {
    "tas_max": "tas_max",
    "tas_min": "tas_min",
    "long_accel": "long_acc",
    "bank": "bank",
    "vertical_accel": "vert_acc",
    "thrust_max": "thrust_max",
    "thrust_min": "thrust_min",
}


def limit_ratios(ac: AircraftConfig, rec: RunRecord) -> dict[str, float]:
    """Worst value over the run divided by its limit; <= 1 means satisfied (lower bounds as
    limit / worst value)."""
    rep = {c.name: c for c in Limits(ac.params).report(rec.states[:-1], rec.inputs)}
    out = {}
    for name, key in LIMIT_NAMES.items():
        c = rep[name]
        out[key] = (c.bound / c.worst) if c.side == "lower" and c.bound > 0 else c.ratio
    gmin, gmax = rep["path_angle_min"], rep["path_angle_max"]
    out["path_angle"] = max(gmax.ratio, gmin.ratio)
    return out


def tw_compliance(plan: Trajectory, rec: RunRecord) -> list[dict]:
    """Per TW: where the true trajectory crosses the TW plane (through the centre, normal to the
    reference velocity there): time error, lateral (horizontal, in-plane) and vertical miss.
    Only crossings between the midpoints to the neighbouring TW times count; TWs the run
    never reaches are left out."""
    out = []
    pos, t = rec.states[:, 0:3], rec.t
    times = [tw.t_s for tw in plan.tws]
    for k, tw in enumerate(plan.tws, start=1):
        lo = 0.5 * (times[k - 2] + tw.t_s) if k > 1 else -np.inf
        hi = 0.5 * (times[k] + tw.t_s) if k < len(times) else np.inf
        ref = plan.reference(np.array([tw.t_s]))
        n = ref["velocity"][0] / np.linalg.norm(ref["velocity"][0])
        s = (pos - tw.position) @ n
        idx = np.flatnonzero((s[:-1] < 0) & (s[1:] >= 0) & (t[:-1] >= lo) & (t[1:] <= hi))
        if k == 1 and abs(s[0]) < 1e-6:
            idx = np.array([0])
        if idx.size == 0:
            continue
        i = int(idx[np.argmin(np.abs(t[idx] - tw.t_s))])
        f = 0.0 if s[i + 1] == s[i] else -s[i] / (s[i + 1] - s[i])
        p = pos[i] + f * (pos[i + 1] - pos[i])
        d = p - tw.position
        lat = d - (d @ n) * n
        out.append(
            {
                "index": k,
                "time_error_s": float(t[i] + f * (t[i + 1] - t[i]) - tw.t_s),
                "lateral_miss_m": float(np.hypot(lat[0], lat[1])),
                "vertical_miss_m": float(abs(lat[2])),
            }
        )
    return out


def summary(scenario: Scenario, rec: RunRecord, plan: Trajectory | None = None) -> dict:
    ac = scenario.aircraft[0]
    xi = rec.xi[1:]
    norm = np.linalg.norm(xi, axis=1)
    if rec.bounds.shape[1] == 1:  # 2-norm programs: h bounds the squared norm (5.14)
        viol = norm**2 > rec.bounds[:, 0] + 1e-9
    else:  # component-wise (5.25): |xi| <= (h_L, h_l, h_v)
        viol = np.any(np.abs(xi) > rec.bounds + 1e-9, axis=1)
    return {
        "scenario": scenario.name,
        "seed": scenario.seed,
        "aircraft": [
            {
                "id": ac.id,
                "steps": int(len(rec.inputs)),
                "sum_abs_xi_m": np.abs(xi).sum(axis=0).tolist(),
                "max_norm_xi_m": float(norm.max()),
                "median_norm_xi_m": float(np.median(norm)),
                "bound_violation_rate": float(np.mean(viol[np.isfinite(rec.bounds).all(axis=1)])),
                "limit_ratio_max": limit_ratios(ac, rec),
                "n_scenarios": rec.n_scenarios,
                "solve_ms": {
                    "median": float(np.median(rec.solve_ms)),
                    "p95": float(np.percentile(rec.solve_ms, 95)),
                    "max": float(rec.solve_ms.max()),
                },
                "fallbacks": len(rec.fallbacks),
                "tw": tw_compliance(plan if plan is not None else plan_aircraft(ac), rec),
            }
        ],
    }


__all__ = ["RunRecord", "run_single", "scenario_count", "scenario_count_rest", "summary"]
