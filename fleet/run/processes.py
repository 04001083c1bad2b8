"""`fleet run --mode processes`: the world and the recorder in this process, every agent in its
own OS process (fleet.run.agent_process), all over Zenoh, in lockstep.

The world's Zenoh session listens on tcp/127.0.0.1:<free port> (or, with ``router``, every
session is a client of that zenohd router, for runs across machines); the agents connect to
it. MAVLink frames are signed with the run's key (on by default here). An agent that does not
announce its plan within ``startup_timeout_s``, whose process exits, or that does not answer a
step within ``timeout_s`` is lost: its aircraft flies on with u = 0 and the run completes.
"""

from __future__ import annotations

import os
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from comms.keys import aircraft_key, parse_key
from comms.zenoh_bus import ZenohBus
from fleet.run.agent_process import KEY_ENV
from fleet.run.agents import mass_error, plan_message, scenario_count, scenario_count_rest
from fleet.run.lockstep import LockstepWorld, WorldRecord
from fleet.run.session import lockstep_timing
from fleet.scenario import Scenario
from fleet.scenario.planning import plan_aircraft
from fleet.world.airspeed import EVENT, unflyable
from fleet.world.plant import world_from_scenario
from fleet.world.wind.build import build_truth_wind
from logs import schema as S
from logs.publisher import Telemetry


@dataclass
class ProcessRun:
    world: WorldRecord
    reports: dict[str, object] = field(default_factory=dict)  # id -> AgentReport
    exit_codes: dict[str, int | None] = field(default_factory=dict)
    startup_s: float = 0.0

    def expected_telemetry(self, world_published: int) -> int:
        """Messages the recorder should hold: the world's, and each reporting agent's plus
        its report."""
        return world_published + sum(int(r.telemetry_published) + 1 for r in self.reports.values())


def run_processes(
    scenario: Scenario,
    bus: ZenohBus,
    telemetry: Telemetry,
    workdir: Path,
    steps: int | None = None,
    key: bytes | None = None,
    timeout_s: float = 10.0,
    startup_timeout_s: float = 120.0,
    agents_per_process: int = 1,
    router: str | None = None,
    bridge: Callable[[bytes], None] | None = None,
    progress: Callable[[int, int], None] | None = None,
    traffic_log: int = 10,
) -> ProcessRun:
    """Fly the scenario with agents in their own processes. ``bus`` is the world's session
    (listening where the agents connect: ``bus.listen`` or ``router``); ``workdir`` gets the
    scenario copy the agents read and one log file per agent process."""
    ts, t0, k_steps = lockstep_timing(scenario, steps)
    acs = scenario.aircraft
    ids = [ac.id for ac in acs]
    run_id = telemetry.run_id
    workdir.mkdir(parents=True, exist_ok=True)
    sc_file = workdir / "scenario.toml"
    sc_file.write_text(scenario.text)
    world = world_from_scenario(scenario, build_truth_wind(scenario))
    plans = [plan_aircraft(ac) for ac in acs]
    for ac, pl in zip(acs, plans, strict=True):
        n = scenario_count(ac) + scenario_count_rest(ac)
        telemetry.plan(ac.id, plan_message(ac, pl, n, mass_error(scenario, ac)))
    for aid, chk in unflyable(acs, plans, world.wind.forecast):
        telemetry.event(t0, 0, aid, EVENT, chk.describe())

    groups = [ids[i : i + agents_per_process] for i in range(0, len(ids), agents_per_process)]
    env = dict(os.environ)
    env.pop(KEY_ENV, None)
    if key is not None:
        env[KEY_ENV] = key.hex()
    procs: dict[str, subprocess.Popen] = {}
    logs = []
    connect = [] if router else list(bus.listen)
    t_start = time.monotonic()
    for g in groups:
        cmd = [
            sys.executable,
            "-m",
            "fleet.run.agent_process",
            "--scenario",
            str(sc_file),
            "--run-id",
            run_id,
            "--seed",
            str(scenario.seed),
            "--wind-samples",
            str(telemetry.wind_samples),
            "--traffic-log",
            str(traffic_log),
        ]
        for c in connect:
            cmd += ["--connect", c]
        if router:
            cmd += ["--router", router]
        for aid in g:
            cmd += ["--aircraft", aid]
        log = open(workdir / f"agent-{g[0]}.log", "wb")  # noqa: SIM115 (closed below)
        logs.append(log)
        p = subprocess.Popen(cmd, env=env, stdout=log, stderr=subprocess.STDOUT)
        for aid in g:
            procs[aid] = p

    def alive(aid: str) -> str | None:
        rc = procs[aid].poll()
        return None if rc is None else f"agent process exited with status {rc}"

    reports: dict[str, object] = {}
    got_reports = threading.Condition()

    def on_report(key_: str, payload: bytes) -> None:
        aid = parse_key(key_).aircraft_id
        if aid in procs:
            with got_reports:
                reports[aid] = S.AgentReport.FromString(payload)
                got_reports.notify_all()

    sub = bus.subscribe(aircraft_key(run_id, "*", "report"), on_report)
    lw = LockstepWorld(
        scenario, world, plans, bus, run_id, telemetry, key, timeout_s, bridge, alive
    )
    try:
        for aid in lw.wait_ready(startup_timeout_s):
            telemetry.event(t0, 0, aid, "agent_lost", lw.lost[aid][1])
        startup = time.monotonic() - t_start
        wr = lw.run(k_steps, t0, ts, progress)
        lw.stop_agents()
        live = [a for a in ids if a not in wr.lost]
        with got_reports:
            got_reports.wait_for(lambda: all(a in reports for a in live), timeout=10.0)
        lw.report()
    finally:
        lw.close()
        deadline = time.monotonic() + 10.0
        for p in set(procs.values()):
            try:
                p.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
        for log in logs:
            log.close()
        time.sleep(0.1)
        sub.undeclare()
    return ProcessRun(wr, reports, {a: procs[a].returncode for a in ids}, startup)


__all__ = ["ProcessRun", "run_processes"]
