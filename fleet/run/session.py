"""The run session: ``prepare`` a scenario (the lockstep timing, the truth wind, the world, the
plans, their Plan messages and the unflyable-reference events), then ``fly`` it with a host
(fleet.run.inprocess: the agents in this process; fleet.run.processes: in their own, over
Zenoh) into a logs.recording.Recording. Every result is computed from what was recorded
(fleet.analysis.summary), in every mode.

``run`` and ``run_single`` fly in-process into a memory-only recording and return the
RunRecords of fleet.analysis.summary; ``run_to_directory`` is ``fleet run``: the MCAP file,
summary.json and the outcome to print.
"""

from __future__ import annotations

import dataclasses
import json
import re
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol

from agents.trajectory import Trajectory
from comms.bus import Bus
from fleet.analysis.summary import RunRecord, record_from_log, summary_from_log
from fleet.run.agents import mass_error, plan_message, scenario_count, scenario_count_rest
from fleet.run.lockstep import WorldRecord
from fleet.scenario import Scenario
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
    wind: TruthWind
    world: World
    plans: list[Trajectory]
    plan_messages: list[tuple[str, object]]  # (aircraft id, Plan)
    events: list[tuple[str, str, str]]  # (aircraft id, kind, reason) at t0, before the flight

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
    return Recording(run_id, ids, (o.lat_deg, o.lon_deg, o.alt_m), meta, sc.text, **kw)  # type: ignore[arg-type]


def prepare(
    scenario: Scenario,
    steps: int | None = None,
    seed: int | None = None,
    truth_wind: TruthWind | None = None,
) -> PreparedRun:
    """The timing, the truth wind (``truth_wind`` replaces the scenario's, e.g. with a gust the
    models do not know; the agents' forecast stays the scenario's), the world, every plan and
    its message, and the events of references the forecast makes unflyable."""
    if seed is not None:
        scenario = dataclasses.replace(scenario, seed=int(seed))
    ts, t0, k = lockstep_timing(scenario, steps)
    wind = truth_wind if truth_wind is not None else build_truth_wind(scenario)
    world = world_from_scenario(scenario, wind)
    acs = scenario.aircraft
    plans = [plan_aircraft(ac) for ac in acs]
    messages = [
        (
            ac.id,
            plan_message(
                ac, pl, scenario_count(ac) + scenario_count_rest(ac), mass_error(scenario, ac)
            ),
        )
        for ac, pl in zip(acs, plans, strict=True)
    ]
    events = [(aid, EVENT, chk.describe()) for aid, chk in unflyable(acs, plans, wind.forecast)]
    return PreparedRun(scenario, ts, t0, k, wind, world, plans, messages, events)


class Host(Protocol):
    """Where the agents run: flies a prepared run into a recording."""

    def fly(
        self, prep: PreparedRun, recording: Recording, progress: Progress | None
    ) -> WorldRecord: ...


def fly(
    prep: PreparedRun, host: Host, recording: Recording, progress: Progress | None = None
) -> WorldRecord:
    """Publish the plans and the start events, then let ``host`` fly the lockstep."""
    pub = recording.publisher
    for aid, msg in prep.plan_messages:
        pub.plan(aid, msg)
    for aid, kind, reason in prep.events:
        pub.event(prep.t0, 0, aid, kind, reason)
    return host.fly(prep, recording, progress)


class RunResult(list):
    """The RunRecords of a run (a list), with the world decoder's frame counts."""

    world_frames: dict[str, int] | None = None


def records(recording: Recording) -> RunResult:
    """The RunRecords of every aircraft with a recorded step, from the recording."""
    log = recording.log()
    out = RunResult(
        record_from_log(a, log.events) for a in log.aircraft.values() if len(a.inputs) > 0
    )
    wr = log.world_report
    out.world_frames = (
        None if wr is None else {k: v for k, v in wr.items() if k != "telemetry_published"}
    )
    return out


def run(
    scenario: Scenario,
    steps: int | None = None,
    seed: int | None = None,
    truth_wind: TruthWind | None = None,
    *,
    recording: Recording | None = None,
    progress: Progress | None = None,
    key: bytes | None = None,
    bridge: Callable[[bytes], None] | None = None,
    traffic_log: int = 10,
    run_id: str = "run",
) -> RunResult:
    """Fly every aircraft of the scenario in this process (fleet.run.inprocess) and return
    their RunRecords, computed from the recording (``recording``, or one in memory).
    ``key`` signs every MAVLink frame; ``bridge`` receives every aircraft's HEARTBEAT and
    ADSB_VEHICLE each step; ``progress(k, K)`` is called after each step."""
    from fleet.run.inprocess import InProcessHost

    if recording is not None and seed is not None:
        raise ValueError("run: give the seed to the scenario the recording was made for")
    prep = prepare(scenario, steps, seed, truth_wind)
    host = InProcessHost(key=key, bridge=bridge, traffic_log=traffic_log)
    if recording is not None:
        fly(prep, host, recording, progress)
        return records(recording)
    with prep.recording(run_id) as rec:
        fly(prep, host, rec, progress)
    return records(rec)


def run_single(
    scenario: Scenario,
    steps: int | None = None,
    seed: int | None = None,
    truth_wind: TruthWind | None = None,
) -> RunRecord:
    """Fly the scenario's first aircraft alone (see ``run``)."""
    one = dataclasses.replace(scenario, aircraft=scenario.aircraft[:1])
    return run(one, steps, seed, truth_wind)[0]


def default_run_id(name: str, seed: int) -> str:
    """<scenario>-<seed>, with every character a run id cannot hold replaced by '_'."""
    return re.sub(r"[^A-Za-z0-9_.\-]", "_", f"{name}-{seed}")


@dataclass
class RunOutcome:
    """What ``fleet run`` wrote and prints."""

    summary: dict
    summary_path: Path
    mcap_path: Path
    recorded: int
    wall_s: float
    lost: list[str] = field(default_factory=list)


def run_to_directory(
    scenario: Scenario,
    out: Path,
    host: Host,
    *,
    bus: Bus | None = None,
    steps: int | None = None,
    run_id: str | None = None,
    metadata: dict[str, str] | None = None,
    wind_samples: int = 4,
    chunk_s: float = 5.0,
    on_event: Callable[[float, str, str, str], None] | None = None,
    progress: Progress | None = None,
) -> RunOutcome:
    """``fleet run``: fly ``scenario`` with ``host`` on ``bus`` (an in-process one by default),
    record OUT/run.mcap and write OUT/summary.json, both from the same records."""
    t0 = time.perf_counter()
    prep = prepare(scenario, steps)
    rid = run_id or default_run_id(scenario.name, scenario.seed)
    out.mkdir(parents=True, exist_ok=True)
    with prep.recording(
        rid, bus=bus, path=out / "run.mcap", chunk_s=chunk_s, wind_samples=wind_samples,
        on_event=on_event, metadata=metadata or {},
    ) as rec:  # fmt: skip
        world = fly(prep, host, rec, progress)
    doc = summary_from_log(rec.log())
    path = out / "summary.json"
    path.write_text(json.dumps(doc, indent=2))
    return RunOutcome(
        doc, path, out / "run.mcap", rec.recorder.recorded, time.perf_counter() - t0,
        sorted(world.lost),
    )  # fmt: skip


__all__ = [
    "Host",
    "PreparedRun",
    "RunError",
    "RunOutcome",
    "RunResult",
    "default_run_id",
    "fly",
    "lockstep_timing",
    "prepare",
    "records",
    "recording_for",
    "run",
    "run_single",
    "run_to_directory",
]
