"""Reading a run's MCAP back: raw records (``read_mcap``) and typed numpy arrays per aircraft
(``read_run``).

A file cut short (a run killed midway) is read up to its last complete chunk and flagged
``truncated``, with ``reached_s`` saying how far the data reaches. A file that is not MCAP,
is corrupted (a CRC, decompression or record error anywhere), or holds no complete data chunk
raises ``LogError``.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from mcap.exceptions import EndOfFile
from mcap.records import Attachment, Channel, Footer, Message, Metadata, Schema
from mcap.stream_reader import StreamReader

from comms.keys import parse_key, run_prefix
from comms.mavlink.drops import DROP_REASONS
from logs import schema as S
from logs.recorder import RUN_METADATA, SCENARIO_ATTACHMENT

Array = np.ndarray


class LogError(ValueError):
    """An unreadable run log; the message names the file and the reason."""


@dataclass
class McapContents:
    path: Path
    metadata: dict[str, dict[str, str]]
    attachments: dict[str, bytes]
    topics: dict[str, str]  # topic -> schema name
    messages: dict[str, list[bytes]]  # topic -> payloads in file order
    log_ns: dict[str, list[int]]  # topic -> log times
    count: int
    complete: bool  # the footer was reached
    reached_ns: int  # largest log time read
    problem: str = ""  # why reading stopped early

    @property
    def reached_s(self) -> float:
        return self.reached_ns / 1e9

    def warning(self) -> str | None:
        if self.complete:
            return None
        return (
            f"warning: {self.path}: the log is incomplete ({self.problem}); "
            f"its data reaches t = {self.reached_s:g} s ({self.count} messages)"
        )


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
    return McapContents(path, meta, att, topics, msgs, times, count, complete, reached, problem)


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
    state: Array  # (K+1, 7) true
    measured: Array  # (K+1, 7)
    wind_truth: Array  # (K+1, 3) [m/s]
    ref_position: Array  # (K+1, 3)
    ref_velocity: Array  # (K+1, 3)
    xi: Array  # (K+1, 3) (L, l, v)
    t_control: Array  # (K,)
    inputs: Array  # (K, 4) agents.models layout
    u: Array  # (K, 3)
    n_scenarios: Array  # (K,)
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
    identified has only the forecast) are padded with NaN."""
    k = len(winds)
    s = max((w.n_samples for w in winds), default=0)
    m = max((w.horizon for w in winds), default=0)
    out = np.full((k, s, m, 3), np.nan)
    for i, w in enumerate(winds):
        out[i, : w.n_samples, : w.horizon] = np.reshape(w.wind_ms, (w.n_samples, w.horizon, 3))
    return out


def _predicted(hor: list, m: int) -> Array:
    """(K, M, 3); NaN at steps without a prediction (an agent lost)."""
    out = np.full((len(hor), m, 3), np.nan)
    for i, h in enumerate(hor):
        if len(h.predicted_m) == 3 * m:
            out[i] = np.reshape(h.predicted_m, (m, 3))
    return out


REPORT_FIELDS = ("accepted", *DROP_REASONS)


def _report(r: object) -> dict[str, int]:
    """An AgentReport as {accepted, <drop reason>: count}, plus telemetry_published."""
    out = {"accepted": int(r.frames_accepted)}
    out.update({f: int(getattr(r, f"dropped_{f}")) for f in REPORT_FIELDS[1:]})
    out["telemetry_published"] = int(r.telemetry_published)
    return out


def _aircraft(cont: McapContents, prefix: str, aid: str, with_location: bool) -> AircraftLog:
    def msgs(ch: str) -> list:
        return _decode(S.CHANNELS[ch], cont.messages.get(f"{prefix}/aircraft/{aid}/{ch}", []))

    plan = msgs("plan")
    states = msgs("state")
    track = msgs("tracking")
    ctrl = msgs("control")
    winds = msgs("wind_samples")
    hor = msgs("horizon")
    traffic = msgs("traffic")
    report = msgs("report")
    # a log cut short: keep the steps every channel reached (controls end one step earlier)
    k1 = min(len(states), len(track))
    k = min(len(ctrl), len(winds), len(hor), max(k1 - 1, 0))
    states, track, ctrl, winds, hor = states[: k + 1], track[: k + 1], ctrl[:k], winds[:k], hor[:k]
    model = plan[0].model if plan else "complex"
    inputs = np.zeros((k, 4))
    for i, c in enumerate(ctrl):
        inputs[i, 0], inputs[i, 1] = c.thrust_n, c.bank_rad
        if model == "simple":
            inputs[i, 2], inputs[i, 3] = c.path_angle_cmd_rad, c.path_angle_rate_rads
        else:
            inputs[i, 2] = c.alpha_rad
    cols = hor[0].bound_columns if k else 3
    m = len(hor[0].bounds) // max(cols, 1) if k else 0
    loc = None
    if with_location:
        fixes = msgs("location")[: k + 1]
        loc = np.array([(f.latitude, f.longitude, f.altitude) for f in fixes]).reshape(-1, 3)
    return AircraftLog(
        id=aid,
        plan=plan[0] if plan else None,
        t=np.array([s.t_s for s in states]),
        step=np.array([s.step for s in states], dtype=np.int64),
        state=np.array([_state_row(s.true_state) for s in states]).reshape(-1, 7),
        measured=np.array([_state_row(s.measured) for s in states]).reshape(-1, 7),
        wind_truth=np.array([tuple(s.wind_ms) for s in states]).reshape(-1, 3),
        ref_position=np.array([tuple(t.ref_position_m) for t in track]).reshape(-1, 3),
        ref_velocity=np.array([tuple(t.ref_velocity_ms) for t in track]).reshape(-1, 3),
        xi=np.array([tuple(t.xi_m) for t in track]).reshape(-1, 3),
        t_control=np.array([c.t_s for c in ctrl]),
        inputs=inputs,
        u=np.array([tuple(c.u) for c in ctrl]).reshape(-1, 3),
        n_scenarios=np.array([c.n_scenarios for c in ctrl], dtype=np.int64),
        solve_ms=np.array([c.solve_ms for c in ctrl]),
        status=[c.status for c in ctrl],
        fallback=[c.fallback for c in ctrl],
        cuts=np.array([c.cuts for c in ctrl], dtype=np.int64),
        iterations=np.array([c.iterations for c in ctrl], dtype=np.int64),
        bounds=np.array([tuple(h.bounds) for h in hor]).reshape(k, m, cols),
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
        traffic_known=np.array([tr.known for tr in traffic[:k]], dtype=np.int64),
        traffic=traffic[:k],
        report=_report(report[0]) if report else None,
    )


def read_run(path: str | Path, with_location: bool = False) -> RunLog:
    """The run in ``path`` as typed arrays per aircraft (see AircraftLog)."""
    cont = read_mcap(path)
    meta = cont.metadata.get(RUN_METADATA)
    if meta is None or "run_id" not in meta:
        raise LogError(f"{cont.path}: not a twfleet run log (no '{RUN_METADATA}' metadata)")
    run_id = meta["run_id"]
    prefix = run_prefix(run_id)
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
        for e in _decode(S.Event, cont.messages.get(f"{prefix}/events", []))
    ]
    text = cont.attachments.get(SCENARIO_ATTACHMENT, b"").decode()
    world = _decode(S.AgentReport, cont.messages.get(f"{prefix}/report", []))
    return RunLog(
        cont,
        run_id,
        meta,
        text,
        {aid: _aircraft(cont, prefix, aid, with_location) for aid in ids},
        events,
        _report(world[0]) if world else None,
    )


__all__ = ["AircraftLog", "LogError", "McapContents", "RunLog", "read_mcap", "read_run"]
