"""The in-process host on several cores (`fleet run --workers N`): the world and the recorder
in this process, the agents split into N worker processes, each running its agents' nodes on
its own in-process bus exactly as the in-process host does. A pipe per worker carries the
bus messages across: this process sends each agent's state payload to the worker that hosts
it; a worker sends back, in the order they were published, every message its agents
published (MAVLink commands and plans, protobuf telemetry), and this process publishes them
on the run's bus, where the world and the recorder take them as from local agents.

The agents are the same objects fed the same bytes: results are bit-identical to one worker
(only the interleaving of the agents' telemetry in the MCAP differs). A worker that dies
loses its agents (their aircraft fly on with u = 0) and the run completes.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from multiprocessing.connection import Connection

import numpy as np

from comms.bus import InProcessBus
from comms.keys import MAV, everything, mav_key, parse_key
from comms.mavlink.codec import FrameCache, MavDecoder
from fleet.run.agents import ensemble_of, make_agent
from fleet.run.lockstep import LockstepWorld, StepTraffic, WorldRecord
from fleet.run.node import AgentNode, delivery, prejudge
from fleet.run.prepare import PreparedRun, Progress
from fleet.scenario import Scenario
from logs.publisher import Publisher
from logs.recording import Recording

MIN_AGENTS_PER_WORKER = 4  # below this a worker costs more (fork, pipe) than it saves


def cores() -> int:
    """The cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def worker_count(requested: int, aircraft: int) -> int:
    """How many workers pay for themselves: at most ``requested``, at least
    MIN_AGENTS_PER_WORKER agents each; 1 means the plain in-process host."""
    return max(1, min(int(requested), aircraft // MIN_AGENTS_PER_WORKER))


def split(n: int, parts: int) -> list[list[int]]:
    """0..n-1 in ``parts`` contiguous groups of sizes differing by at most one."""
    edges = np.linspace(0, n, parts + 1).round().astype(int)
    return [list(range(a, b)) for a, b in zip(edges[:-1], edges[1:], strict=True)]


@dataclass
class _WorkerSetup:
    scenario: Scenario
    indices: list[int]
    plans: list[object]
    forecast: object
    run_id: str
    origin: tuple[float, float, float]
    key: bytes | None
    traffic_log: int
    wind_samples: int
    ensemble: object = None  # the forecast's members' deviations (wind_model "ensemble")


STEP = "\x00step"  # the key of a step's traffic sent whole (no bus key starts with NUL)
# the key of another worker's agent's command payload, sent on as soon as it arrives: its
# intent is forwarded with the next step, and the worker decodes and judges it while it waits
PRE = "\x00pre"


def _serve(conn: Connection, w: _WorkerSetup) -> None:
    """A worker: its agents' nodes on a local bus; each payload in, what they published out."""
    from fleet.run.threads import single_blas_thread

    single_blas_thread()
    sc, ids = w.scenario, [w.scenario.aircraft[i].id for i in w.indices]
    bus = InProcessBus()
    pub = Publisher(bus, w.run_id, ids, w.origin, wind_samples=w.wind_samples)
    out: list[tuple[str, bytes]] = []

    def keep(key: str, payload: bytes) -> None:
        k = parse_key(key)
        if not (k.family == MAV and k.channel == "state"):  # what came in is not sent back
            out.append((key, payload))

    bus.subscribe(everything(w.run_id), keep)
    frames = FrameCache(w.key)
    nodes = [
        AgentNode(
            make_agent(sc, sc.aircraft[i], plan, w.forecast, w.ensemble),
            aircraft_id=sc.aircraft[i].id,
            index=i,
            bus=bus,
            run_id=w.run_id,
            origin=w.origin,
            model=sc.aircraft[i].model,
            telemetry=pub,
            key=w.key,
            traffic_log=w.traffic_log,
            tw_sizes=[(tw.half_width_m, tw.half_height_m) for tw in sc.aircraft[i].tws],
            frame_cache=frames,
        )
        for i, plan in zip(w.indices, w.plans, strict=True)
    ]
    # this process's decoding of each step's traffic, once per aircraft for every agent
    take_step = delivery(nodes, MavDecoder(w.key, frames), w.origin)
    ahead = MavDecoder(w.key, frames)  # the next step's intents, decoded into the cache early

    for nd in nodes:
        nd.announce()
    conn.send(out[:])
    out.clear()
    while not all(nd.ended.is_set() for nd in nodes):
        try:
            batch = conn.recv()
        except EOFError:  # the world is gone
            return
        stepped = False
        for key, payload in batch:
            if key == PRE:
                prejudge(payload, ahead)
            elif key == STEP:
                take_step(payload)
                stepped = True
            else:
                bus.publish(key, payload)
                stepped = True
        if not stepped:  # only the other workers' commands: nothing was published
            continue
        if all(nd.ended.is_set() for nd in nodes):
            for nd in nodes:
                nd.report()
            out.append(("", b""))  # the last batch
        conn.send(out[:])
        mine = [p for k, p in out if k and parse_key(k).channel == "command"]
        out.clear()
        for payload in mine:  # this worker's own intents, for the next step, while it waits
            prejudge(payload, ahead)


@dataclass
class WorkersHost:
    """Agents in ``workers`` worker processes (see fleet.run.workers.worker_count);
    ``timeout_s`` is how long the world waits for a step's commands."""

    workers: int = 2
    key: bytes | None = None
    bridge: Callable[[bytes], None] | None = None
    traffic_log: int = 10
    timeout_s: float = 60.0
    forwarded: int = 0  # protobuf messages the workers' agents published (the record has them)
    exit_codes: list[int | None] = field(default_factory=list)
    pids: list[int] = field(default_factory=list)  # the worker processes, once started

    def fly(
        self, prep: PreparedRun, recording: Recording, progress: Progress | None = None
    ) -> WorldRecord:
        sc, bus, run_id = prep.scenario, recording.bus, recording.run_id
        groups = split(len(sc.aircraft), self.workers)
        ctx = mp.get_context("fork" if "fork" in mp.get_all_start_methods() else "spawn")
        fc = prep.wind.forecast
        forecast = fc.box_means if fc is not None else None
        conns: list[Connection] = []
        procs: list[mp.process.BaseProcess] = []
        owner: dict[str, int] = {}
        for w, g in enumerate(groups):
            mine, theirs = ctx.Pipe()
            setup = _WorkerSetup(
                sc, g, [prep.plans[i] for i in g], forecast, run_id, prep.origin, self.key,
                self.traffic_log, recording.publisher.wind_samples, ensemble_of(fc),
            )  # fmt: skip
            p = ctx.Process(target=_serve, args=(theirs, setup), daemon=True)
            p.start()
            self.pids.append(int(p.pid))
            theirs.close()
            conns.append(mine)
            procs.append(p)
            owner.update({sc.aircraft[i].id: w for i in g})
        outbox: list[queue.SimpleQueue] = [queue.SimpleQueue() for _ in conns]
        done = [threading.Event() for _ in conns]
        count = threading.Lock()

        def to_worker(key: str, payload: bytes) -> None:
            # queued, never blocking the world on a full pipe: every worker gets its agents'
            # payloads while the others compute
            w = owner.get(parse_key(key).aircraft_id or "")
            if w is not None and not done[w].is_set():
                outbox[w].put((key, payload))

        def sender(w: int) -> None:
            while True:
                item = outbox[w].get()
                if item is None:
                    return
                batch = [item]
                while not outbox[w].empty():  # whatever else is waiting goes in one write
                    nxt = outbox[w].get()
                    if nxt is None:
                        outbox[w].put(None)
                        break
                    batch.append(nxt)
                try:
                    conns[w].send(batch)
                except (BrokenPipeError, OSError):  # the worker died: alive() says so
                    return

        def from_worker(w: int) -> None:
            while True:
                try:
                    batch = conns[w].recv()
                except (EOFError, OSError):
                    break
                for key, payload in batch:
                    if not key:
                        done[w].set()
                        return
                    k = parse_key(key)
                    if k.family != MAV:
                        with count:
                            self.forwarded += 1
                    elif k.channel == "command":  # the other workers decode it ahead
                        for v, box in enumerate(outbox):
                            if v != w and not done[v].is_set():
                                box.put((PRE, payload))
                    bus.publish(key, payload)
            done[w].set()

        seen: dict[int, tuple[float, str | None]] = {}  # worker -> (when, why it is gone)

        def alive(aid: str) -> str | None:
            # asked for every pending agent: each worker's process polled once per 20 ms
            w, now = owner[aid], time.monotonic()
            got = seen.get(w)
            if got is None or now - got[0] > 0.02:
                p = procs[w]
                why = None if p.is_alive() else f"worker process exited with status {p.exitcode}"
                seen[w] = got = (now, why)
            return got[1]

        def deliver(step: StepTraffic) -> None:
            # each worker gets the frames of the aircraft its agents have in range once, and
            # per agent the indices of those aircraft and its state
            rows: list[list] = [[] for _ in conns]
            for row in step.agents:
                w = owner.get(row[0])
                if w is not None and not done[w].is_set():
                    rows[w].append(row)
            for w, mine in enumerate(rows):
                if mine:
                    outbox[w].put((STEP, step.part(mine)))

        sub = bus.subscribe(mav_key(run_id, "*", "state"), to_worker)
        pumps = [  # per worker: its messages out, its payloads in
            threading.Thread(target=fn, args=(w,), daemon=True)
            for w in range(len(conns))
            for fn in (from_worker, sender)
        ]
        lw = LockstepWorld(
            sc, prep.world, prep.plans, bus, run_id=run_id, telemetry=recording.publisher,
            key=self.key, timeout_s=self.timeout_s, bridge=self.bridge, alive=alive,
            deliver=deliver,
        )  # fmt: skip
        try:
            for th in pumps:
                th.start()
            for aid in lw.wait_ready(self.timeout_s):
                recording.publisher.event(prep.t0, 0, aid, "agent_lost", lw.lost[aid][1])
            wr = lw.run(prep.steps, prep.t0, prep.ts, progress)
            lw.stop_agents()
            for w, ev in enumerate(done):
                ev.wait(self.timeout_s if procs[w].is_alive() else 1.0)
            lw.report()
        finally:
            lw.close()
            sub.undeclare()
            for q in outbox:
                q.put(None)
            for c in conns:
                c.close()
            for p in procs:
                p.join(10.0)
                if p.is_alive():
                    p.kill()
                    p.join()
            for th in pumps:
                th.join(1.0)
        self.exit_codes = [p.exitcode for p in procs]
        recording.expect(self.forwarded)
        if wr.lost:
            recording.allow_short()
        return wr


__all__ = ["MIN_AGENTS_PER_WORKER", "WorkersHost", "cores", "split", "worker_count"]
