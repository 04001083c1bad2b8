"""Reading a run's MCAP back: raw records (``read_mcap``) and typed numpy arrays per aircraft
(``read_run``); ``run_log`` decodes the same records held in memory by a live run's recorder.
A step's inputs and u are the world's ``applied`` record (in older logs, the controls).

A file cut short (a run killed midway) is read up to its last complete chunk and flagged
``truncated``, with ``reached_s`` saying how far the data reaches. A file that is not MCAP,
is corrupted (a CRC, decompression or record error anywhere), or holds no complete data chunk
raises ``LogError``.
"""

from __future__ import annotations

import struct
from dataclasses import KW_ONLY, dataclass, field
from pathlib import Path

import numpy as np
from mcap.exceptions import EndOfFile
from mcap.records import Attachment, Channel, Footer, Message, Metadata, Schema
from mcap.stream_reader import StreamReader

from comms.keys import aircraft_key, parse_key, run_key
from comms.mavlink.drops import DROP_REASONS
from logs import schema as S
from logs.contents import RUN_METADATA, SCENARIO_ATTACHMENT, McapContents

Array = np.ndarray


class LogError(ValueError):
    """An unreadable run log; the message names the file and the reason."""


def read_mcap(path: str | Path) -> McapContents:
    """Every record of the file, in order, up to its end or its last complete record."""
    path = Path(path)
    try:
        fh = open(path, "rb")  # noqa: SIM115 (closed below)
    except OSError as exc:
        raise LogError(f"{path}: cannot open: {exc.strerror or exc}") from exc
    meta: dict[str, dict[str, str]] = {}
    att: dict[str, bytes] = {}
    topics: dict[str, str] = {}
    by_id: dict[int, str] = {}
    schemas: dict[int, str] = {}
    msgs: dict[str, list[bytes]] = {}
    times: dict[str, list[int]] = {}
    count, reached, complete, problem = 0, 0, False, ""
    try:
        with fh:
            head = fh.read(8)
            if head != b"\x89MCAP0\r\n":
                raise LogError(f"{path}: not an MCAP file (bad magic {head[:8]!r})")
            fh.seek(0)
            try:
                for rec in StreamReader(fh, validate_crcs=True).records:
                    if isinstance(rec, Message):
                        topic = by_id.get(rec.channel_id)
                        if topic is None:
                            raise LogError(
                                f"{path}: corrupted: message on unknown channel {rec.channel_id}"
                            )
                        msgs[topic].append(rec.data)
                        times[topic].append(rec.log_time)
                        count += 1
                        reached = max(reached, rec.log_time)
                    elif isinstance(rec, Channel):
                        by_id[rec.id] = rec.topic
                        topics[rec.topic] = schemas.get(rec.schema_id, "")
                        msgs.setdefault(rec.topic, [])
                        times.setdefault(rec.topic, [])
                    elif isinstance(rec, Schema):
                        schemas[rec.id] = rec.name
                    elif isinstance(rec, Metadata):
                        meta[rec.name] = dict(rec.metadata)
                    elif isinstance(rec, Attachment):
                        att[rec.name] = rec.data
                    elif isinstance(rec, Footer):
                        complete = True
            except LogError:
                raise
            except (EndOfFile, EOFError, struct.error) as exc:  # cut short (a killed run): a
                # record whose bytes end early (struct.error: a header read past the end)
                problem = f"cut short ({type(exc).__name__})"
            except Exception as exc:  # CRC, zstd, record errors: the bytes are damaged
                why = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__
                raise LogError(
                    f"{path}: corrupted after {count} messages, at t = {reached / 1e9:g} s ({why})"
                ) from exc
    except LogError:
        raise
    if count == 0:
        why = f" ({problem})" if problem else ""
        raise LogError(f"{path}: no complete data chunk: the file holds no messages{why}")
    return McapContents(
        path,
        meta,
        att,
        topics,
        messages=msgs,
        log_ns=times,
        count=count,
        complete=complete,
        reached_ns=reached,
        problem=problem,
    )


# ------------------------------------------------------------------------------------------
# typed arrays


def _state_row(s: object) -> tuple[float, ...]:
    return (s.x_m, s.y_m, s.z_m, s.tas_ms, s.heading_rad, s.path_angle_rad, s.mass_kg)


@dataclass
class AircraftLog:
    """One aircraft's telemetry as arrays (SI, ENU). Steps k = 0..K for states and tracking,
    0..K-1 for controls and the horizon."""

    id: str
    plan: object | None  # the Plan message
    t: Array  # (K+1,) [s]
    step: Array  # (K+1,)
    _: KW_ONLY
    state: Array  # (K+1, 7) true
    measured: Array  # (K+1, 7)
    wind_truth: Array  # (K+1, 3) [m/s]
    ref_position: Array  # (K+1, 3)
    ref_velocity: Array  # (K+1, 3)
    xi: Array  # (K+1, 3) (L, l, v)
    t_control: Array  # (K,)
    inputs: Array  # (K, 4) agents.models layout: what the world applied (``applied``)
    u: Array  # (K, 3)
    source: list[str]  # (K,) "agent" | "fallback" | "lost": where each step's inputs came from
    n_scenarios: Array  # (K,) the agent's (control messages; 0 where it sent none)
    solve_ms: Array  # (K,)
    status: list[str]
    fallback: list[str]
    cuts: Array  # (K,)
    iterations: Array  # (K,)
    bounds: Array  # (K, M, c): h over the horizon
    predicted: Array  # (K, M, 3)
    wind_samples: Array  # (K, S, M, 3)
    tw_crossings: list[dict] = field(default_factory=list)
    location: Array | None = None  # (K+1, 3) lat [deg], lon [deg], alt [m]
    traffic_known: Array | None = None  # (K,) aircraft in the agent's traffic picture
    traffic: list = field(default_factory=list)  # the Traffic messages, steps 0..K-1
    report: dict[str, int] | None = None  # the agent's last word (frames accepted, dropped)


@dataclass
class RunLog:
    contents: McapContents
    run_id: str
    metadata: dict[str, str]
    scenario_text: str
    _: KW_ONLY
    aircraft: dict[str, AircraftLog]
    events: list[dict]
    world_report: dict[str, int] | None = None

    @property
    def truncated(self) -> bool:
        return not self.contents.complete


def _decode(cls: type, payloads: list[bytes]) -> list:
    return [cls.FromString(p) for p in payloads]


def _wind_samples(winds: list) -> Array:
    """(K, S, M, 3), S the largest sample count; steps with fewer samples (an AR model not yet
    identified has only the forecast) are padded with NaN, steps without any (None) are NaN."""
    k = len(winds)
    s = max((w.n_samples for w in winds if w is not None), default=0)
    m = max((w.horizon for w in winds if w is not None), default=0)
    out = np.full((k, s, m, 3), np.nan)
    for i, w in enumerate(winds):
        if w is not None:
            out[i, : w.n_samples, : w.horizon] = np.reshape(w.wind_ms, (w.n_samples, w.horizon, 3))
    return out


def _predicted(hor: list, m: int) -> Array:
    """(K, M, 3); NaN at steps without a prediction (an agent lost)."""
    out = np.full((len(hor), m, 3), np.nan)
    for i, h in enumerate(hor):
        if h is not None and len(h.predicted_m) == 3 * m:
            out[i] = np.reshape(h.predicted_m, (m, 3))
    return out


REPORT_FIELDS = ("accepted", *DROP_REASONS)


def _report(r: object) -> dict[str, int]:
    """An AgentReport as {accepted, <drop reason>: count}, plus telemetry_published."""
    out = {"accepted": int(r.frames_accepted)}
    out.update({f: int(getattr(r, f"dropped_{f}")) for f in REPORT_FIELDS[1:]})
    out["telemetry_published"] = int(r.telemetry_published)
    return out


def _by_step(msgs: list, k: int) -> list:
    """The first message of each step 0..k-1 (None where a step has none): the agents' own
    channels may miss steps (an agent lost) and, in logs before the world's ``applied``
    record, hold a second message for the step at which an agent was lost."""
    out: list = [None] * k
    for m in msgs:
        if m.step < k and out[m.step] is None:
            out[m.step] = m
    return out


def _control_inputs(c: object, model: str) -> tuple[float, float, float, float]:
    if model == "simple":
        return (c.thrust_n, c.bank_rad, c.path_angle_cmd_rad, c.path_angle_rate_rads)
    return (c.thrust_n, c.bank_rad, c.alpha_rad, 0.0)


def _aircraft(cont: McapContents, run_id: str, aid: str, with_location: bool) -> AircraftLog:
    def msgs(ch: str) -> list:
        return _decode(S.CHANNELS[ch], cont.messages.get(aircraft_key(run_id, aid, ch), []))

    plan = msgs("plan")
    states = msgs("state")
    track = msgs("tracking")
    applied = msgs("applied")
    ctrl = msgs("control")
    winds = msgs("wind_samples")
    hor = msgs("horizon")
    traffic = msgs("traffic")
    report = msgs("report")
    model = plan[0].model if plan else "complex"
    # a log cut short: keep the steps every channel of the world reached (states and tracking
    # at k = 0..K, the applied record at 0..K-1)
    k1 = max(min(len(states), len(track)) - 1, 0)
    if applied:  # the world's record of what it flew
        have = {m.step for m in applied}
        k = next((j for j in range(k1 + 1) if j not in have), k1)
        rec = _by_step(applied, k)
        inputs = np.array([tuple(m.inputs) for m in rec]).reshape(k, 4)
        u = np.array([tuple(m.u) for m in rec]).reshape(k, 3)
        source = [m.source for m in rec]
        ctrl = _by_step(ctrl, k)
    else:  # a log written before the applied record: the controls were the record, the
        # world's own ("agent lost", u = 0) where an agent's proposal of the step also came
        k = k1
        ctrl = _by_step(sorted(ctrl, key=lambda c: c.status != "agent lost"), k)
        k = next((j for j, c in enumerate(ctrl) if c is None), k)
        ctrl = ctrl[:k]
        inputs = np.array([_control_inputs(c, model) for c in ctrl]).reshape(k, 4)
        u = np.array([tuple(c.u) for c in ctrl]).reshape(k, 3)
        source = ["lost" if c.status == "agent lost" else "fallback" if c.fallback else "agent"
                  for c in ctrl]  # fmt: skip
    states, track = states[: k + 1], track[: k + 1]
    hor, winds, traffic = _by_step(hor, k), _by_step(winds, k), _by_step(traffic, k)
    first = next((h for h in hor if h is not None), None)
    cols = first.bound_columns if first is not None else 3
    m = len(first.bounds) // max(cols, 1) if first is not None else 0
    lost_at = next((j for j, src in enumerate(source) if src == "lost"), None)
    fallback = [
        f"agent lost at step {lost_at}" if src == "lost" else (c.fallback if c else "")
        for src, c in zip(source, ctrl, strict=True)
    ]
    loc = None
    if with_location:
        fixes = msgs("location")[: k + 1]
        loc = np.array([(f.latitude, f.longitude, f.altitude) for f in fixes]).reshape(-1, 3)
    t = np.array([s.t_s for s in states])
    return AircraftLog(
        id=aid,
        plan=plan[0] if plan else None,
        t=t,
        step=np.array([s.step for s in states], dtype=np.int64),
        state=np.array([_state_row(s.true_state) for s in states]).reshape(-1, 7),
        measured=np.array([_state_row(s.measured) for s in states]).reshape(-1, 7),
        wind_truth=np.array([tuple(s.wind_ms) for s in states]).reshape(-1, 3),
        ref_position=np.array([tuple(t.ref_position_m) for t in track]).reshape(-1, 3),
        ref_velocity=np.array([tuple(t.ref_velocity_ms) for t in track]).reshape(-1, 3),
        xi=np.array([tuple(t.xi_m) for t in track]).reshape(-1, 3),
        t_control=t[:k],
        inputs=inputs,
        u=u,
        source=source,
        n_scenarios=np.array([c.n_scenarios if c else 0 for c in ctrl], dtype=np.int64),
        solve_ms=np.array([c.solve_ms if c else 0.0 for c in ctrl]),
        status=[c.status if c else "agent lost" for c in ctrl],
        fallback=fallback,
        cuts=np.array([c.cuts if c else 0 for c in ctrl], dtype=np.int64),
        iterations=np.array([c.iterations if c else 0 for c in ctrl], dtype=np.int64),
        bounds=np.array(
            [
                h.bounds if h is not None and len(h.bounds) == m * cols else [np.nan] * (m * cols)
                for h in hor
            ]  # fmt: skip
        ).reshape(k, m, cols),
        predicted=_predicted(hor, m),
        wind_samples=_wind_samples(winds),
        tw_crossings=[
            {
                "index": c.index,
                "t_s": c.t_s,
                "time_error_s": c.time_error_s,
                "lateral_miss_m": c.lateral_miss_m,
                "vertical_miss_m": c.vertical_miss_m,
            }
            for c in msgs("tw_crossing")
            if c.step < k
        ],
        location=loc,
        traffic_known=np.array([tr.known if tr else 0 for tr in traffic], dtype=np.int64),
        traffic=traffic,
        report=_report(report[0]) if report else None,
    )


def run_log(cont: McapContents, with_location: bool = False) -> RunLog:
    """A run's records (from a file, ``read_mcap``, or from a live run's memory,
    logs.recorder) as typed arrays per aircraft: one decoding for both."""
    meta = cont.metadata.get(RUN_METADATA)
    if meta is None or "run_id" not in meta:
        raise LogError(f"{cont.path}: not a twfleet run log (no '{RUN_METADATA}' metadata)")
    run_id = meta["run_id"]
    ids: list[str] = []
    for topic in cont.topics:
        try:
            key = parse_key(topic)
        except ValueError:
            continue
        if key.run_id == run_id and key.family == "aircraft" and key.aircraft_id not in ids:
            ids.append(key.aircraft_id)
    order = meta.get("aircraft", "")
    if order:
        known = [i for i in order.split(",") if i in ids]
        ids = known + [i for i in ids if i not in known]
    events = [
        {
            "t_s": e.t_s,
            "step": e.step,
            "aircraft_id": e.aircraft_id,
            "kind": e.kind,
            "reason": e.reason,
        }
        for e in _decode(S.Event, cont.messages.get(run_key(run_id, "events"), []))
    ]
    text = cont.attachments.get(SCENARIO_ATTACHMENT, b"").decode()
    world = _decode(S.AgentReport, cont.messages.get(run_key(run_id, "report"), []))
    return RunLog(
        cont,
        run_id,
        meta,
        text,
        aircraft={aid: _aircraft(cont, run_id, aid, with_location) for aid in ids},
        events=events,
        world_report=_report(world[0]) if world else None,
    )


def read_run(path: str | Path, with_location: bool = False) -> RunLog:
    """The run in ``path`` as typed arrays per aircraft (see AircraftLog)."""
    return run_log(read_mcap(path), with_location)


__all__ = ["AircraftLog", "LogError", "McapContents", "RunLog", "read_mcap", "read_run", "run_log"]
