"""The single-aircraft closed loop: the world flies one aircraft, its Agent controls it at Ts."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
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
from fleet.telemetry import Telemetry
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
    aircraft_id: str = ""
    tw: list[dict] = dataclasses.field(default_factory=list)  # TW-plane crossings (candidates)


def position_error(plan: Trajectory, t: np.ndarray, pos: np.ndarray) -> np.ndarray:
    """xi = Rz(psi_R)(p - p_R) (Sec. 5.1), (n, 3)."""
    ref = plan.reference(t)
    return xi_from_reference(ref["position"], ref["velocity"], pos)


def xi_from_reference(ref_pos: np.ndarray, ref_vel: np.ndarray, pos: np.ndarray) -> np.ndarray:
    psi_r = np.arctan2(ref_vel[:, 1], ref_vel[:, 0])
    return np.einsum("nab,nb->na", rz(psi_r), pos - ref_pos)


@dataclass(frozen=True)
class TWPlane:
    """The plane of TW ``index`` (1-based): through its centre, normal to the reference velocity
    there. Crossings count while the step lies between the midpoints to the neighbouring TW
    times [lo, hi]."""

    index: int
    t_s: float
    position: np.ndarray
    normal: np.ndarray
    lo: float
    hi: float


def tw_planes(plan: Trajectory) -> list[TWPlane]:
    times = [tw.t_s for tw in plan.tws]
    vel = plan.reference(np.array(times))["velocity"]
    out = []
    for k, tw in enumerate(plan.tws, start=1):
        lo = 0.5 * (times[k - 2] + tw.t_s) if k > 1 else -np.inf
        hi = 0.5 * (times[k] + tw.t_s) if k < len(times) else np.inf
        n = vel[k - 1] / np.linalg.norm(vel[k - 1])
        out.append(TWPlane(k, float(tw.t_s), np.asarray(tw.position, float), n, lo, hi))
    return out


def tw_crossings(
    planes: list[TWPlane], k: int, t_a: float, p_a: np.ndarray, t_b: float, p_b: np.ndarray
) -> list[dict]:
    """The TW planes the segment p_a (at t_a, step k) -> p_b (at t_b) crosses from behind; at
    k = 0 a start on TW 1's plane (within 1 um) counts as its crossing."""
    out = []
    for pl in planes:
        sa, sb = float((p_a - pl.position) @ pl.normal), float((p_b - pl.position) @ pl.normal)
        on_start = k == 0 and pl.index == 1 and abs(sa) < 1e-6
        if not (on_start or (sa < 0 <= sb and t_a >= pl.lo and t_b <= pl.hi)):
            continue
        f = 0.0 if sb == sa else -sa / (sb - sa)
        d = p_a + f * (p_b - p_a) - pl.position
        lat = d - (d @ pl.normal) * pl.normal
        out.append(
            {
                "index": pl.index,
                "t_s": float(t_a + f * (t_b - t_a)),
                "time_error_s": float(t_a + f * (t_b - t_a) - pl.t_s),
                "lateral_miss_m": float(np.hypot(lat[0], lat[1])),
                "vertical_miss_m": float(abs(lat[2])),
            }
        )
    return out


def tw_compliance(crossings: list[dict]) -> list[dict]:
    """Per TW, the crossing nearest in time to the TW time (first among equals); TWs the run
    never crossed are left out. TW 1 crossed at the start is taken as is."""
    best: dict[int, dict] = {}
    for c in crossings:
        i = c["index"]
        if i not in best or abs(c["time_error_s"]) < abs(best[i]["time_error_s"]):
            best[i] = c
    keys = ("index", "time_error_s", "lateral_miss_m", "vertical_miss_m")
    return [{k: best[i][k] for k in keys} for i in sorted(best)]


EVENT_KINDS = ("fallback", "infeasible", "solver_failure", "agent_lost")


def event_kind(reason: str) -> str:
    """The events-channel kind of a fallback reason."""
    r = reason.lower()
    if "infeasible" in r:
        return "infeasible"
    if r.startswith("mpc"):
        return "solver_failure"
    return "fallback"


def plan_message(ac: AircraftConfig, plan: Trajectory, n: int, delta_m: float) -> object:
    """The Plan message of one aircraft (logs/proto/twfleet/plan.proto)."""
    from agents.trajectory.export import sample_times
    from logs import schema as S

    msg = S.Plan(
        t_s=float(ac.tws[0].t_s),
        aircraft_id=ac.id,
        model=ac.model,
        program=ac.controller.program,
        ts_s=ac.controller.ts_s,
        horizon=ac.controller.horizon,
        n_scenarios=n,
        mass_error=delta_m,
    )
    for tw, pl in zip(ac.tws, tw_planes(plan), strict=True):
        msg.tws.add(
            index=pl.index,
            t_s=pl.t_s,
            position_m=pl.position.tolist(),
            normal=pl.normal.tolist(),
            half_width_m=tw.half_width_m,
            half_height_m=tw.half_height_m,
            time_tol_s=tw.time_tol_s,
        )
    t = sample_times(plan)
    ref = plan.reference(t)
    msg.ref_t_s.extend(t.tolist())
    msg.ref_position_m.extend(ref["position"].ravel().tolist())
    msg.ref_velocity_ms.extend(ref["velocity"].ravel().tolist())
    msg.segment_kinds.extend(p.kind_name for p in plan.primitives)
    msg.segment_lengths_m.extend(float(p.length) for p in plan.primitives)
    return msg


def _make_agent(scenario: Scenario, ac: AircraftConfig, plan: Trajectory, forecast) -> Agent:  # noqa: ANN001
    n = scenario_count(ac)
    delta_m = 1.0
    if ac.mass_error_std > 0:  # Ch. 6: m = delta_m m_hat, delta_m ~ N(1, std^2)
        g = stream(scenario.seed, "aircraft", ac.id, "mass")
        delta_m = float(np.clip(1.0 + ac.mass_error_std * g.standard_normal(), 0.5, 1.5))
    return Agent(
        ac.params,
        plan,
        ac.controller.ts_s,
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


class RunError(ValueError):
    """The scenario cannot be flown as one lockstep run (names the field and the reason)."""


def run(
    scenario: Scenario,
    steps: int | None = None,
    seed: int | None = None,
    truth_wind: TruthWind | None = None,
    telemetry: Telemetry | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> list[RunRecord]:
    """Fly every aircraft of the scenario, each under its own Agent, in one world and one truth
    wind, for ``steps`` control steps (default: duration / Ts). All aircraft share Ts and the
    start time (their first TW time): the world steps them in lockstep.

    ``truth_wind`` replaces the scenario's truth wind (e.g. with a gust the models do not
    know); the agents' forecast stays the scenario's. With ``telemetry`` every step is
    published on its bus (fleet.telemetry); ``progress(k, K)`` is called after each step."""
    if seed is not None:
        scenario = dataclasses.replace(scenario, seed=int(seed))
    acs = scenario.aircraft
    ts = acs[0].controller.ts_s
    t0 = acs[0].tws[0].t_s
    for i, ac in enumerate(acs[1:], start=1):
        if ac.controller.ts_s != ts:
            raise RunError(
                f"{scenario.source}: aircraft[{i}].controller.Ts_s: every aircraft must share Ts "
                f"(lockstep), got {ac.controller.ts_s:g} s and {ts:g} s"
            )
        if ac.tws[0].t_s != t0:
            raise RunError(
                f"{scenario.source}: aircraft[{i}].tws[0].t_s: every aircraft must start at the "
                f"same time (its first TW time), got {ac.tws[0].t_s:g} s and {t0:g} s"
            )
    k_steps = int(steps if steps is not None else round(scenario.duration_s / ts))
    wind = truth_wind if truth_wind is not None else build_truth_wind(scenario)
    world = world_from_scenario(scenario, wind)
    plans = [plan_aircraft(ac) for ac in acs]
    fc = wind.forecast
    forecast = (lambda p, t: fc.sample(p, t)) if fc is not None else None
    agents = [_make_agent(scenario, ac, pl, forecast) for ac, pl in zip(acs, plans, strict=True)]
    planes = [tw_planes(pl) for pl in plans]
    t_all = t0 + ts * np.arange(k_steps + 1)
    refs = [pl.reference(t_all) for pl in plans]
    na = len(acs)
    ids = [ac.id for ac in acs]
    if telemetry is not None:
        for ac, pl, ag in zip(acs, plans, agents, strict=True):
            telemetry.plan(ac.id, plan_message(ac, pl, ag.n_scenarios + ag.n_rest, ag.mass_error))
    states = np.empty((k_steps + 1, na, 7))
    states[0] = world.state
    xi = np.empty((k_steps + 1, na, 3))
    inputs = np.zeros((k_steps, na, 4))
    us = np.zeros((k_steps, na, 3))
    bounds: list[list[np.ndarray]] = [[] for _ in acs]
    solve = np.zeros((k_steps, na))
    fb: list[list[tuple[int, str]]] = [[] for _ in acs]
    tws: list[list[dict]] = [[] for _ in acs]
    meas = world.measure()
    roll = np.zeros(na)
    for k in range(k_steps + 1):
        t = float(t_all[k])
        for i in range(na):
            xi[k, i] = xi_from_reference(
                refs[i]["position"][k : k + 1],
                refs[i]["velocity"][k : k + 1],
                states[k, i, 0:3][None],
            )[0]
        if telemetry is not None:
            telemetry.clock(t, k)
            telemetry.states(t, k, states[k], meas, world.wind_at_aircraft(), roll)
        if k == k_steps:
            if telemetry is not None:
                for i, aid in enumerate(ids):
                    r = refs[i]
                    telemetry.tracking(
                        t, k, aid, r["position"][k], r["velocity"][k], xi[k, i], None, None
                    )
            break
        for i, (ac, ag) in enumerate(zip(acs, agents, strict=True)):
            st = ag.step(t, meas[i])
            inputs[k, i], us[k, i] = st.inputs, st.u
            bounds[i].append(st.mpc.h[0])
            solve[k, i] = st.mpc.solve_ms
            if st.fallback:
                fb[i].append((k, st.fallback))
            if telemetry is not None:
                aid, r = ac.id, refs[i]
                pred = (
                    ag.mpc.free_motion(meas[i])
                    + (ag.mpc.phi @ st.mpc.u.ravel()).reshape(ag.m, 3)
                    + ts * np.cumsum(st.wind_scenarios.mean(axis=0), axis=0)
                )
                telemetry.tracking(
                    t, k, aid, r["position"][k], r["velocity"][k], xi[k, i], st.mpc.h, pred
                )
                telemetry.control(
                    t,
                    k,
                    aid,
                    ac.model,
                    inputs=st.inputs,
                    u=st.u,
                    n_scenarios=st.n_scenarios,
                    solve_ms=st.mpc.solve_ms,
                    status=st.mpc.status,
                    fallback=st.fallback or "",
                    cuts=st.mpc.cuts,
                    iterations=st.mpc.iterations,
                )
                telemetry.wind(t, k, aid, st.wind_scenarios)
                if st.fallback:
                    telemetry.event(t, k, aid, event_kind(st.fallback), st.fallback)
        roll = inputs[k, :, 1].copy()
        meas = world.advance(inputs[k] if world.hold == "inputs" else us[k], ts)
        states[k + 1] = world.state
        for i, aid in enumerate(ids):
            for c in tw_crossings(
                planes[i], k, t, states[k, i, 0:3], float(t_all[k + 1]), states[k + 1, i, 0:3]
            ):
                tws[i].append(c)
                if telemetry is not None:
                    telemetry.tw_crossing(aid, k, c)
        if progress is not None:
            progress(k + 1, k_steps)
    return [
        RunRecord(
            t_all,
            states[:, i].copy(),
            inputs[:, i].copy(),
            us[:, i].copy(),
            xi[:, i].copy(),
            np.array(bounds[i]).reshape(k_steps, -1),
            solve[:, i].copy(),
            fb[i],
            agents[i].n_scenarios + agents[i].n_rest,
            agents[i].mass_error,
            ids[i],
            tws[i],
        )
        for i in range(na)
    ]


def run_single(
    scenario: Scenario,
    steps: int | None = None,
    seed: int | None = None,
    truth_wind: TruthWind | None = None,
) -> RunRecord:
    """Fly the scenario's first aircraft alone (see ``run``)."""
    one = dataclasses.replace(scenario, aircraft=scenario.aircraft[:1])
    return run(one, steps, seed, truth_wind)[0]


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


def aircraft_summary(ac: AircraftConfig, rec: RunRecord) -> dict:
    """One aircraft's entry of summary.json (the stable contract)."""
    xi = rec.xi[1:]
    norm = np.linalg.norm(xi, axis=1)
    if rec.bounds.shape[1] == 1:  # 2-norm programs: h bounds the squared norm (5.14)
        viol = norm**2 > rec.bounds[:, 0] + 1e-9
    else:  # component-wise (5.25): |xi| <= (h_L, h_l, h_v)
        viol = np.any(np.abs(xi) > rec.bounds + 1e-9, axis=1)
    return {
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
        "tw": tw_compliance(rec.tw),
    }


def summary(scenario: Scenario, records: RunRecord | Sequence[RunRecord]) -> dict:
    """summary.json: the scenario, the seed and one entry per aircraft flown."""
    recs = [records] if isinstance(records, RunRecord) else list(records)
    by_id = {ac.id: ac for ac in scenario.aircraft}
    return {
        "scenario": scenario.name,
        "seed": scenario.seed,
        "aircraft": [
            aircraft_summary(by_id.get(r.aircraft_id, scenario.aircraft[0]), r) for r in recs
        ],
    }


__all__ = [
    "RunError",
    "RunRecord",
    "run",
    "run_single",
    "scenario_count",
    "scenario_count_rest",
    "summary",
]
