"""summary.json recomputed from a run's MCAP alone (`fleet summary RUN.mcap`).

The scenario comes from the log's attachment (its verbatim text, with the seed the run used);
every number comes from the recorded messages, so the result equals the live run's summary
key for key. Nothing is re-simulated.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from fleet.run.session import RunRecord, summary
from fleet.scenario import Scenario, ScenarioError, parse_scenario
from logs.reader import AircraftLog, LogError, RunLog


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
    k = len(a.inputs)
    plan = a.plan
    return RunRecord(
        t=a.t,
        states=a.state,
        inputs=a.inputs,
        u=a.u,
        xi=a.xi,
        bounds=a.bounds[:, 0, :] if k else np.zeros((0, 3)),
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


__all__ = ["record_from_log", "scenario_from_log", "summary_from_log"]
