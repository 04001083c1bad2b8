"""Preparing a run, once, for any host: the lockstep timing, the truth wind, the world, every
plan and its Plan message, and the events of references the forecast makes unflyable
(``prepare`` -> ``PreparedRun``); the Recording of a run of a scenario (``recording_for``);
and what a host is (``Host``: flies a PreparedRun into a Recording)."""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Sequence
from dataclasses import KW_ONLY, dataclass
from typing import Protocol

from agents.trajectory import Trajectory
from fleet.run.agents import mass_error, plan_message, scenarios_used
from fleet.run.lockstep import WorldRecord
from fleet.run.threads import single_blas_thread
from fleet.scenario import AircraftConfig, Scenario
from fleet.scenario.planning import plan_aircraft
from fleet.world.airspeed import EVENT, unflyable
from fleet.world.plant import World, world_from_scenario
from fleet.world.wind.build import build_truth_wind
from fleet.world.wind.truth import TruthWind
from logs.provenance import run_metadata
from logs.recording import Recording

Progress = Callable[[int, int], None]


class RunError(ValueError):
    """The scenario cannot be flown as one lockstep run (names the field and the reason)."""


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


@dataclass
class PreparedRun:
    """Everything a host needs to fly a scenario, computed once."""

    scenario: Scenario
    ts: float
    t0: float
    steps: int
    _: KW_ONLY
    wind: TruthWind
    world: World
    plans: list[Trajectory]
    plan_messages: list[tuple[str, object]]  # (aircraft id, Plan)
    events: list[tuple[str, str, str]]  # (aircraft id, kind, reason) at t0, before the flight
    timing: dict[str, float] = dataclasses.field(default_factory=dict)  # wind_s, planning_s

    @property
    def ids(self) -> list[str]:
        return [ac.id for ac in self.scenario.aircraft]

    @property
    def origin(self) -> tuple[float, float, float]:
        o = self.scenario.origin
        return (o.lat_deg, o.lon_deg, o.alt_m)

    def recording(self, run_id: str, **kw: object) -> Recording:
        """A Recording of this run (keywords as logs.recording.Recording's)."""
        return recording_for(self.scenario, run_id, **kw)


def recording_for(scenario: Scenario, run_id: str, **kw: object) -> Recording:
    """A Recording of a run of ``scenario``: its aircraft, origin, provenance metadata (plus
    ``metadata=``) and scenario text (other keywords as logs.recording.Recording's)."""
    sc = scenario
    ids = [ac.id for ac in sc.aircraft]
    o = sc.origin
    meta = run_metadata(sc.name, sc.source, sc.seed, ids)
    meta.update(kw.pop("metadata", {}))  # type: ignore[arg-type]
    return Recording(
        run_id, ids, (o.lat_deg, o.lon_deg, o.alt_m), meta, scenario_text=sc.text, **kw
    )  # type: ignore[arg-type]


MIN_PLANS_PER_WORKER = 8  # planning an aircraft takes ~16 ms; a worker process ~0.1 s


def plan_all(acs: Sequence[AircraftConfig], workers: int = 1) -> list[Trajectory]:
    """Every aircraft's plan, in order; in ``workers`` processes when there are enough to pay
    for them (planning is deterministic: the same plans either way)."""
    n = max(1, min(int(workers), len(acs) // MIN_PLANS_PER_WORKER))
    if n == 1:
        return [plan_aircraft(ac) for ac in acs]
    from concurrent.futures import ProcessPoolExecutor

    with ProcessPoolExecutor(max_workers=n, initializer=single_blas_thread) as ex:
        return list(ex.map(plan_aircraft, acs, chunksize=max(1, len(acs) // (4 * n))))


def prepare(
    scenario: Scenario,
    steps: int | None = None,
    seed: int | None = None,
    truth_wind: TruthWind | None = None,
    *,
    workers: int = 1,
) -> PreparedRun:
    """The timing, the truth wind (``truth_wind`` replaces the scenario's, e.g. with a gust the
    models do not know; the agents' forecast stays the scenario's), the world, every plan
    (in ``workers`` processes for many aircraft) and its message, and the events of
    references the forecast makes unflyable."""
    if seed is not None:
        scenario = dataclasses.replace(scenario, seed=int(seed))
    ts, t0, k = lockstep_timing(scenario, steps)
    t_start = time.perf_counter()
    wind = truth_wind if truth_wind is not None else build_truth_wind(scenario)
    world = world_from_scenario(scenario, wind)
    t_wind = time.perf_counter()
    acs = scenario.aircraft
    plans = plan_all(acs, workers)
    t_plans = time.perf_counter()
    messages = [
        (
            ac.id,
            plan_message(ac, pl, scenarios_used(ac, wind.forecast), mass_error(scenario, ac)),
        )
        for ac, pl in zip(acs, plans, strict=True)
    ]
    events = [(aid, EVENT, chk.describe()) for aid, chk in unflyable(acs, plans, wind.forecast)]
    return PreparedRun(
        scenario,
        ts,
        t0,
        k,
        wind=wind,
        world=world,
        plans=plans,
        plan_messages=messages,
        events=events,
        timing={"wind_s": t_wind - t_start, "planning_s": t_plans - t_wind},
    )


class Host(Protocol):
    """Where the agents run: flies a prepared run into a recording."""

    def fly(
        self, prep: PreparedRun, recording: Recording, progress: Progress | None
    ) -> WorldRecord: ...


__all__ = [
    "Host",
    "PreparedRun",
    "Progress",
    "RunError",
    "lockstep_timing",
    "prepare",
    "recording_for",
]
