"""The world's side of the lockstep: at step k it publishes every aircraft's state (MAVLink to
the agents, protobuf telemetry to the log), waits for every live agent's command for k (at most
``timeout_s``), publishes what it will integrate for each aircraft (``applied``: the inputs, u
and their source), then integrates the plants over [t_k, t_k + Ts).

Each agent's intent of step k (TWFLEET_INTENT + _INTENT_PATH, before its command in the same
payload) is kept as the agent signed it and forwarded in step k+1's state payload of every
agent within ADS-B range of it, beside its ADSB_VEHICLE. The world checks only that its frames
are of step k and from the aircraft's own system and component ids; it neither judges nor
alters them (the receivers do: fleet.run.node), and nothing of the flight depends on them.

Before step 0 every agent announces its plan (TWFLEET_TW frames); one that has not by the
startup timeout is lost from the start. An agent that has not answered by the timeout (or
whose process has exited, when ``alive`` says so) is marked lost: an ``agent_lost`` event is
published, and its aircraft flies on with u = 0 (agents.agent.lost_step: straight, at
constant TAS, always feasible, Sec. 3.4) for the rest of the run. The applied record is the
log's truth: exactly one per aircraft and step, whatever an agent published before it died.
The bus decides where the agents are: an InProcessBus calls them synchronously inside
``publish``, a ZenohBus reaches their processes.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import KW_ONLY, dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from agents.agent import lost_step
from agents.trajectory import Trajectory
from comms.bus import Bus
from comms.geodetic import enu_to_geodetic, local_axes
from comms.keys import mav_key, parse_key
from comms.mavlink.codec import (
    INTENT_IDS,
    FrameCache,
    MavDecoder,
    MavEncoder,
    aircraft_frames,
    signing_timestamp,
    system_ids,
)
from comms.mavlink.dialect import mavlink as M
from fleet.run.node import END
from fleet.scenario import Scenario
from fleet.world.plant import World
from fleet.world.tracking import TWPlane, tw_crossings, tw_planes, xi_from_reference
from logs.publisher import Publisher

FrameSink = Callable[[bytes], None]  # e.g. the MAVLink UDP bridge


@dataclass
class WorldRecord:
    """The world's view of the run: true states, applied commands, xi, TW crossings."""

    t: np.ndarray
    states: np.ndarray  # (K+1, n, 7)
    inputs: np.ndarray  # (K, n, 4)
    u: np.ndarray  # (K, n, 3)
    _: KW_ONLY
    xi: np.ndarray  # (K+1, n, 3)
    tw: list[list[dict]]
    lost: dict[str, tuple[int, str]] = field(default_factory=dict)  # id -> (step, reason)
    source: np.ndarray | None = None  # (K, n) "agent" | "fallback" | "lost"


@dataclass(frozen=True)
class StepTraffic:
    """One step's traffic for a host that delivers it whole: each aircraft's ADSB_VEHICLE
    frame (by index), its intent frames of step k-1 (by index, those that came), and per live
    agent (its id, the indices of the aircraft in its range, its TWFLEET_STATE frame). Agent i's
    payload on the bus would be the frames of its range, their intents, then its state. A
    host may pass on the part of it some agents need (``part``)."""

    adsb: dict[int, bytes]
    intents: dict[int, bytes]
    agents: list[tuple[str, list[int], bytes]]

    def payload(self, row: tuple[str, list[int], bytes]) -> bytes:
        """The bus payload of one agent's row (what LockstepWorld publishes without a host)."""
        _, others, state = row
        frames = [self.adsb[j] for j in others]
        frames += [self.intents[j] for j in others if j in self.intents]
        frames.append(state)
        return b"".join(frames)

    def part(self, agents: list[tuple[str, list[int], bytes]]) -> StepTraffic:
        """The traffic of these agents' rows only: the frames of the aircraft in their ranges."""
        rows = [np.asarray(r[1], dtype=np.intp) for r in agents]
        need = np.unique(np.concatenate(rows)) if rows else np.zeros(0, dtype=np.intp)
        return StepTraffic(
            {j: self.adsb[j] for j in need.tolist()},
            {j: self.intents[j] for j in need.tolist() if j in self.intents},
            agents,
        )


TrafficSink = Callable[[StepTraffic], None]


def in_range(positions: np.ndarray, receivers: list[int], range_m: float | None) -> list[list[int]]:
    """For each receiver, the other aircraft within ``range_m`` of it (slant range in the ENU
    frame; None: every other one), in index order: a KD-tree query, O(K log K + pairs)."""
    n = len(positions)
    if range_m is None or n == 1:  # a lone aircraft (a Monte Carlo run's) has no one in range
        return [[j for j in range(n) if j != i] for i in receivers]
    tree = cKDTree(positions)
    hits = tree.query_ball_point(positions[receivers], r=range_m, return_sorted=True)
    return [[j for j in h if j != i] for i, h in zip(receivers, hits, strict=True)]


class LockstepWorld:
    def __init__(
        self,
        scenario: Scenario,
        world: World,
        plans: list[Trajectory],
        bus: Bus,
        *,
        run_id: str,
        telemetry: Publisher | None = None,
        key: bytes | None = None,
        timeout_s: float = 10.0,
        bridge: FrameSink | None = None,
        alive: Callable[[str], str | None] | None = None,
        frame_cache: FrameCache | None = None,
        deliver: TrafficSink | None = None,
    ) -> None:
        """``frame_cache``: the agents' FrameCache when they are in this process, so that the
        intent frames the world decodes from their commands reach them decoded. ``deliver``:
        a host that takes each step's traffic whole (a StepTraffic) instead of one payload per
        agent on the bus (the workers' host: each worker gets each aircraft's frames once)."""
        self.sc, self.world, self.plans, self.bus = scenario, world, plans, bus
        self.run_id, self.telemetry, self.timeout_s = run_id, telemetry, float(timeout_s)
        self.bridge, self.deliver = bridge, deliver
        acs = scenario.aircraft
        self.ids = [ac.id for ac in acs]
        self.index = {aid: i for i, aid in enumerate(self.ids)}
        o = scenario.origin
        self.origin = (o.lat_deg, o.lon_deg, o.alt_m)
        self.enc = [MavEncoder(*system_ids(i), key, link_id=0) for i in range(len(acs))]
        self.sysids = [system_ids(i)[0] for i in range(len(acs))]
        self._sources = [system_ids(i) for i in range(len(acs))]
        self._complex = np.array([ac.model == "complex" for ac in acs])
        self.dec = MavDecoder(key, frame_cache)
        self._bridge_enc = [MavEncoder(*system_ids(i)) for i in range(len(acs))]
        self._cond = threading.Condition()
        self._k = -1
        self._commands: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self._intents: dict[int, bytes] = {}  # aircraft -> its intent frames of step _k
        self.lost: dict[str, tuple[int, str]] = {}
        self.ready: set[str] = set()
        self.timing: list[tuple[float, float]] = []  # per step: (round trip, slowest agent) [s]
        self._agent_ms = 0.0
        self.alive = alive
        self._subs = [
            bus.subscribe(mav_key(run_id, "*", "command"), self._on_command),
            bus.subscribe(mav_key(run_id, "*", "plan"), self._on_plan),
        ]

    def _on_command(self, key: str, payload: bytes) -> None:
        aid = parse_key(key).aircraft_id
        i = self.index.get(aid)
        with self._cond:
            msgs = self.dec.decode(payload)
            intent: list = []  # the intent frames of this step from the aircraft's system
            commanded = False
            for m in msgs:
                mid = m.get_msgId()
                if mid in INTENT_IDS:
                    if i is None or (m.get_srcSystem(), m.get_srcComponent()) != self._sources[i]:
                        self.dec.reject("wrong_source")
                    elif m.step == self._k:
                        intent.append(m)
                    continue
                if mid == M.MAVLINK_MSG_ID_TWFLEET_MPC_STATUS and m.step == self._k:
                    self._agent_ms = max(self._agent_ms, float(m.solve_ms))
                if mid != M.MAVLINK_MSG_ID_TWFLEET_COMMAND:
                    continue
                if i is None or m.get_srcSystem() != self.sysids[i]:
                    self.dec.reject("wrong_source")
                    continue
                if m.step != self._k or aid in self.lost:
                    continue  # late, early or from a lost agent: ignored
                inputs = np.array([m.thrust, m.bank, m.gamma_or_alpha, m.gamma_rate])
                source = "agent" if m.status == M.TWFLEET_STATUS_SOLVED else "fallback"
                self._commands[i] = (inputs, np.array([m.u1, m.u2, m.u3]), source)
                commanded = True
            if commanded:  # the intent that came with the step's command, byte for byte
                self._intents[i] = b"".join(bytes(m.get_msgbuf()) for m in intent)
            self._cond.notify_all()

    def _publish_states(
        self,
        k: int,
        t: float,
        meas: np.ndarray,
        roll: np.ndarray,
        to_agents: bool,
        intents: dict[int, bytes] | None = None,
    ) -> None:
        """Every aircraft's frames of step k; to each live agent, the ADSB_VEHICLEs of the
        aircraft in range, their ``intents`` (of step k-1), then its own state."""
        st = self.world.state
        now = signing_timestamp()
        for e in self.enc:  # every stream at the wall clock: see MavEncoder.sync
            e.sync(now)
        wind = self.world.wind_at_aircraft()
        adsb = []
        lat, lon, alt = enu_to_geodetic(st[:, 0:3], self.origin)  # the fleet in one call
        geo = list(zip(lat.tolist(), lon.tolist(), alt.tolist(), strict=True))
        axes = local_axes(lat, lon, self.origin)  # for the true headings
        for i, ac in enumerate(self.sc.aircraft):
            tmax = ac.params.thrust_max_n
            frames = aircraft_frames(
                self.enc[i],
                ac.id,
                t,
                st[i],
                wind[i],
                0.0 if tmax <= 0 else self._thrust[i] / tmax,
                float(roll[i]),
                float(self._alpha[i]),
                self.origin,
                geodetic=geo[i],
                axes=axes[i],
            )
            adsb.append(frames[1])
            self.bus.publish(
                mav_key(self.run_id, ac.id, "telemetry"), frames[0] + b"".join(frames[2:])
            )
            if self.bridge is not None:  # unsigned: a ground station holds no run key
                self.bridge(
                    b"".join(
                        aircraft_frames(
                            self._bridge_enc[i],
                            ac.id,
                            t,
                            st[i],
                            wind[i],
                            0.0,
                            float(roll[i]),
                            0.0,
                            self.origin,
                            traffic_only=True,
                            geodetic=geo[i],
                            axes=axes[i],
                        )
                    )
                )
        if self.telemetry is not None:
            self.telemetry.states(t, k, st, meas, wind, roll, geodetic=(lat, lon, alt), axes=axes)
        if not to_agents:
            return
        live = [i for i, aid in enumerate(self.ids) if aid not in self.lost]
        near = in_range(st[:, 0:3], live, self.sc.traffic.range_m)
        # one payload per agent: the traffic in ADS-B range, their intents, then its state
        traffic = StepTraffic(
            dict(enumerate(adsb)), intents or {},
            [(self.ids[i], others, self.enc[i].state(k, t, meas[i]))
             for i, others in zip(live, near, strict=True)],
        )  # fmt: skip
        if self.deliver is not None:
            self.deliver(traffic)
            return
        for row in traffic.agents:
            self.bus.publish(mav_key(self.run_id, row[0], "state"), traffic.payload(row))

    def stop_agents(self) -> None:
        """Tell every live agent the run is over (a signed TWFLEET_STATE with step = END)."""
        for i, aid in enumerate(self.ids):
            if aid not in self.lost:
                self.bus.publish(
                    mav_key(self.run_id, aid, "state"), self.enc[i].state(END, 0.0, np.zeros(7))
                )

    def _on_plan(self, key: str, payload: bytes) -> None:
        aid = parse_key(key).aircraft_id
        i = self.index.get(aid)
        with self._cond:
            for m in self.dec.decode(payload):
                if m.get_msgId() != M.MAVLINK_MSG_ID_TWFLEET_TW:
                    continue
                if i is None or m.get_srcSystem() != self.sysids[i]:
                    self.dec.reject("wrong_source")
                    continue
                self.ready.add(aid)
            self._cond.notify_all()

    def wait_ready(self, timeout_s: float) -> list[str]:
        """Wait until every agent announced its plan; those that did not are lost (at step 0).
        Returns them."""
        deadline = time.monotonic() + timeout_s
        with self._cond:
            self._cond.wait_for(lambda: len(self.ready) == len(self.ids), timeout=timeout_s)
            late = [a for a in self.ids if a not in self.ready]
        for aid in late:
            self.lost[aid] = (0, f"no plan announced within {timeout_s:g} s of the start")
        for aid in self.ids:  # the first state must find the agent's subscription
            left = max(0.0, deadline - time.monotonic())
            if aid not in self.lost and not self.bus.wait_subscribed(
                mav_key(self.run_id, aid, "state"), left
            ):
                self.lost[aid] = (0, f"its state subscription did not arrive in {timeout_s:g} s")
                late.append(aid)
        return late

    def _collect(self, k: int, t: float) -> None:
        live = [i for i, aid in enumerate(self.ids) if aid not in self.lost]
        deadline = time.monotonic() + self.timeout_s
        dead: dict[int, str] = {}
        checked = -np.inf
        with self._cond:
            while True:
                # the agents' liveness every 50 ms at most, not at each command's wake-up; a
                # wake-up itself costs O(1) (commands come only from live agents, for step k)
                if self.alive is not None and time.monotonic() - checked >= 0.05:
                    checked = time.monotonic()
                    for i in live:
                        if i not in self._commands and i not in dead:
                            why = self.alive(self.ids[i])
                            if why:
                                dead[i] = why
                left = deadline - time.monotonic()
                late = sum(1 for i in dead if i in self._commands)  # a command, then gone
                if len(self._commands) - late >= len(live) - len(dead) or left <= 0:
                    break
                self._cond.wait(timeout=min(left, 0.05) if self.alive else left)
            missing = [i for i in live if i not in self._commands]
            self._k = -1
        for i in missing:
            aid = self.ids[i]
            reason = dead.get(i) or f"no command for step {k} within {self.timeout_s:g} s"
            self.lost[aid] = (k, reason)
            if self.telemetry is not None:
                self.telemetry.event(t, k, aid, "agent_lost", reason)

    def run(
        self, steps: int, t0: float, ts: float, progress: Callable[[int, int], None] | None = None
    ) -> WorldRecord:
        n = len(self.ids)
        t_all = t0 + ts * np.arange(steps + 1)
        refs = [pl.reference(t_all) for pl in self.plans]
        ref_pos = np.stack([r["position"] for r in refs])  # (n, steps + 1, 3)
        ref_vel = np.stack([r["velocity"] for r in refs])
        planes: list[list[TWPlane]] = [tw_planes(pl) for pl in self.plans]
        states = np.empty((steps + 1, n, 7))
        states[0] = self.world.state
        xi = np.empty((steps + 1, n, 3))
        inputs = np.zeros((steps, n, 4))
        us = np.zeros((steps, n, 3))
        sources = np.empty((steps, n), dtype=object)
        tws: list[list[dict]] = [[] for _ in range(n)]
        meas = self.world.measure()
        roll = np.zeros(n)
        self._thrust, self._alpha = np.zeros(n), np.zeros(n)
        for k in range(steps + 1):
            t = float(t_all[k])
            xi[k] = xi_from_reference(ref_pos[:, k], ref_vel[:, k], states[k, :, 0:3])
            if self.telemetry is not None:
                self.telemetry.clock(t, k)
            with self._cond:
                self._k, self._commands = (k if k < steps else -1), {}
                intents, self._intents = self._intents, {}  # step k-1's, to forward now
                self._agent_ms = 0.0
            t_pub = time.perf_counter()
            self._publish_states(k, t, meas, roll, to_agents=k < steps, intents=intents)
            if self.telemetry is not None:
                for i, aid in enumerate(self.ids):
                    r = refs[i]
                    self.telemetry.tracking(t, k, aid, r["position"][k], r["velocity"][k], xi[k, i])
            if k == steps:
                break
            self._collect(k, t)
            # the step's wall time from the states' publication to the last command, and the
            # slowest agent's own control time: their difference is the lockstep's transport
            self.timing.append((time.perf_counter() - t_pub, self._agent_ms / 1e3))
            for i, aid in enumerate(self.ids):
                if aid in self.lost:
                    inputs[k, i], us[k, i] = lost_step(
                        self.world.state[i], self.sc.aircraft[i].params
                    )
                    sources[k, i] = "lost"
                else:
                    inputs[k, i], us[k, i], sources[k, i] = self._commands[i]
                if self.telemetry is not None:
                    self.telemetry.applied(t, k, aid, inputs[k, i], us[k, i], sources[k, i])
            roll = inputs[k, :, 1].copy()
            self._thrust = inputs[k, :, 0].copy()
            self._alpha = np.where(self._complex, inputs[k, :, 2], 0.0)
            cmd = inputs[k] if self.world.hold == "inputs" else us[k]
            meas = self.world.advance(cmd, ts)
            states[k + 1] = self.world.state
            for i, aid in enumerate(self.ids):
                for c in tw_crossings(
                    planes[i], k, t, states[k, i, 0:3], float(t_all[k + 1]), states[k + 1, i, 0:3]
                ):
                    tws[i].append(c)
                    if self.telemetry is not None:
                        self.telemetry.tw_crossing(aid, k, c)
            if progress is not None:
                progress(k + 1, steps)
        return WorldRecord(
            t_all, states, inputs, us, xi=xi, tw=tws, lost=dict(self.lost), source=sources
        )

    def report(self) -> None:
        """The world's AgentReport (frames its decoder accepted and dropped) on
        twfleet/<run>/report."""
        if self.telemetry is None:
            return
        self.telemetry.report(None, 0, self.dec.counts)

    def close(self) -> None:
        for s in self._subs:
            s.undeclare()


__all__ = ["LockstepWorld", "WorldRecord"]
