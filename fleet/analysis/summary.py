"""A run's results, all of them computed from its recorded messages: summary.json (the
stable contract), per aircraft the RunRecord arrays it is computed from, and the scenario of
a log (its attachment, with the seed the run used).

A live run decodes the records its recorder kept in memory, ``fleet summary RUN.mcap`` the
file: the same decoding (logs.reader.run_log) of the same messages, so the two cannot differ.
Nothing is re-simulated.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import KW_ONLY, dataclass

import numpy as np

from agents.limits import Limits
from fleet.scenario import AircraftConfig, Scenario, ScenarioError, parse_scenario
from fleet.world.tracking import tw_compliance
from logs.reader import AircraftLog, LogError, RunLog


@dataclass
class RunRecord:
    t: np.ndarray  # (K+1,)
    states: np.ndarray  # (K+1, 7) true
    inputs: np.ndarray  # (K, 4)
    u: np.ndarray  # (K, 3)
    _: KW_ONLY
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


def scenario_from_log(log: RunLog) -> Scenario:
    source = f"{log.contents.path}:scenario.toml"
    if not log.scenario_text:
        raise LogError(f"{log.contents.path}: the log carries no scenario attachment")
    try:
        sc = parse_scenario(log.scenario_text, source=source)
    except ScenarioError as exc:
        raise LogError(f"{log.contents.path}: its scenario attachment is invalid: {exc}") from exc
    seed = log.metadata.get("seed")
    return dataclasses.replace(sc, seed=int(seed)) if seed is not None else sc


def _frames(report: dict[str, int] | None) -> dict[str, int] | None:
    if report is None:
        return None
    return {k: v for k, v in report.items() if k != "telemetry_published"}


def record_from_log(a: AircraftLog, events: list[dict] | None = None) -> RunRecord:
    """One aircraft's arrays from its log: what the world applied, the agent's bounds and
    solve times where it sent them, its fallbacks and when it was lost."""
    k = len(a.inputs)
    plan = a.plan
    return RunRecord(
        t=a.t,
        states=a.state,
        inputs=a.inputs,
        u=a.u,
        xi=a.xi,
        # the first-step bounds; NaN where the agent sent none (lost from the start)
        bounds=a.bounds[:, 0, :] if a.bounds.shape[1] else np.full((k, a.bounds.shape[2]), np.nan),
        solve_ms=a.solve_ms,
        fallbacks=[(i, r) for i, r in enumerate(a.fallback) if r],
        n_scenarios=int(plan.n_scenarios) if plan is not None else int(a.n_scenarios[0]),
        mass_error=float(plan.mass_error) if plan is not None else 1.0,
        aircraft_id=a.id,
        tw=a.tw_crossings,
        lost_at_s=next(
            (
                e["t_s"]
                for e in events or []
                if e["kind"] == "agent_lost" and e["aircraft_id"] == a.id
            ),
            None,
        ),
        frames=_frames(a.report),
    )


def summary_from_log(log: RunLog) -> dict:
    sc = scenario_from_log(log)
    recs = [record_from_log(a, log.events) for a in log.aircraft.values() if len(a.inputs) > 0]
    if not recs:
        raise LogError(f"{log.contents.path}: no complete control step recorded")
    return summary(sc, recs, _frames(log.world_report))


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
    "RunRecord",
    "aircraft_summary",
    "limit_ratios",
    "record_from_log",
    "scenario_from_log",
    "summary",
    "summary_from_log",
]
