"""Reading a run's MCAP back: raw records (``read_mcap``) and typed numpy arrays per aircraft
(``read_run``); ``run_log`` decodes the same records held in memory by a live run's recorder.
A step's inputs and u are the world's ``applied`` record (in older logs, the controls).

A file cut short (a run killed midway) is read up to its last complete chunk and flagged
``truncated``, with ``reached_s`` saying how far the data reaches. A file that is not MCAP,
is corrupted (a CRC, decompression or record error anywhere), or holds no complete data chunk
raises ``LogError``.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import KW_ONLY, dataclass, field
from pathlib import Path

import numpy as np

from comms.keys import aircraft_key, parse_key, run_key
from comms.mavlink.drops import DROP_REASONS
from logs import columns
from logs import schema as S
from logs.columns import Columns
from logs.contents import RUN_METADATA, SCENARIO_ATTACHMENT, McapContents
from logs.scan import MAGIC, CutShort, Damaged, scan

Array = np.ndarray


class LogError(ValueError):
    """An unreadable run log; the message names the file and the reason."""


def _wanted(channels: frozenset[str] | None):  # noqa: ANN202
    """The topic filter of ``channels`` (channel names: the last chunk of a key)."""
    if channels is None:
        return None
    return lambda topic: topic.rsplit("/", 1)[-1] in channels


def read_mcap(path: str | Path, channels: Iterable[str] | None = None) -> McapContents:
    """Every record of the file, in order, up to its end or its last complete record; of the
    messages, only those of ``channels`` (channel names such as ``state``, see
    logs.schema.CHANNELS; all when None). ``count`` and ``reached_ns`` count every message."""
    path = Path(path)
    chans = None if channels is None else frozenset(channels)
    try:
        with open(path, "rb") as fh:
            head = fh.read(8)
    except OSError as exc:
        raise LogError(f"{path}: cannot open: {exc.strerror or exc}") from exc
    if head != MAGIC:
        raise LogError(f"{path}: not an MCAP file (bad magic {head[:8]!r})")
    try:
        got = scan(path, _wanted(chans))
    except CutShort as exc:  # a record whose bytes end early: a killed run
        got = exc.args[0]
        got.problem = "cut short (EndOfFile)"
    except OSError as exc:
        raise LogError(f"{path}: cannot read: {exc.strerror or exc}") from exc
    except Damaged as exc:  # CRC, zstd, record errors: the bytes are damaged
        got, err = exc.args
        why = f"{type(err).__name__}: {err}" if str(err) else type(err).__name__
        raise LogError(
            f"{path}: corrupted after {got.count} messages, at t = {got.reached_ns / 1e9:g} s "
            f"({why})"
        ) from err
    if got.count == 0:
        why = f" ({got.problem})" if got.problem else ""
        raise LogError(f"{path}: no complete data chunk: the file holds no messages{why}")
    return McapContents(
        path,
        got.metadata,
        got.attachments,
        got.topics,
        messages=got.messages,
        log_ns=got.log_ns,
        count=got.count,
        complete=got.complete,
        reached_ns=got.reached_ns,
        problem=got.problem,
        channels=chans,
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
    """Bulk-decoded (logs.columns) where the channels allow it, else message by message: the
    same arrays either way."""
    fast = _aircraft_bulk(cont, run_id, aid, with_location)
    return fast if fast is not None else _aircraft_each(cont, run_id, aid, with_location)


STATE_FIELDS = ("x_m", "y_m", "z_m", "tas_ms", "heading_rad", "path_angle_rad", "mass_kg")


def _fixed(c: Columns, name: str, width: int) -> Array | None:
    """A repeated double field with ``width`` values in every message, as (n, width)."""
    r = c.repeated(name)
    if r is None or not np.all(r[1] == width):
        return None
    return r[0].reshape(-1, width)


def _ragged(c: Columns, name: str, idx: Array, width: int) -> Array | None:
    """Rows ``idx`` (-1: none) of a repeated double field as (len(idx), width), NaN where a
    message has none or another count."""
    r = c.repeated(name)
    if r is None:
        return None
    vals, cnt = r
    start = np.concatenate([[0], np.cumsum(cnt)])
    out = np.full((len(idx), width), np.nan)
    ok = np.flatnonzero((idx >= 0) & (cnt[np.maximum(idx, 0)] == width))
    if len(ok) and width:
        src = start[idx[ok]][:, None] + np.arange(width)
        out[ok] = vals[src]
    return out


def _first_of_step(step: Array, k: int) -> Array:
    """For steps 0..k-1 the index of the first message of the step, -1 where none (see
    _by_step)."""
    out = np.full(k, -1, dtype=np.int64)
    sel = np.flatnonzero(step < k)
    if len(sel):
        steps, first = np.unique(step[sel], return_index=True)
        out[steps] = sel[first]
    return out


def _aircraft_bulk(
    cont: McapContents, run_id: str, aid: str, with_location: bool
) -> AircraftLog | None:
    """_aircraft_each's arrays from column-decoded channels, None where a channel cannot be
    decoded in bulk or the log predates the applied record."""

    def payloads(ch: str) -> list[bytes]:
        return cont.messages.get(aircraft_key(run_id, aid, ch), [])

    def msgs(ch: str) -> list:
        return _decode(S.CHANNELS[ch], payloads(ch))

    if not payloads("applied"):
        return None
    cs = columns.decode(S.AircraftState, payloads("state"))
    ct = columns.decode(S.Tracking, payloads("tracking"))
    ca = columns.decode(S.Applied, payloads("applied"))
    cc = columns.decode(S.Control, payloads("control"))
    ch = columns.decode(S.Horizon, payloads("horizon"))
    if cs is None or ct is None or ca is None or cc is None or ch is None:
        return None
    true_c, meas_c = cs.message("true_state"), cs.message("measured")
    true = [true_c.scalar(f) for f in STATE_FIELDS]
    meas = [meas_c.scalar(f) for f in STATE_FIELDS]
    wind = _fixed(cs, "wind_ms", 3)
    t_s, st_step = cs.scalar("t_s"), cs.scalar("step")
    refp, refv, xi = (_fixed(ct, f, 3) for f in ("ref_position_m", "ref_velocity_ms", "xi_m"))
    a_step, a_in, a_u, a_src = (
        ca.scalar("step"), _fixed(ca, "inputs", 4), _fixed(ca, "u", 3), ca.strings("source")
    )  # fmt: skip
    c_cols = {f: cc.scalar(f) for f in ("step", "n_scenarios", "solve_ms", "cuts", "iterations")}
    c_status, c_fallback = cc.strings("status"), cc.strings("fallback")
    h_step, h_cols = ch.scalar("step"), ch.scalar("bound_columns")
    parts = [*true, *meas, wind, t_s, st_step, refp, refv, xi, a_step, a_in, a_u, a_src,
             *c_cols.values(), c_status, c_fallback, h_step, h_cols]  # fmt: skip
    if any(x is None for x in parts):
        return None
    plan = msgs("plan")
    k1 = max(min(cs.n, ct.n) - 1, 0)
    have = np.zeros(k1 + 1, dtype=bool)
    have[a_step[a_step <= k1]] = True
    missing = np.flatnonzero(~have)
    k = int(missing[0]) if len(missing) else k1
    ia = _first_of_step(a_step, k)
    inputs, u = a_in[ia].reshape(k, 4), a_u[ia].reshape(k, 3)
    source = [a_src[i] for i in ia.tolist()]
    ic = _first_of_step(c_cols["step"], k)
    has_c = ic >= 0
    icc = np.maximum(ic, 0)

    def ctrl(name: str, dtype: type) -> Array:
        col = c_cols[name]
        return np.where(has_c, col[icc] if len(col) else 0, 0).astype(dtype)

    status = [c_status[i] if i >= 0 else "agent lost" for i in ic.tolist()]
    ih = _first_of_step(h_step, k)
    first = next((i for i in ih.tolist() if i >= 0), None)
    cols = int(h_cols[first]) if first is not None else 3
    n_b = ch.repeated("bounds")
    if n_b is None:
        return None
    m = int(n_b[1][first]) // max(cols, 1) if first is not None else 0
    bounds = _ragged(ch, "bounds", ih, m * cols)
    predicted = _ragged(ch, "predicted_m", ih, 3 * m)
    if bounds is None or predicted is None:
        return None
    lost_at = next((j for j, src in enumerate(source) if src == "lost"), None)
    fallback = [
        f"agent lost at step {lost_at}" if src == "lost" else (c_fallback[i] if i >= 0 else "")
        for src, i in zip(source, ic.tolist(), strict=True)
    ]
    winds = _by_step(msgs("wind_samples"), k)
    traffic = _by_step(msgs("traffic"), k)
    report = msgs("report")
    loc = None
    if with_location:
        fixes = msgs("location")[: k + 1]
        loc = np.array([(f.latitude, f.longitude, f.altitude) for f in fixes]).reshape(-1, 3)
    n1 = min(k + 1, cs.n)
    t = t_s[:n1].astype(np.float64)
    return AircraftLog(
        id=aid,
        plan=plan[0] if plan else None,
        t=t,
        step=st_step[:n1].astype(np.int64),
        state=np.column_stack([c[:n1] for c in true]).reshape(-1, 7).astype(np.float64),
        measured=np.column_stack([c[:n1] for c in meas]).reshape(-1, 7).astype(np.float64),
        wind_truth=wind[:n1],
        ref_position=refp[: k + 1],
        ref_velocity=refv[: k + 1],
        xi=xi[: k + 1],
        t_control=t[:k],
        inputs=inputs,
        u=u,
        source=source,
        n_scenarios=ctrl("n_scenarios", np.int64),
        solve_ms=ctrl("solve_ms", np.float64),
        status=status,
        fallback=fallback,
        cuts=ctrl("cuts", np.int64),
        iterations=ctrl("iterations", np.int64),
        bounds=bounds.reshape(k, m, cols),
        predicted=predicted.reshape(k, m, 3),
        wind_samples=_wind_samples(winds),
        tw_crossings=_crossings(msgs("tw_crossing"), k),
        location=loc,
        traffic_known=np.array([tr.known if tr else 0 for tr in traffic], dtype=np.int64),
        traffic=traffic,
        report=_report(report[0]) if report else None,
    )


def _crossings(msgs: list, k: int) -> list[dict]:
    return [
        {
            "index": c.index,
            "t_s": c.t_s,
            "time_error_s": c.time_error_s,
            "lateral_miss_m": c.lateral_miss_m,
            "vertical_miss_m": c.vertical_miss_m,
        }
        for c in msgs
        if c.step < k
    ]


def _aircraft_each(cont: McapContents, run_id: str, aid: str, with_location: bool) -> AircraftLog:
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


# what summaries, the analysis, the plots and the replay read: all but the Foxglove channels,
# the wind samples and the traffic pictures (the channels a live run keeps in memory)
RESULT_CHANNELS = frozenset(S.CHANNELS) - {"location", "pose", "wind_samples", "traffic"}


def read_run(
    path: str | Path, with_location: bool = False, channels: Iterable[str] | None = None
) -> RunLog:
    """The run in ``path`` as typed arrays per aircraft (see AircraftLog). With ``channels``
    (e.g. RESULT_CHANNELS) only those are read: the arrays of the others are empty, as in a
    live run's Recording.log()."""
    if channels is not None and with_location:
        channels = {*channels, "location"}
    return run_log(read_mcap(path, channels), with_location)


__all__ = [
    "RESULT_CHANNELS",
    "AircraftLog",
    "LogError",
    "McapContents",
    "RunLog",
    "read_mcap",
    "read_run",
    "run_log",
]
