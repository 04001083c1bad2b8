"""The closed loop in one process: the world flies K aircraft in lockstep, each controlled by its
own Agent at Ts; the run's records and summary.json."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from agents.limits import Limits
from comms.bus import Bus
from fleet.run.agents import make_agent, plan_message, scenario_count, scenario_count_rest
from fleet.scenario import AircraftConfig, Scenario
from fleet.scenario.planning import plan_aircraft
from fleet.world.airspeed import EVENT, unflyable
from fleet.world.plant import world_from_scenario
from fleet.world.tracking import tw_compliance
from fleet.world.wind.build import build_truth_wind
from fleet.world.wind.truth import TruthWind
from logs.publisher import Telemetry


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
    lost_at_s: float | None = None  # when the agent was lost (u = 0 from then on)
    frames: dict[str, int] | None = None  # the agent's MAVLink decoder: accepted, dropped


class RunResult(list):
    """The RunRecords of a run (a list), with the world decoder's frame counts."""

    world_frames: dict[str, int] | None = None


class RunError(ValueError):
    """The scenario cannot be flown as one lockstep run (names the field and the reason)."""


def run(
    scenario: Scenario,
    steps: int | None = None,
    seed: int | None = None,
    truth_wind: TruthWind | None = None,
    telemetry: Telemetry | None = None,
    progress: Callable[[int, int], None] | None = None,
    bus: Bus | None = None,
    key: bytes | None = None,
    bridge: Callable[[bytes], None] | None = None,
    traffic_log: int = 10,
) -> list[RunRecord]:
    """Fly every aircraft of the scenario, each under its own Agent, in one world and one truth
    wind, for ``steps`` control steps (default: duration / Ts), in one process: the world and
    the agents talk MAVLink over ``bus`` (an InProcessBus by default; ``telemetry``, if given,
    publishes on its own bus), in lockstep (fleet.run.lockstep). All aircraft share Ts and the
    start time (their first TW time).

    ``truth_wind`` replaces the scenario's truth wind (e.g. with a gust the models do not
    know); the agents' forecast stays the scenario's. ``key`` signs every MAVLink frame;
    ``bridge`` receives every aircraft's HEARTBEAT and ADSB_VEHICLE each step;
    ``progress(k, K)`` is called after each step."""
    from comms.bus import InProcessBus
    from fleet.run.lockstep import LockstepWorld
    from fleet.run.node import AgentNode

    if seed is not None:
        scenario = dataclasses.replace(scenario, seed=int(seed))
    ts, t0, k_steps = lockstep_timing(scenario, steps)
    acs = scenario.aircraft
    wind = truth_wind if truth_wind is not None else build_truth_wind(scenario)
    world = world_from_scenario(scenario, wind)
    plans = [plan_aircraft(ac) for ac in acs]
    fc = wind.forecast
    forecast = fc.mean_times if fc is not None else None
    agents = [make_agent(scenario, ac, pl, forecast) for ac, pl in zip(acs, plans, strict=True)]
    own_bus = bus is None
    bus = bus if bus is not None else (telemetry.bus if telemetry is not None else InProcessBus())
    o = scenario.origin
    nodes = [
        AgentNode(
            ag,
            ac.id,
            i,
            bus,
            telemetry.run_id if telemetry else "run",
            (o.lat_deg, o.lon_deg, o.alt_m),
            ac.model,
            telemetry,
            key,
            traffic_log,
            [(tw.half_width_m, tw.half_height_m) for tw in ac.tws],
        )
        for i, (ac, ag) in enumerate(zip(acs, agents, strict=True))
    ]
    run_id = telemetry.run_id if telemetry else "run"
    if telemetry is not None:
        for ac, pl, ag in zip(acs, plans, agents, strict=True):
            telemetry.plan(ac.id, plan_message(ac, pl, ag.n_scenarios + ag.n_rest, ag.mass_error))
        for aid, chk in unflyable(acs, plans, fc):
            telemetry.event(t0, 0, aid, EVENT, chk.describe())
    lw = LockstepWorld(scenario, world, plans, bus, run_id, telemetry, key, 0.0, bridge)
    try:
        for nd in nodes:
            nd.announce()
        lw.wait_ready(0.0)
        wr = lw.run(k_steps, t0, ts, progress)
        lw.stop_agents()
        for nd in nodes:
            nd.report()
        lw.report()
    finally:
        lw.close()
        for nd in nodes:
            nd.close()
        if own_bus and telemetry is None:
            bus.close()
    out = RunResult()
    out.world_frames = lw.dec.counts.as_dict()
    for i, (nd, ag) in enumerate(zip(nodes, agents, strict=True)):
        h = nd.history
        k_agent = len(h.bounds)
        bounds = np.array(h.bounds).reshape(k_agent, -1)
        solve = np.array(h.solve_ms)
        if k_agent < k_steps:  # the agent was lost: u = 0 from there on
            c = bounds.shape[1] if k_agent else 3
            bounds = np.vstack([bounds, np.full((k_steps - k_agent, c), np.nan)])
            solve = np.concatenate([solve, np.zeros(k_steps - k_agent)])
        fbs = list(h.fallbacks)
        if acs[i].id in wr.lost:
            k_lost = wr.lost[acs[i].id][0]
            fbs += [(k, f"agent lost at step {k_lost}") for k in range(k_lost, k_steps)]
        out.append(
            RunRecord(
                wr.t,
                wr.states[:, i].copy(),
                wr.inputs[:, i].copy(),
                wr.u[:, i].copy(),
                wr.xi[:, i].copy(),
                bounds,
                solve,
                fbs,
                ag.n_scenarios + ag.n_rest,
                ag.mass_error,
                acs[i].id,
                wr.tw[i],
                float(wr.t[wr.lost[acs[i].id][0]]) if acs[i].id in wr.lost else None,
                nd.dec.counts.as_dict(),
            )
        )
    return out


def lockstep_timing(scenario: Scenario, steps: int | None) -> tuple[float, float, int]:
    """(Ts, t0, K): every aircraft must share Ts and its first TW time (the lockstep)."""
    acs = scenario.aircraft
    ts, t0 = acs[0].controller.ts_s, acs[0].tws[0].t_s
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
    return ts, t0, int(steps if steps is not None else round(scenario.duration_s / ts))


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
        "agent_lost_at_s": rec.lost_at_s,
    }


def summary(
    scenario: Scenario,
    records: RunRecord | Sequence[RunRecord],
    world_frames: dict[str, int] | None = None,
) -> dict:
    """summary.json: the scenario, the seed, one entry per aircraft flown, and the MAVLink
    frames the world's and each agent's decoder accepted and dropped (by reason)."""
    recs = [records] if isinstance(records, RunRecord) else list(records)
    if world_frames is None:
        world_frames = getattr(records, "world_frames", None)
    by_id = {ac.id: ac for ac in scenario.aircraft}
    doc = {
        "scenario": scenario.name,
        "seed": scenario.seed,
        "aircraft": [
            aircraft_summary(by_id.get(r.aircraft_id, scenario.aircraft[0]), r) for r in recs
        ],
    }
    if world_frames is not None or any(r.frames is not None for r in recs):
        doc["frames"] = {
            "world": world_frames,
            "agents": {r.aircraft_id: r.frames for r in recs},
        }
    return doc


__all__ = [
    "RunError",
    "RunRecord",
    "run",
    "run_single",
    "scenario_count",
    "scenario_count_rest",
    "summary",
]
