"""Runs across machines (`fleet run --mode distributed`): the world and the recorder here,
the agents wherever `fleet agent` hosts them, every session a client of Zenoh's router.

The control plane is Zenoh's own:

* an agent host claims each aircraft it hosts with a liveliness token
  (``twfleet/<run>/ctl/claim/<aircraft>/<host>``); it lives as long as the host does;
* the world answers queries on ``twfleet/<run>/ctl/session`` with the run's parameters
  (JSON: the scenario's SHA-256, the seed, the recording options, whether MAVLink is signed)
  and the claims it has accepted, so a host learns that its claims were accepted, or which
  host holds an aircraft it asked for;
* the world holds a liveliness token (``twfleet/<run>/ctl/world``): when it goes (the run
  ended, failed or the world died) the agent hosts stop;
* the first claim of an aircraft wins; a second is refused (the session answer names the
  holder and the refused host stops with that error); a claim of an aircraft the scenario
  does not have is refused too.

The world waits up to ``wait_agents_s`` for every aircraft to be claimed, before it writes
anything; an aircraft nobody claimed is an error that names it. Then it runs the lockstep as
the processes mode does; a host whose token goes (its process died, or its agent process for
that aircraft did) loses those aircraft's agents: u = 0, and the run completes.
"""

from __future__ import annotations

import hashlib
import json
import threading
from collections.abc import Callable
from dataclasses import dataclass, field

from comms.keys import claim_key, parse_claim, session_key, world_key
from comms.zenoh_bus import ZenohBus
from fleet.run.lockstep import WorldRecord
from fleet.run.prepare import PreparedRun, Progress, RunError
from fleet.run.processes import remote_lockstep
from fleet.scenario import Scenario
from logs.recording import Recording


class ClaimError(RunError):
    """Aircraft no agent host claimed in time (names them)."""


def scenario_digest(scenario: Scenario) -> str:
    """The SHA-256 of the scenario file's text: world and agents must fly the same file."""
    return hashlib.sha256(scenario.text.encode()).hexdigest()


@dataclass
class DistributedHost:
    """The world's side of a distributed run on ``bus`` (a ZenohBus, client of the router)."""

    bus: ZenohBus
    wait_agents_s: float = 60.0
    key: bytes | None = None
    timeout_s: float = 10.0
    startup_timeout_s: float = 120.0
    bridge: Callable[[bytes], None] | None = None
    wind_samples: int = 4
    traffic_log: int = 10
    claims: dict[str, str] = field(default_factory=dict)  # aircraft -> host
    refused: dict[str, str] = field(default_factory=dict)  # host -> reason
    gone: set[str] = field(default_factory=set)  # aircraft whose claim token went
    reports: dict[str, object] = field(default_factory=dict)
    started: bool = False

    def _session(self, prep: PreparedRun) -> bytes:
        with self._cond:
            return json.dumps(
                {
                    "scenario_sha256": scenario_digest(prep.scenario),
                    "seed": prep.scenario.seed,
                    "wind_samples": self.wind_samples,
                    "traffic_log": self.traffic_log,
                    "signed": self.key is not None,
                    "claims": dict(self.claims),
                    "refused": dict(self.refused),
                }
            ).encode()

    def gather(self, prep: PreparedRun, run_id: str) -> None:
        """Serve the session, take the claims; ClaimError naming every aircraft nobody
        claimed within ``wait_agents_s``."""
        ids = set(prep.ids)
        self._cond = threading.Condition()

        def on_token(key: str, alive: bool) -> None:
            try:
                aircraft, host = parse_claim(key)
            except ValueError:
                return
            with self._cond:
                holder = self.claims.get(aircraft)
                if alive and aircraft not in ids:
                    self.refused[host] = f"{aircraft}: no such aircraft in the run's scenario"
                elif alive and holder is None:
                    self.claims[aircraft] = host
                elif alive and holder != host:
                    self.refused[host] = f"{aircraft} is already claimed by host {holder}"
                elif not alive and holder == host:
                    if self.started:
                        self.gone.add(aircraft)
                    else:  # gone before the start: free to be claimed again
                        del self.claims[aircraft]
                self._cond.notify_all()

        self._serving = self.bus.serve(session_key(run_id), lambda: self._session(prep))
        self._token = self.bus.declare_token(world_key(run_id))
        self._watch = self.bus.watch_tokens(claim_key(run_id, "*", "*"), on_token)
        with self._cond:
            self._cond.wait_for(lambda: ids <= set(self.claims), timeout=self.wait_agents_s)
            missing = [a for a in prep.ids if a not in self.claims]
            if not missing:
                self.started = True
        if missing:
            self.close()
            raise ClaimError(
                f"no agent claimed {', '.join(missing)} within {self.wait_agents_s:g} s "
                f"(start `fleet agent SCENARIO --router ... --run-id {run_id} --aircraft "
                f"{','.join(missing)}` where they should run)"
            )

    def fly(
        self, prep: PreparedRun, recording: Recording, progress: Progress | None = None
    ) -> WorldRecord:
        def alive(aid: str) -> str | None:
            with self._cond:
                if aid in self.gone:
                    return f"its agent host {self.claims.get(aid)} is gone"
            return None

        try:
            return remote_lockstep(
                prep, recording, alive, key=self.key, timeout_s=self.timeout_s,
                startup_timeout_s=self.startup_timeout_s, bridge=self.bridge,
                reports=self.reports, progress=progress,
            )  # fmt: skip
        finally:
            self.close()

    def close(self) -> None:
        for s in ("_watch", "_serving", "_token"):
            if getattr(self, s, None) is not None:
                getattr(self, s).undeclare()


__all__ = ["ClaimError", "DistributedHost", "scenario_digest"]
