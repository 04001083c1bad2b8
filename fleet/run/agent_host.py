"""`fleet agent`: host some aircraft's agents of a distributed run, from any machine that
reaches the router (fleet.run.distributed has the protocol).

The host checks the aircraft against its scenario file, claims them (a liveliness token each),
waits for the world's session answer to accept its claims (and for the world to fly the same
scenario file), then runs its agents in ``workers`` agent processes
(fleet.run.agent_process), each a client of the router. When one of them exits its aircraft's
claims are withdrawn, so the world learns at once that those agents are lost.
"""

from __future__ import annotations

import json
import os
import re
import socket
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path

from comms.keys import claim_key, parse_claim, session_key, world_key
from comms.zenoh_bus import Token, ZenohBus
from fleet.run.agent_process import KEY_ENV
from fleet.run.distributed import scenario_digest
from fleet.run.workers import split
from fleet.scenario import Scenario


class AgentHostError(RuntimeError):
    """The host cannot take part (names the aircraft, the file or the reason)."""


def host_name() -> str:
    """This host's name in claim keys: <hostname>-<pid>, key-safe."""
    raw = f"{socket.gethostname()}-{os.getpid()}"
    return re.sub(r"[^A-Za-z0-9_.\-]", "_", raw)


@dataclass
class AgentHost:
    scenario: Scenario
    scenario_path: Path
    router: str
    run_id: str
    aircraft: list[str]
    workers: int = 1
    key: bytes | None = None
    wait_s: float = 60.0
    # after the world's token goes, how long agents still running have to send their reports
    # and close (they exit on their own within ~0.3 s; on a loaded machine 2 s ran out)
    linger_s: float = 10.0

    def check(self) -> None:
        """AgentHostError unless every aircraft is in the scenario, once."""
        known = [ac.id for ac in self.scenario.aircraft]
        unknown = [a for a in self.aircraft if a not in known]
        if unknown:
            raise AgentHostError(
                f"{self.scenario.source}: no aircraft {', '.join(unknown)} "
                f"(its aircraft: {', '.join(known)})"
            )
        dup = sorted({a for a in self.aircraft if self.aircraft.count(a) > 1})
        if dup:
            raise AgentHostError(f"--aircraft: {', '.join(dup)} given twice")
        if not self.aircraft:
            raise AgentHostError("--aircraft: no aircraft given")

    def _accepted(self, bus: ZenohBus, host: str) -> dict:
        """Wait for the world's session answer to hold every claim of ours; its parameters."""
        deadline = time.monotonic() + self.wait_s
        digest = scenario_digest(self.scenario)
        while True:
            raw = bus.query(session_key(self.run_id), timeout_s=1.0)
            if raw is not None:
                info = json.loads(raw)
                if host in info["refused"]:
                    raise AgentHostError(f"run {self.run_id}: refused: {info['refused'][host]}")
                if info["scenario_sha256"] != digest:
                    raise AgentHostError(
                        f"{self.scenario.source}: not the scenario file the world of run "
                        f"{self.run_id} flies (SHA-256 differs)"
                    )
                if info["signed"] and self.key is None:
                    raise AgentHostError(
                        f"run {self.run_id} signs its MAVLink frames: give --key-file"
                    )
                others = {a: h for a, h in info["claims"].items() if a in self.aircraft}
                if all(others.get(a) == host for a in self.aircraft):
                    return info
            if time.monotonic() > deadline:
                raise AgentHostError(
                    f"no world of run {self.run_id} accepted the claims on {self.router} within "
                    f"{self.wait_s:g} s"
                )
            time.sleep(0.2)  # poll the world's session: it may not have started yet

    def run(self, log: object = sys.stderr) -> int:
        """Claim, wait for the world, run the agents; the exit status (0: all finished)."""
        self.check()
        host = host_name()
        bus = self._bus = ZenohBus(router=self.router)
        tokens: dict[str, Token] = {}
        try:
            held = {parse_claim(k) for k in bus.tokens(claim_key(self.run_id, "*", "*"))}
            taken = sorted(f"{a} (by host {h})" for a, h in held if a in self.aircraft)
            if taken:
                raise AgentHostError(f"run {self.run_id}: already claimed: {', '.join(taken)}")
            for a in self.aircraft:
                tokens[a] = bus.declare_token(claim_key(self.run_id, a, host))
            info = self._accepted(bus, host)
            print(f"run {self.run_id}: hosting {', '.join(self.aircraft)} as {host}", file=log)
            return self._agents(info, tokens)
        finally:
            for t in tokens.values():
                t.undeclare()
            bus.close()

    def _agents(self, info: dict, tokens: dict[str, Token]) -> int:
        env = dict(os.environ)
        env.pop(KEY_ENV, None)
        if self.key is not None:
            env[KEY_ENV] = self.key.hex()
        groups = [g for g in split(len(self.aircraft), max(1, self.workers)) if g]
        procs = []
        for g in groups:
            ids = [self.aircraft[i] for i in g]
            cmd = [
                sys.executable, "-m", "fleet.run.agent_process",
                "--scenario", str(self.scenario_path), "--run-id", self.run_id,
                "--seed", str(info["seed"]), "--wind-samples", str(info["wind_samples"]),
                "--traffic-log", str(info["traffic_log"]), "--router", self.router,
            ]  # fmt: skip
            for a in ids:
                cmd += ["--aircraft", a]
            procs.append((ids, subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL)))

        def watch(ids: list[str], p: subprocess.Popen) -> None:
            p.wait()
            for a in ids:  # the world learns at once that these agents are gone
                tokens[a].undeclare()

        world_gone = threading.Event()

        def on_world(key: str, alive: bool) -> None:
            if not alive:
                world_gone.set()

        sub = self._bus.watch_tokens(world_key(self.run_id), on_world)
        threads = [threading.Thread(target=watch, args=w, daemon=True) for w in procs]
        for t in threads:
            t.start()
        while any(t.is_alive() for t in threads):
            if world_gone.wait(0.5) and any(p.poll() is None for _, p in procs):
                end = time.monotonic() + self.linger_s  # their last messages (the reports)
                for _, p in procs:
                    try:
                        p.wait(max(0.0, end - time.monotonic()))
                    except subprocess.TimeoutExpired:
                        p.terminate()
        sub.undeclare()
        for t in threads:
            t.join()
        codes = [p.returncode for _, p in procs]
        if any(c != 0 for c in codes) and world_gone.is_set():
            print(f"run {self.run_id}: the world is gone; agents stopped", file=sys.stderr)
        return 0 if all(c == 0 for c in codes) else 1


__all__ = ["AgentHost", "AgentHostError", "host_name"]
