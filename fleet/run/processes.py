"""The processes host (`fleet run --mode processes`): the world and the recorder in this
process, every agent in its own OS process (fleet.run.agent_process), all over Zenoh, in
lockstep.

The world's Zenoh session (the recording's bus) listens on tcp/127.0.0.1:<free port> (or, with
``router``, every session is a client of that zenohd router, for runs across machines); the
agents connect to it. MAVLink frames are signed with the run's key (on by default here). An
agent that does not announce its plan within ``startup_timeout_s``, whose process exits, or
that does not answer a step within ``timeout_s`` is lost: its aircraft flies on with u = 0
and the run completes. What the agents publish is recorded too: each one's AgentReport says
how many messages it published, which the recording then expects.
"""

from __future__ import annotations

import os
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import KW_ONLY, dataclass, field
from pathlib import Path

from comms.keys import aircraft_key, parse_key
from fleet.run.agent_process import KEY_ENV
from fleet.run.lockstep import LockstepWorld, WorldRecord
from fleet.run.prepare import PreparedRun, Progress
from fleet.scenario import Scenario
from logs import schema as S
from logs.recording import Recording


def _portable_text(sc: Scenario) -> str:
    """The scenario's text for the agent processes' copy in the work folder: its GRIB2 paths
    (relative to the scenario's own folder) made absolute."""
    if not sc.wind.grib2:
        return sc.text
    import tomllib

    import tomli_w

    data = tomllib.loads(sc.text)
    data["wind"]["grib2"] = list(sc.wind.grib2)
    return tomli_w.dumps(data)


@dataclass
class ProcessesHost:
    """Agents in ``agents_per_process``-sized groups of OS processes; ``workdir`` gets the
    scenario copy they read and one log file per process."""

    workdir: Path
    key: bytes | None = None
    timeout_s: float = 10.0
    startup_timeout_s: float = 120.0
    _: KW_ONLY
    agents_per_process: int = 1
    router: str | None = None
    bridge: Callable[[bytes], None] | None = None
    traffic_log: int = 10
    reports: dict[str, object] = field(default_factory=dict)  # id -> AgentReport
    exit_codes: dict[str, int | None] = field(default_factory=dict)
    pids: dict[str, int] = field(default_factory=dict)  # id -> its agent process, once spawned
    startup_s: float = 0.0

    def _command(
        self, prep: PreparedRun, rec: Recording, sc_file: Path, ids: list[str]
    ) -> list[str]:
        cmd = [
            sys.executable, "-m", "fleet.run.agent_process", "--scenario", str(sc_file),
            "--run-id", rec.run_id, "--seed", str(prep.scenario.seed),
            "--wind-samples", str(rec.publisher.wind_samples),
            "--traffic-log", str(self.traffic_log),
        ]  # fmt: skip
        for c in [] if self.router else list(getattr(rec.bus, "listen", [])):
            cmd += ["--connect", c]
        if self.router:
            cmd += ["--router", self.router]
        for aid in ids:
            cmd += ["--aircraft", aid]
        return cmd

    def fly(
        self, prep: PreparedRun, recording: Recording, progress: Progress | None = None
    ) -> WorldRecord:
        sc, ids = prep.scenario, prep.ids
        self.workdir.mkdir(parents=True, exist_ok=True)
        sc_file = self.workdir / "scenario.toml"
        sc_file.write_text(_portable_text(sc))
        n = self.agents_per_process
        groups = [ids[i : i + n] for i in range(0, len(ids), n)]
        env = dict(os.environ)
        env.pop(KEY_ENV, None)
        if self.key is not None:
            env[KEY_ENV] = self.key.hex()
        procs: dict[str, subprocess.Popen] = {}
        logs = []
        t_start = time.monotonic()
        for g in groups:
            log = open(self.workdir / f"agent-{g[0]}.log", "wb")  # noqa: SIM115 (closed below)
            logs.append(log)
            p = subprocess.Popen(
                self._command(prep, recording, sc_file, g), env=env, stdout=log,
                stderr=subprocess.STDOUT,
            )  # fmt: skip
            for aid in g:
                procs[aid] = p
                self.pids[aid] = p.pid

        def alive(aid: str) -> str | None:
            rc = procs[aid].poll()
            return None if rc is None else f"agent process exited with status {rc}"

        try:
            wr = remote_lockstep(
                prep, recording, alive, key=self.key, timeout_s=self.timeout_s,
                startup_timeout_s=self.startup_timeout_s, bridge=self.bridge,
                reports=self.reports, progress=progress,
                on_ready=lambda: setattr(self, "startup_s", time.monotonic() - t_start),
            )  # fmt: skip
        finally:
            deadline = time.monotonic() + 10.0
            for p in set(procs.values()):
                try:
                    p.wait(timeout=max(0.1, deadline - time.monotonic()))
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.wait()
            for log in logs:
                log.close()
        self.exit_codes = {a: procs[a].returncode for a in ids}
        return wr


def remote_lockstep(
    prep: PreparedRun,
    recording: Recording,
    alive: Callable[[str], str | None],
    *,
    key: bytes | None,
    timeout_s: float,
    startup_timeout_s: float,
    bridge: Callable[[bytes], None] | None,
    reports: dict[str, object],
    progress: Progress | None = None,
    on_ready: Callable[[], None] | None = None,
) -> WorldRecord:
    """The world's side with agents elsewhere (their processes, here or on other machines):
    wait for the plans, fly the lockstep, end it, collect the AgentReports into ``reports``
    and tell the recording how many messages the agents published."""
    sc, bus, pub, run_id = prep.scenario, recording.bus, recording.publisher, recording.run_id
    ids = prep.ids
    got_reports = threading.Condition()

    def on_report(k: str, payload: bytes) -> None:
        aid = parse_key(k).aircraft_id
        if aid in ids:
            with got_reports:
                reports[aid] = S.AgentReport.FromString(payload)
                got_reports.notify_all()

    sub = bus.subscribe(aircraft_key(run_id, "*", "report"), on_report)
    lw = LockstepWorld(
        sc, prep.world, prep.plans, bus, run_id=run_id, telemetry=pub, key=key,
        timeout_s=timeout_s, bridge=bridge, alive=alive,
    )  # fmt: skip
    try:
        for aid in lw.wait_ready(startup_timeout_s):
            pub.event(prep.t0, 0, aid, "agent_lost", lw.lost[aid][1])
        if on_ready is not None:
            on_ready()
        wr = lw.run(prep.steps, prep.t0, prep.ts, progress)
        lw.stop_agents()
        live = [a for a in ids if a not in wr.lost]
        with got_reports:
            got_reports.wait_for(lambda: all(a in reports for a in live), timeout=10.0)
        lw.report()
    finally:
        lw.close()
        sub.undeclare()
    # each reporting agent's messages and its report; a lost one's cannot be counted
    recording.expect(sum(int(r.telemetry_published) + 1 for r in reports.values()))
    if wr.lost:
        recording.allow_short()
    return wr


__all__ = ["ProcessesHost", "remote_lockstep"]
