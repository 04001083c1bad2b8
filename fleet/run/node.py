"""One aircraft's Agent on the bus: it receives its exact state (TWFLEET_STATE), the traffic
(ADSB_VEHICLE) and the traffic's intents (TWFLEET_INTENT + _INTENT_PATH + _RESOLUTION) as
MAVLink, controls, and answers with its own intent, TWFLEET_MPC_STATUS and TWFLEET_COMMAND; it
publishes its own
telemetry (horizon, control, wind samples, traffic picture, fallback events) as protobuf. The
same node runs in the world's process (in-process mode, where the bus calls it synchronously)
or in its own process (comms.zenoh_bus, fleet.run.agent_process).

MAVLink keys (comms side, not recorded in the MCAP):

    twfleet/<run>/mav/<id>/state      world -> agent: ADSB_VEHICLE of every aircraft in range
                                      (the traffic), their intents of step k-1 (as their
                                      agents signed them), then its own TWFLEET_STATE, at k
    twfleet/<run>/mav/<id>/telemetry  world -> ground: HEARTBEAT, GLOBAL_POSITION_INT, ...
    twfleet/<run>/mav/<id>/command    agent -> world: its intent (TWFLEET_INTENT +
                                      TWFLEET_INTENT_PATH + TWFLEET_RESOLUTION),
                                      TWFLEET_MPC_STATUS, TWFLEET_COMMAND
    twfleet/<run>/mav/<id>/plan       agent -> world: its TWs (TWFLEET_TW), "ready"
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from agents.agent import Agent, AgentStep, Ahead, steps_ahead
from agents.avoidance import (
    OtherAircraft,
    OwnDetections,
    Picture,
    Reach,
    TheirResolution,
    expected_paths,
    level,
    own_detections,
    reach_masks,
)
from agents.traffic import Intent, Resolving, horizon_bounds, next_tw
from comms.bus import Bus
from comms.geodetic import directions_of, geodetic_to_enu, local_axes
from comms.keys import mav_key
from comms.mavlink.codec import (
    INTENT_IDS,
    FrameCache,
    IntentError,
    MavDecoder,
    MavEncoder,
    TrafficReport,
    assemble_intent,
    icao_address,
    split_frames,
    system_ids,
    traffic_report,
)
from comms.mavlink.dialect import mavlink as M
from logs.publisher import Publisher

if TYPE_CHECKING:  # fleet.run.lockstep imports this module
    from fleet.run.lockstep import StepTraffic

STATUS_SOLVED = M.TWFLEET_STATUS_SOLVED
STATUS_TAIL = M.TWFLEET_STATUS_FALLBACK_TAIL
STATUS_ZERO = M.TWFLEET_STATUS_FALLBACK_ZERO
AGENT_LINK = 1  # signing link id of agent frames (the world's are on link 0)
END = 0xFFFFFFFF  # TWFLEET_STATE.step that ends the run
_INTENT = M.MAVLINK_MSG_ID_TWFLEET_INTENT
# what a receiver makes of one aircraft's intent frames (FrameCache "intent" memo, keyed by the
# first frame): (ids of the frames, the frames, the source their aircraft's ADSB_VEHICLE came
# from, frames of another source, other frames refused, the Intent or None)
_Judged = tuple[tuple[int, ...], list, tuple[int, int] | None, int, int, Intent | None]


def judge_intent(msgs: list, src: tuple[int, int] | None) -> tuple[int, int, Intent | None]:
    """One aircraft's intent from the frames claiming it in a payload, given the (system,
    component) of its ADSB_VEHICLE there (None: not in the payload). Returns (frames from
    another source: ``wrong_source``; other frames that make no intent: ``bad_intent``; the
    Intent or None). A forged frame of another source is dropped alone; the aircraft's own
    frames must make exactly one whole intent, else all are dropped."""
    if src is None:  # an aircraft out of range (or this one): nothing vouches for it here
        return 0, len(msgs), None
    good = [m for m in msgs if m.get_srcSystem() == src[0] and m.get_srcComponent() == src[1]]
    wrong = len(msgs) - len(good)
    heads = [m for m in good if m.get_msgId() == _INTENT]
    if len(heads) != 1:
        return wrong, len(good), None
    try:
        it = assemble_intent(heads[0], [m for m in good if m is not heads[0]], Intent)
    except IntentError:
        return wrong, len(good), None
    return wrong, 0, it


def judged(parts: list, src: tuple[int, int], cache: FrameCache | None) -> tuple:
    """:func:`judge_intent` of ``parts`` (decoded messages of one aircraft, ``cache``'s own
    objects) from ``src``, memoized in the cache (memo "judged", by the messages' identities
    and the source): a worker judges each intent once, and may do so ahead of the step
    (:func:`prejudge`)."""
    if cache is None:
        return judge_intent(parts, src)
    key = (src, *(id(p) for p in parts))
    got = cache.table("judged").get(key)
    if got is None:
        got = judge_intent(parts, src)
        cache.remember("judged", key, got)
    return got


def prejudge(payload: bytes, dec: MavDecoder) -> None:
    """Decode an agent's command payload (its intent, status and command frames) into
    ``dec``'s FrameCache and judge its intent there, ahead of the step that forwards it: the
    next step's :func:`shared_traffic` then finds both (a worker does this while it waits for
    the world). Only a cache is filled: what the step decodes and counts is unchanged."""
    if dec.cache is None:  # nothing to fill
        return
    msgs = dec.decode(payload)
    cmd = [m for m in msgs if m.get_msgId() == M.MAVLINK_MSG_ID_TWFLEET_COMMAND]
    if len(cmd) != 1:
        return
    src = (cmd[0].get_srcSystem(), cmd[0].get_srcComponent())
    parts = [m for m in msgs if m.get_msgId() in INTENT_IDS and m.step == cmd[0].step
             and (m.get_srcSystem(), m.get_srcComponent()) == src]  # fmt: skip
    if parts:
        judged(parts, src, dec.cache)


def event_kind(reason: str) -> str:
    """The events-channel kind of a fallback reason."""
    r = reason.lower()
    if "infeasible" in r:
        return "infeasible"
    if r.startswith("mpc"):
        return "solver_failure"
    return "fallback"


@dataclass(frozen=True)
class SharedTraffic:
    """One aircraft's frames of a step, decoded once for every agent of a process that has it
    in range: its TrafficReport and ENU position, its intent (None: none came, or it makes
    none), the frames accepted (its ADSB_VEHICLE and intent frames) and, of them, the intent
    frames refused (``bad_intent``)."""

    icao: int
    report: TrafficReport
    enu: np.ndarray
    intent: Intent | None
    frames: int
    bad: int


@dataclass(frozen=True)
class SharedTable:
    """A step's traffic decoded once per process, one row per aircraft (``index``: their
    indices, ascending): the entries (None where one could not be shared) and, for the
    pictures, their callsigns, ENU positions, ground velocities (as ``_picture`` makes them)
    and intents' altitude spans, NaN where there is no entry or intent."""

    index: np.ndarray
    entries: list[SharedTraffic | None]
    icao: np.ndarray
    keys: np.ndarray  # (n,) object: the callsigns
    pos: np.ndarray
    vel: np.ndarray
    span: np.ndarray
    resolves: np.ndarray  # the row's intent resolves conflicts (against someone)
    # per row: an entry was made (False: its receivers parse their payload whole), the
    # frames it accepted and, of them, those refused (bad_intent), an intent came
    shared: np.ndarray
    frames: np.ndarray
    bad: np.ndarray
    has_intent: np.ndarray
    # the expected paths made so far, by sample grid: (rows' paths (n, T, 3), which are made)
    _paths: dict[bytes, tuple[np.ndarray, np.ndarray]] = field(
        default_factory=dict, compare=False, repr=False
    )

    def rows(self, others: list[int]) -> np.ndarray:
        """The rows of the aircraft ``others`` (ascending indices, all in the table)."""
        return np.searchsorted(self.index, np.asarray(others, dtype=np.intp))

    def expected(self, rows: np.ndarray, own_t: np.ndarray, t_now: float) -> np.ndarray:
        """agents.avoidance.expected_paths of the aircraft of ``rows`` at own_t (all with an
        entry), (len(rows), T, 3): each aircraft's made once for every receiver of the step
        that asks it on this grid (a row does not depend on the others made with it)."""
        key = np.float64(t_now).tobytes() + np.asarray(own_t, dtype=float).tobytes()
        got = self._paths.get(key)
        if got is None:
            got = self._paths[key] = (np.empty((len(self.index), len(own_t), 3)),
                                      np.zeros(len(self.index), dtype=bool))  # fmt: skip
        paths, made = got
        have = made[rows]
        if not have.all():
            need = np.unique(rows[~have])
            paths[need] = expected_paths([self.other(r) for r in need.tolist()], own_t, t_now)
            made[need] = True
        return paths[rows]

    def other(self, row: int) -> OtherAircraft:
        """The aircraft of ``row`` as expected_paths takes it: its state and its intent's
        path and next TW (no bounds, nor what its intent says of a receiver)."""
        it = self.entries[row].intent  # type: ignore[union-attr]
        key, p, v = self.keys[row], self.pos[row], self.vel[row]
        if it is None:
            return OtherAircraft(key, p, v)
        return OtherAircraft(key, p, v, path_t=it.times, path=it.positions,
                             next_tw=_next_tw(it))  # fmt: skip


def _next_tw(it: Intent) -> tuple[float, tuple[float, float, float]] | None:
    """An intent's next TW as OtherAircraft takes it: (time, centre)."""
    tw = it.next_tw
    return None if tw is None else (tw.t_s, (tw.x, tw.y, tw.z))


@dataclass(frozen=True)
class _RowIntents:
    """The intents of an agent's rows of a SharedTable, by position in the rows: read only
    for the candidates the detection asks (a list of all would cost a hundred neighbours)."""

    entries: list[SharedTraffic | None]
    rows: np.ndarray

    def __getitem__(self, j: int) -> Intent | None:
        return self.entries[int(self.rows[j])].intent  # type: ignore[union-attr]


def ground_velocity(reports: list[TrafficReport], origin: tuple[float, float, float]) -> np.ndarray:
    """(n, 3) ENU ground velocities of ADSB_VEHICLE reports: the course over ground (true, from
    the local north at the report's latitude/longitude: comms.geodetic.directions_of), the
    ground speed, the vertical speed."""
    if not reports:
        return np.zeros((0, 3))
    axes = local_axes(np.array([r.lat_deg for r in reports]),
                      np.array([r.lon_deg for r in reports]), origin)  # fmt: skip
    d = directions_of(axes, np.array([r.heading_deg for r in reports]))
    gs = np.array([r.hor_velocity_ms for r in reports])
    return np.column_stack([gs[:, None] * d, [r.ver_velocity_ms for r in reports]])


def shared_traffic(
    step: StepTraffic, dec: MavDecoder, origin: tuple[float, float, float]
) -> SharedTable:
    """Each aircraft's ADSB_VEHICLE and intent frames of a step decoded once, by ``dec`` (the
    process's decoder), with the ENU positions in one call. An aircraft whose frames are not
    one clean ADSB_VEHICLE and intent frames of its own source claiming it gets None: its
    receivers parse their payload whole, so that every drop is counted by every receiver as
    without sharing (judge_intent is what they would make of the rest)."""
    index = np.array(sorted(step.adsb), dtype=np.intp)
    entries: list[SharedTraffic | None] = [None] * len(index)
    ok: list = []
    for row, j in enumerate(index.tolist()):
        intent = step.intents.get(j, b"")
        msgs = dec.decode(step.adsb[j])
        if len(msgs) != 1 or msgs[0].get_msgId() != M.MAVLINK_MSG_ID_ADSB_VEHICLE:
            continue
        m = msgs[0]
        src = (m.get_srcSystem(), m.get_srcComponent())
        parts = []
        if intent:
            split = split_frames(intent)
            parts = dec.decode(intent) if split is not None else []
            if split is None or len(parts) != len(split) or any(
                p.get_msgId() not in INTENT_IDS or p.icao_address != m.ICAO_address
                or (p.get_srcSystem(), p.get_srcComponent()) != src for p in parts
            ):  # fmt: skip
                continue
        _, bad, it = judged(parts, src, dec.cache) if parts else (0, 0, None)
        ok.append((row, traffic_report(m), it, 1 + len(parts), bad))
    n = len(index)
    pos, vel, span = np.full((n, 3), np.nan), np.full((n, 3), np.nan), np.full((n, 2), np.nan)
    icao, resolves = np.full(n, -1, dtype=np.int64), np.zeros(n, dtype=bool)
    keys = np.full(n, "", dtype=object)
    made, has_intent = np.zeros(n, dtype=bool), np.zeros(n, dtype=bool)
    frames, bad = np.zeros(n, dtype=np.int64), np.zeros(n, dtype=np.int64)
    if ok:
        at = [row for row, *_ in ok]
        reps = [r for _, r, *_ in ok]
        enu = geodetic_to_enu(
            np.array([r.lat_deg for r in reps]),
            np.array([r.lon_deg for r in reps]),
            np.array([r.alt_m for r in reps]),
            origin,
        )
        pos[at] = np.asarray(enu, dtype=float)
        vel[at] = ground_velocity(reps, origin)
        for (row, r, it, k, refused), p in zip(ok, pos[at], strict=True):
            entries[row] = SharedTraffic(r.icao, r, p, it, k, refused)
            icao[row], keys[row] = r.icao, r.callsign
            made[row], frames[row], bad[row] = True, k, refused
            if it is not None:
                span[row] = it.z_span
                resolves[row], has_intent[row] = bool(it.resolutions), True
    return SharedTable(index, entries, icao, keys, pos, vel, span, resolves, made, frames,
                       bad, has_intent)  # fmt: skip


def delivery(
    nodes: list[AgentNode],
    dec: MavDecoder,
    origin: tuple[float, float, float],
    on_error: Callable[[Exception], None] | None = None,
) -> Callable[[StepTraffic], None]:
    """A host's hand-over of each step's traffic to its agents' nodes (the LockstepWorld's
    ``deliver``, or a worker's): each aircraft's frames decoded once by ``dec``
    (:func:`shared_traffic`), every agent given its rows of the table. An agent that raises
    is ``on_error``'s (the others still get their step; the world finds it silent), or the
    caller's without one. The table itself refuses nothing (a frame it cannot share is left
    to each receiver's own parse): an error there is the caller's."""
    by_id = {nd.id: nd for nd in nodes}

    def guarded(fn: Callable[[], object]) -> object:
        try:
            return fn()
        except Exception as exc:
            if on_error is None:
                raise
            on_error(exc)
            return None

    def deliver(step: StepTraffic) -> None:
        table = shared_traffic(step, dec, origin)
        took: list[tuple[AgentNode, list]] = []
        for row in step.agents:
            nd = by_id[row[0]]
            todo = guarded(lambda nd=nd, row=row: nd.take_step(
                table, row[1], row[2], lambda: step.payload(row), defer=True))  # fmt: skip
            if todo is not None:
                took.append((nd, todo))
        made = ahead_of(took)
        for (nd, todo), ahead in zip(took, made, strict=True):
            guarded(lambda nd=nd, todo=todo, ahead=ahead: nd.run_states(todo, ahead))

    return deliver


def control_state(m: object) -> np.ndarray:
    """The state (7,) of a TWFLEET_STATE message (agents.models layout)."""
    return np.array([m.x, m.y, m.z, m.tas, m.psi, m.gamma, m.mass])  # type: ignore[attr-defined]


def ahead_of(took: list[tuple[AgentNode, list]]) -> list[Ahead | None]:
    """agents.agent.steps_ahead for each node's first control step among the TWFLEET_STATEs
    ``took`` (all at the same time: the lockstep's), the same bits as each agent's own. None
    where there is no step, for a lone agent, or for all when it raises (a bad state): each
    agent then makes its own, and only that one fails."""
    out: list[Ahead | None] = [None] * len(took)
    at, agents, states, times = [], [], [], []
    for i, (nd, todo) in enumerate(took):
        m = next((m for m in todo if m.step != END), None)
        if m is not None:
            at.append(i)
            agents.append(nd.agent)
            states.append(control_state(m))
            times.append(float(m.t))
    if len(at) < 2 or any(t != times[0] for t in times):  # a lone agent: its own, as fast
        return out
    try:
        made = steps_ahead(agents, states, times[0])
        reach_ahead([took[i][0] for i in at], made, states, times[0])
    except Exception:  # noqa: BLE001 (each agent's own step reports it; those observed keep it)
        return out
    for i, a in zip(at, made, strict=True):
        out[i] = a
    return out


def reach_ahead(nodes: list[AgentNode], made: list[Ahead], states: list, t: float) -> None:
    """The reach masks (agents.avoidance.reach_masks) of the nodes whose picture is their rows
    of the step's SharedTable, against the whole table in one call per table and reach, each
    node's mask its rows of it (the same bits as its own, element by element): into its
    Ahead."""
    groups: dict[tuple, list[tuple[int, Reach]]] = {}
    for i, (nd, a) in enumerate(zip(nodes, made, strict=True)):
        if nd._shared is None or not len(nd._shared[1]):  # nobody in range: its own at once
            continue
        if a.wf is None:  # no forecast: the zeros it would make itself
            a.wf = nd.agent.forecast_model(states[i], t)
        r = nd.agent.reach(t, a.wf)
        groups.setdefault((id(nd._shared[0]), r.r_m, r.vr_m, r.lookahead_s), []).append((i, r))
    for (_, r_m, vr_m, lookahead), members in groups.items():
        table = nodes[members[0][0]]._shared[0]  # type: ignore[index]
        masks = reach_masks(
            np.array([r.own_p for _, r in members]), np.array([r.own_v for _, r in members]),
            table.pos, table.vel, r_m, lookahead, vr_m,
            np.array([r.own_z for _, r in members]), table.span,
        )  # fmt: skip
        for (i, _), mask in zip(members, masks, strict=True):
            made[i].near = mask[nodes[i]._shared[1]]  # type: ignore[index]
        detect_ahead([nodes[i] for i, _ in members], [r for _, r in members],
                     [made[i] for i, _ in members], table)  # fmt: skip


def detect_ahead(
    nodes: list[AgentNode], reach: list[Reach], made: list[Ahead], table: SharedTable
) -> None:
    """agents.avoidance.own_detections (the state-based test) of the nodes (their picture the
    rows of ``table``) on the candidates of their reach masks, in one pass over all their
    pairs per minima: into their Ahead (``found``)."""
    groups: dict[tuple, list[int]] = {}
    for a, nd in enumerate(nodes):
        mn = nd.agent.assurance.minima
        groups.setdefault((mn.h_m, mn.v_m, mn.lookahead_s), []).append(a)
    level_v = level(table.vel)  # level flight as level
    for (h_m, v_m, lookahead), members in groups.items():
        cands = [np.flatnonzero(made[a].near) for a in members]
        sel = [nodes[a]._shared[1][c] for a, c in zip(members, cands, strict=True)]  # type: ignore[index]
        found = own_detections([(reach[a].own_p, level(reach[a].own_v)) for a in members],
                               [(table.pos[r], level_v[r]) for r in sel], h_m, v_m,
                               lookahead)  # fmt: skip
        for a, idx, by_state in zip(members, cands, found, strict=True):
            made[a].found = OwnDetections(idx, by_state)


class AgentNode:
    def __init__(
        self,
        agent: Agent,
        *,
        aircraft_id: str,
        index: int,
        bus: Bus,
        run_id: str,
        origin: tuple[float, float, float],
        model: str,
        telemetry: Publisher | None = None,
        key: bytes | None = None,
        traffic_log: int = 10,
        tw_sizes: list[tuple[float, float]] | None = None,
        frame_cache: FrameCache | None = None,
    ) -> None:
        self.agent, self.id, self.index = agent, aircraft_id, index
        self.bus, self.run_id, self.origin, self.model = bus, run_id, origin, model
        self.telemetry, self.traffic_log = telemetry, int(traffic_log)
        self.tw_sizes = tw_sizes  # (half width, half height) [m] of each TW, for the plan
        sysid, compid = system_ids(index)
        self.sysid = sysid
        self.enc = MavEncoder(sysid, compid, key, link_id=AGENT_LINK)
        self.dec = MavDecoder(key, frame_cache)
        self.frame_cache = frame_cache
        # this step's traffic picture: ICAO address -> (TrafficReport, ENU position [m]) of the
        # other aircraft the world sent (those within ADS-B range)
        # (``traffic``; made from the SharedTable when one was handed over, when asked)
        self._traffic: dict[int, tuple[TrafficReport, np.ndarray]] | None = {}
        self._velocity: dict[int, np.ndarray] = {}  # ICAO address -> ENU ground velocity [m/s]
        # this step's intents: ICAO address -> Intent (of step k-1) of the aircraft in the
        # traffic picture whose whole intent came with this step's state (``intents``)
        self._intents_in: dict[int, Intent] | None = {}
        self.intent: Intent | None = None  # the one this agent broadcast last
        # the step's traffic as a SharedTable and this agent's rows of it (take_step), else None
        self._shared: tuple[SharedTable, np.ndarray] | None = None
        self.published = 0  # protobuf telemetry messages
        self.steps_done = 0
        self._lock = threading.Lock()
        self._own_icao = icao_address(aircraft_id)
        self._command_key = mav_key(run_id, aircraft_id, "command")
        self._state_key = mav_key(run_id, aircraft_id, "state")
        self.ended = threading.Event()
        self.started = threading.Event()  # the first state arrived: the world heard the plan
        self._subs = [bus.subscribe(self._state_key, self._on_state)]

    @property
    def traffic(self) -> dict[int, tuple[TrafficReport, np.ndarray]]:
        """This step's traffic picture: ICAO address -> (TrafficReport, ENU position [m])."""
        if self._traffic is None:
            table, rows = self._shared  # type: ignore[misc]
            es = [table.entries[r] for r in rows.tolist()]
            self._traffic = {e.icao: (e.report, e.enu) for e in es}
        return self._traffic

    @property
    def intents(self) -> dict[int, Intent]:
        """This step's intents: ICAO address -> Intent."""
        if self._intents_in is None:
            table, rows = self._shared  # type: ignore[misc]
            es = [table.entries[r] for r in rows[table.has_intent[rows]].tolist()]
            self._intents_in = {e.icao: e.intent for e in es}
        return self._intents_in

    # -- MAVLink in --------------------------------------------------------------------------

    def _on_state(self, key: str, payload: bytes) -> None:
        """One payload per step: the traffic (ADSB_VEHICLE of every aircraft in range), their
        intents, then this aircraft's TWFLEET_STATE; step END ends the run."""
        self.run_states(self._take_payload(payload))

    def _take_payload(self, payload: bytes) -> list:
        """:meth:`_on_state`'s parse: the picture kept, the TWFLEET_STATEs it brought."""
        todo = []
        with self._lock:
            # the ADSB_VEHICLEs this process already took in come with their TrafficReport,
            # ENU position and velocity (FrameCache "traffic" memo): one lookup each, in
            # payload order
            known = self.frame_cache.table("traffic") if self.frame_cache is not None else {}
            own = self._own_icao
            entries: list = []  # (TrafficReport, ENU, velocity) per other, None until made
            new: list = []  # (index in entries, message) of the ADSB_VEHICLEs new here
            adsb: dict[int, object] = {}  # ICAO address -> its ADSB_VEHICLE here
            parts: list = []  # the intents' frames
            for m in self.dec.decode(payload):
                v = known.get(id(m))
                if v is not None:
                    if v[0].icao != own:
                        entries.append(v)
                        adsb[v[0].icao] = m
                    continue
                mid = m.get_msgId()
                if mid in INTENT_IDS:
                    parts.append(m)
                elif mid == M.MAVLINK_MSG_ID_ADSB_VEHICLE:
                    if m.ICAO_address != own:
                        new.append((len(entries), m))
                        entries.append(None)
                        adsb[m.ICAO_address] = m
                elif mid == M.MAVLINK_MSG_ID_TWFLEET_STATE:
                    if m.get_srcSystem() != self.sysid:
                        self.dec.reject("wrong_source")
                    else:
                        todo.append(m)
            if todo:  # a step: its payload's traffic is the picture
                if new:
                    made = self._reports([m for _, m in new])
                    for (j, _), r in zip(new, made, strict=True):
                        entries[j] = r
                self._traffic = {r.icao: (r, p) for r, p, _ in entries}
                self._velocity = {r.icao: v for r, _, v in entries}
                self._shared = None
                self._intents_in = self._intents(parts, adsb) if parts else {}
        return todo

    def take_step(
        self,
        table: SharedTable,
        others: list[int],
        state: bytes,
        payload: Callable[[], bytes],
        defer: bool = False,
    ) -> list:
        """A step as a process that decoded its traffic once hands it over (shared_traffic):
        the table, the aircraft in range (the world's order) and this agent's TWFLEET_STATE
        frame. Equal to ``_on_state`` of the payload they make (``payload()``), counts
        included; with a row that could not be shared (or this aircraft's own), that payload
        is taken whole. ``defer``: the TWFLEET_STATEs are returned for :meth:`run_states`
        instead of run (a host that batches its agents' work of the step)."""
        rows = table.rows(others)
        if not table.shared[rows].all() or np.any(table.icao[rows] == self._own_icao):
            todo = self._take_payload(payload())
        else:
            todo = self._take_table(table, rows, state)
        if not defer:
            self.run_states(todo)
            return []
        return todo

    def _take_table(self, table: SharedTable, rows: np.ndarray, state: bytes) -> list:
        """:meth:`take_step`'s parse of this agent's rows of the table and its state frame."""
        todo = []
        with self._lock:
            for m in self.dec.decode(state):
                if m.get_msgId() != M.MAVLINK_MSG_ID_TWFLEET_STATE:
                    continue
                if m.get_srcSystem() != self.sysid:
                    self.dec.reject("wrong_source")
                else:
                    todo.append(m)
            if todo:
                self._traffic = self._intents_in = None  # made from the table when asked
                self._shared = (table, rows)
                self.dec.counts.frames += int(table.frames[rows].sum())
                bad = int(table.bad[rows].sum())
                if bad:
                    self.dec.reject("bad_intent", bad)
        return todo

    def run_states(self, todo: list, ahead: Ahead | None = None) -> None:
        """The TWFLEET_STATEs a payload brought: control steps, or the end of the run.
        ``ahead``: what the host made for the first control step (ahead_of)."""
        if todo:
            self.started.set()
        for m in todo:
            if m.step == END:
                self.ended.set()
                continue
            self.control(int(m.step), float(m.t), control_state(m), ahead)
            ahead = None

    # -- the control step --------------------------------------------------------------------

    def _pub(self, kind: str, *args: object, **kw: object) -> None:
        if self.telemetry is not None:
            getattr(self.telemetry, kind)(*args, **kw)
            self.published += 1

    def _reports(self, msgs: list) -> list[tuple[TrafficReport, np.ndarray, np.ndarray]]:
        """The TrafficReport, ENU position and ground velocity of each ADSB_VEHICLE new to
        this process (in one call each), kept in the FrameCache's "traffic" memo for its other
        nodes."""
        reps = [traffic_report(m) for m in msgs]
        enu = geodetic_to_enu(
            np.array([r.lat_deg for r in reps]),
            np.array([r.lon_deg for r in reps]),
            np.array([r.alt_m for r in reps]),
            self.origin,
        )
        vel = ground_velocity(reps, self.origin)
        out = list(zip(reps, np.asarray(enu, dtype=float), vel, strict=True))
        if self.frame_cache is not None:
            for m, v in zip(msgs, out, strict=True):
                self.frame_cache.set_derived(m, "traffic", v)
        return out

    def _picture(self) -> Picture:
        """The traffic picture as the agent's separation assurance takes it: each other
        aircraft's ENU position and ground velocity (ADSB_VEHICLE: course over ground from
        north, ground speed, vertical speed); for the candidates it asks, with its intent if
        it came (predicted positions; bounds: horizontal hypot(L, l), or the 2-norm's; its
        next TW; its resolution against this aircraft)."""
        own = self._own_icao
        if self._shared is not None:  # the process's table: this agent's rows of it
            table, rows = self._shared
            keys = table.keys[rows]
            pos, vel, span = table.pos[rows], table.vel[rows], table.span[rows]
            its = _RowIntents(table.entries, rows)
            resolves = table.resolves[rows]
        else:
            items = list(self.traffic.items())
            rep = [r for _, (r, _) in items]
            vel = np.array([self._velocity[a] for a, _ in items]).reshape(-1, 3)
            pos = np.array([p for _, (_, p) in items], dtype=float).reshape(-1, 3)
            keys = [r.callsign for r in rep]
            its = [self.intents.get(a) for a, _ in items]
            span = np.array([(np.nan, np.nan) if it is None else it.z_span for it in its])
            resolves = np.array([it is not None and bool(it.resolutions) for it in its], bool)
        if not len(keys):
            return Picture([], np.zeros((0, 3)), np.zeros((0, 3)), lambda j: None)

        def make(j: int) -> OtherAircraft:
            it = its[j]
            if it is None:
                return OtherAircraft(keys[j], pos[j], vel[j])
            bh, bv = it.separation_bounds
            r = it.resolving(own)
            return OtherAircraft(
                keys[j], pos[j], vel[j], path_t=it.times, path=it.positions, bound_h=bh,
                bound_v=bv, next_tw=_next_tw(it),
                kept=np.array([[q.nx, q.ny, q.nz] for q in it.resolutions if q.icao != own]
                              ).reshape(-1, 3),
                resolving=None if r is None else TheirResolution(
                    r.t_s, np.array([r.nx, r.ny, r.nz]), (r.t_in, r.t_out),
                    (r.offset, r.offset_rate, it.t_s)),
            )  # fmt: skip

        mine = np.array([j for j in np.flatnonzero(resolves).tolist()
                         if its[j].resolving(own) is not None], dtype=np.intp)  # fmt: skip
        if self._shared is None:
            return Picture(keys, pos, vel, make, span, mine)
        table, rows = self._shared

        def paths(idx: np.ndarray, own_t: np.ndarray, t_now: float) -> np.ndarray:
            return table.expected(rows[idx], own_t, t_now)

        return Picture(keys, pos, vel, make, span, mine, paths)

    def _intents(self, parts: list, adsb: dict[int, object]) -> dict[int, Intent]:
        """The intents of a payload's frames, by the aircraft they claim; each aircraft's
        frames judged once per process (FrameCache "intent" memo: the world forwards the same
        signed frames to every receiver in range), the drops counted by every receiver."""
        groups: dict[int, list] = {}
        cur, g = -1, []
        for m in parts:  # an aircraft's frames come in one run (the world forwards them so)
            a = m.icao_address
            if a != cur:
                cur = a
                g = groups.setdefault(a, [])
            g.append(m)
        fc = self.frame_cache
        table = fc.table("intent") if fc is not None else None
        out: dict[int, Intent] = {}
        for icao, msgs in groups.items():
            a = adsb.get(icao)
            src = None if a is None else (a.get_srcSystem(), a.get_srcComponent())
            ids = tuple(map(id, msgs))
            memo: _Judged | None = table.get(ids[0]) if table is not None else None
            if memo is None or memo[0] != ids or memo[2] != src:
                memo = (ids, msgs, src, *judge_intent(msgs, src))
                if fc is not None:
                    fc.set_derived(msgs[0], "intent", memo)
            wrong, bad, it = memo[3], memo[4], memo[5]
            if wrong:
                self.dec.reject("wrong_source", wrong)
            if bad:
                self.dec.reject("bad_intent", bad)
            if it is not None:
                out[icao] = it
        return out

    def _log_traffic(self, t: float, k: int, state: np.ndarray) -> None:
        if self.telemetry is None:
            return
        from logs import schema as S

        if self._shared is not None:  # the table's rows: only the nearest reports are read
            table, rows = self._shared
            pos = table.pos[rows]
            known, with_intent = len(rows), int(table.has_intent[rows].sum())
            entries = table.entries

            def report(j: int) -> TrafficReport:
                return entries[int(rows[j])].report
        else:
            reps = [r for r, _ in self.traffic.values()]
            pos = np.array([p for _, p in self.traffic.values()]).reshape(-1, 3)
            known, with_intent, report = len(reps), len(self.intents), reps.__getitem__
        msg = S.Traffic(t_s=t, step=k, aircraft_id=self.id, known=known,
                        intents_known=with_intent)  # fmt: skip
        if known and self.traffic_log > 0:
            rel = pos - state[None, 0:3]
            order = np.argsort(np.hypot(rel[:, 0], rel[:, 1]), kind="stable")[: self.traffic_log]
            for j in order.tolist():
                r = report(j)
                msg.nearest.add(
                    aircraft_id=r.callsign,
                    icao_address=r.icao,
                    lat_deg=r.lat_deg,
                    lon_deg=r.lon_deg,
                    alt_m=r.alt_m,
                    heading_deg=r.heading_deg,
                    hor_velocity_ms=r.hor_velocity_ms,
                    ver_velocity_ms=r.ver_velocity_ms,
                    east_m=float(rel[j, 0]),
                    north_m=float(rel[j, 1]),
                    up_m=float(rel[j, 2]),
                )
        self.telemetry.publish_message(self.id, "traffic", msg)
        self.published += 1

    def control(self, k: int, t: float, state: np.ndarray, ahead: Ahead | None = None) -> None:
        """Control step k from the measured state: telemetry, then the intent and the command
        (last, so that the world, once it has every command, has every agent's telemetry of
        the step too). The intent changes nothing in the flight: the world forwards it.
        ``ahead``: what the host made for the step with its other agents' (ahead_of)."""
        t_start = time.perf_counter()
        st = self.agent.step(t, state, traffic=self._picture(), ahead=ahead)
        status = STATUS_SOLVED
        if st.fallback:
            status = STATUS_ZERO if not np.any(st.u) else STATUS_TAIL
        if self.telemetry is not None:
            self._pub("horizon", t, k, self.id, st.mpc.h, st.predicted)
            self._pub(
                "control",
                t,
                k,
                self.id,
                self.model,
                inputs=st.inputs,
                u=st.u,
                n_scenarios=st.n_scenarios,
                solve_ms=st.mpc.solve_ms,
                status=st.mpc.status,
                fallback=st.fallback or "",
                cuts=st.mpc.cuts,
                iterations=st.mpc.iterations,
            )
            self._pub("wind", t, k, self.id, st.wind_scenarios)
            self._log_traffic(t, k, state)
            for kind, detail in st.events:
                self._pub("event", t, k, self.id, kind, detail)
            if st.fallback:
                self._pub("event", t, k, self.id, event_kind(st.fallback), st.fallback)
        step_ms = (time.perf_counter() - t_start) * 1e3  # the whole control step
        bounds, two_norm = horizon_bounds(st.mpc.h, len(st.predicted))
        if st.spread is not None:  # the uncertainty of the predicted positions themselves
            bounds = np.where(np.isnan(bounds[:, :1]), np.nan, st.spread)
        self.intent = Intent(
            icao=self._own_icao,
            step=k,
            t_s=t,
            ts_s=self.agent.ts,
            positions=st.predicted,
            bounds=bounds,
            two_norm=two_norm,
            next_tw=next_tw(self.agent.tws, t),
            resolutions=self._resolutions(st),
        )
        self.enc.sync()
        frames = (
            self.enc.intent(self.intent)
            + self.enc.mpc_status(
                k,
                step_ms,
                st.first_bound,
                st.n_scenarios,
                st.mpc.cuts,
                st.mpc.iterations,
                status,
            )
            + self.enc.command(k, st.inputs, st.u, status)
        )
        self.steps_done = k + 1
        self.bus.publish(self._command_key, frames)

    def _resolutions(self, st: AgentStep) -> tuple[Resolving, ...]:
        """The conflicts the step resolves (avoidance "mpc"), for the intent: by the
        intruders' ICAO addresses (their callsigns in this step's traffic picture)."""
        res = st.avoidance.resolving if st.avoidance is not None else []
        if not res:
            return ()
        icao = {r.callsign: a for a, (r, _) in self.traffic.items()}
        return tuple(Resolving(icao[k], t0, *w, *(float(v) for v in n), *plane)
                     for k, t0, w, n, plane in res if k in icao)  # fmt: skip

    # -- start and end -----------------------------------------------------------------------

    def announce(self) -> None:
        """Publish the plan (TWFLEET_TW frames): the world takes it as 'ready'."""
        tws = self.agent.tws
        sizes = self.tw_sizes or [(0.0, 0.0)] * len(tws)
        frames = b"".join(
            self.enc.tw(i + 1, len(tws), float(tw.t_s), np.asarray(tw.position), *sizes[i])
            for i, tw in enumerate(tws)
        )
        self.bus.publish(mav_key(self.run_id, self.id, "plan"), frames)

    def report(self) -> None:
        """The AgentReport (telemetry published, frames accepted and dropped)."""
        if self.telemetry is None:
            return
        self.telemetry.report(self.id, self.published, self.dec.counts)

    def close(self) -> None:
        for s in self._subs:
            s.undeclare()


__all__ = [
    "AGENT_LINK", "AgentNode", "SharedTable", "SharedTraffic", "event_kind", "ground_velocity",
    "judge_intent", "judged", "prejudge", "shared_traffic",
]  # fmt: skip
