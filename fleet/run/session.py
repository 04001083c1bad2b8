"""The run session: ``prepare`` a scenario (fleet.run.prepare: the lockstep timing, the truth
wind, the world, the plans, their Plan messages and the unflyable-reference events), then
``fly`` it with a host (fleet.run.inprocess: the agents in this process; fleet.run.processes:
in their own, over Zenoh) into a logs.recording.Recording. Every result is computed from what
was recorded (fleet.analysis.summary), in every mode.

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
from dataclasses import KW_ONLY, dataclass, field
from pathlib import Path

from comms.bus import Bus
from fleet.analysis.summary import RunRecord, record_from_log, summary_from_log
from fleet.run.inprocess import InProcessHost
from fleet.run.lockstep import WorldRecord
from fleet.run.prepare import (
    Host,
    PreparedRun,
    Progress,
    RunError,
    lockstep_timing,
    prepare,
    recording_for,
)
from fleet.scenario import Scenario
from fleet.world.wind.truth import TruthWind
from logs.recording import Recording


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
    payloads: bool = False,
) -> RunResult:
    """Fly every aircraft of the scenario in this process (fleet.run.inprocess) and return
    their RunRecords, computed from the recording (``recording``, or one in memory).
    ``key`` signs every MAVLink frame; ``bridge`` receives every aircraft's HEARTBEAT and
    ADSB_VEHICLE each step; ``progress(k, K)`` is called after each step. ``payloads``: each
    agent parses its own payload from the bus (InProcessHost.payloads), the same run."""
    if recording is not None and seed is not None:
        raise ValueError("run: give the seed to the scenario the recording was made for")
    prep = prepare(scenario, steps, seed, truth_wind)
    host = InProcessHost(key=key, bridge=bridge, traffic_log=traffic_log, payloads=payloads)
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
    _: KW_ONLY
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
    plan_workers: int = 1,
) -> RunOutcome:
    """``fleet run``: fly ``scenario`` with ``host`` on ``bus`` (an in-process one by default),
    record OUT/run.mcap and write OUT/summary.json, both from the same records (the plans made
    in ``plan_workers`` processes)."""
    t0 = time.perf_counter()
    prep = prepare(scenario, steps, workers=plan_workers)
    rid = run_id or default_run_id(scenario.name, scenario.seed)
    gather = getattr(host, "gather", None)
    if gather is not None:  # a host that must assemble its agents first: nothing written yet
        gather(prep, rid)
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
        doc, path, out / "run.mcap", rec.recorder.recorded, wall_s=time.perf_counter() - t0,
        lost=sorted(world.lost),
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
