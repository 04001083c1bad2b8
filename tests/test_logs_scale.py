"""Reading and analysing logs at fleet scale: the fast MCAP scan, the bulk decoding and the
channel selection give what the plain reading gives; the intent-based search over a whole run
gives what a brute-force search of every pair gives."""

from __future__ import annotations

import dataclasses
import io
import struct
from pathlib import Path

import numpy as np
import pytest
from mcap.exceptions import EndOfFile
from mcap.records import Attachment, Channel, Footer, Message, Metadata, Schema
from mcap.stream_reader import StreamReader

import logs.reader as reader
from agents.detection import intent_based
from agents.units import M_PER_FT, M_PER_NM
from fleet.analysis.analyze import Intent, intent_detections
from fleet.run.session import recording_for, run
from fleet.scenario import load_scenario, resolve_scenario_path
from logs.reader import RESULT_CHANNELS, read_mcap, read_run, run_log
from logs.synthetic import write_synthetic_log

DATA = Path(__file__).parent / "data"


@dataclasses.dataclass
class Recorded:
    path: Path
    memory: reader.RunLog  # Recording.log(): the records kept in memory


def _record(tmp: Path, name: str, steps: int) -> Recorded:
    sc = load_scenario(resolve_scenario_path(name))
    path = tmp / f"{name}.mcap"
    with recording_for(sc, "s1", path=path, chunk_s=4.0, wind_samples=2) as rec:
        run(sc, steps=steps, recording=rec)
    return Recorded(path, rec.log())


@pytest.fixture(scope="module")
def logs_(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Recorded]:
    tmp = tmp_path_factory.mktemp("scale")
    return {"sim2": _record(tmp, "thesis-sim2", 12), "sim1": _record(tmp, "thesis-sim1", 6)}


def _stream_read(path: Path) -> dict:
    """The file's records as the mcap package's StreamReader gives them (the reader's old way)."""
    by_id: dict[int, str] = {}
    schemas: dict[int, str] = {}
    out: dict = {"topics": {}, "messages": {}, "log_ns": {}, "metadata": {}, "attachments": {}}
    out["complete"] = False
    try:
        for rec in StreamReader(io.BytesIO(path.read_bytes()), validate_crcs=True).records:
            if isinstance(rec, Message):
                topic = by_id[rec.channel_id]
                out["messages"][topic].append(rec.data)
                out["log_ns"][topic].append(rec.log_time)
            elif isinstance(rec, Channel):
                by_id[rec.id] = rec.topic
                out["topics"][rec.topic] = schemas.get(rec.schema_id, "")
                out["messages"].setdefault(rec.topic, [])
                out["log_ns"].setdefault(rec.topic, [])
            elif isinstance(rec, Schema):
                schemas[rec.id] = rec.name
            elif isinstance(rec, Metadata):
                out["metadata"][rec.name] = dict(rec.metadata)
            elif isinstance(rec, Attachment):
                out["attachments"][rec.name] = rec.data
            elif isinstance(rec, Footer):
                out["complete"] = True
    except (EndOfFile, EOFError, struct.error):  # cut short
        pass
    return out


def _paths(logs_: dict[str, Recorded], tmp: Path) -> list[Path]:
    syn = write_synthetic_log(tmp / "syn.mcap", 4, 12, horizon=5, wind_samples=2)
    return [DATA / "pre-applied.mcap", logs_["sim2"].path, logs_["sim1"].path, syn]


def test_the_fast_scan_reads_what_the_stream_reader_reads(logs_, tmp_path: Path) -> None:
    for path in _paths(logs_, tmp_path):
        want = _stream_read(path)
        got = read_mcap(path)
        assert got.complete and want["complete"]
        assert got.topics == want["topics"] and got.metadata == want["metadata"]
        assert got.attachments == want["attachments"]
        assert got.messages == want["messages"] and got.log_ns == want["log_ns"]
        assert got.count == sum(len(v) for v in want["messages"].values()) > 0
        assert got.reached_ns == max(max(v, default=0) for v in want["log_ns"].values())
        # a selection keeps those channels' messages, and counts all
        sel = read_mcap(path, {"state", "plan"})
        assert sel.count == got.count and sel.topics == got.topics
        assert set(sel.messages) == {t for t in got.topics if t.rsplit("/", 1)[-1] in
                                     ("state", "plan")}  # fmt: skip
        assert all(sel.messages[t] == got.messages[t] for t in sel.messages)


def test_a_cut_log_scans_as_the_stream_reader_reads_it(logs_, tmp_path: Path) -> None:
    data = logs_["sim2"].path.read_bytes()
    path = tmp_path / "cut.mcap"
    read = 0
    for cut in range(len(data) // 5, len(data) - 10, len(data) // 23):
        path.write_bytes(data[:cut])
        want = _stream_read(path)
        if not any(want["messages"].values()):
            with pytest.raises(reader.LogError, match="no complete data chunk"):
                read_mcap(path)
            continue
        got = read_mcap(path)
        read += 1
        assert not got.complete and "cut short" in got.problem
        assert got.messages == want["messages"] and got.log_ns == want["log_ns"]
    assert read >= 3


def _assert_same(a: reader.AircraftLog, b: reader.AircraftLog, skip: tuple[str, ...] = ()) -> int:
    n = 0
    for f in dataclasses.fields(a):
        if f.name in skip:
            continue
        x, y = getattr(a, f.name), getattr(b, f.name)
        if isinstance(y, np.ndarray):
            assert x.shape == y.shape and x.dtype == y.dtype, f.name
            np.testing.assert_array_equal(x, y, err_msg=f.name)
            n += x.size
        else:
            assert x == y, f.name
    return n


def test_bulk_decoding_equals_decoding_message_by_message(logs_, tmp_path, monkeypatch) -> None:
    for path in _paths(logs_, tmp_path):
        cont = read_mcap(path)
        fast = run_log(cont, with_location=True)
        bulk = [reader._aircraft_bulk(cont, fast.run_id, aid, True) for aid in fast.aircraft]
        # the bulk path decodes every log that has the applied record
        assert all(b is not None for b in bulk) == (path.name != "pre-applied.mcap")
        with monkeypatch.context() as m:
            m.setattr(reader, "_aircraft_bulk", lambda *a: None)
            slow = run_log(cont, with_location=True)
        assert list(fast.aircraft) == list(slow.aircraft)
        for aid in slow.aircraft:
            assert _assert_same(fast.aircraft[aid], slow.aircraft[aid], skip=("traffic",)) > 0
            assert len(fast.aircraft[aid].traffic) == len(slow.aircraft[aid].traffic)


def test_the_commands_channels_read_as_the_in_memory_log(logs_) -> None:
    for r in logs_.values():
        sel = read_run(r.path, channels=RESULT_CHANNELS)
        full = read_run(r.path)
        assert sel.contents.count == full.contents.count
        assert list(sel.aircraft) == list(r.memory.aircraft) == list(full.aircraft)
        assert sel.events == r.memory.events == full.events
        for aid, mem in r.memory.aircraft.items():
            _assert_same(sel.aircraft[aid], mem, skip=("traffic",))
            # the full reading differs only by the channels left out
            _assert_same(sel.aircraft[aid], full.aircraft[aid],
                         skip=("traffic", "traffic_known", "wind_samples"))  # fmt: skip
            assert full.aircraft[aid].wind_samples.shape[1] == 2
            assert sel.aircraft[aid].wind_samples.shape[1] == 0


def _brute_force(trajs: np.ndarray, tau: np.ndarray, h: float, v: float) -> dict:
    """Every pair, every offset: {(i, j): (t_cpa, d_cpa, t_in, t_out)} of the pairs in LoS."""
    out = {}
    n = trajs.shape[0]
    for i in range(n):
        for j in range(i + 1, n):
            d = trajs[j] - trajs[i]
            dh = np.hypot(d[:, 0], d[:, 1])
            los = np.flatnonzero((dh < h) & (np.abs(d[:, 2]) < v))
            if len(los):
                q = int(np.argmin(dh))
                out[(i, j)] = (tau[q], dh[q], tau[los[0]], tau[los[-1]])
    return out


def test_intent_based_over_a_run_equals_a_brute_force_search(tmp_path: Path) -> None:
    # 14 aircraft crossing a 60 km box (pairs meet), a horizon of 6 steps of 2 s
    path = write_synthetic_log(tmp_path / "x.mcap", 14, 40, horizon=6, wind_samples=0,
                               box_m=60e3, seed=3)  # fmt: skip
    log = read_run(path, channels=RESULT_CHANNELS)
    acs = list(log.aircraft.values())
    acs[2].predicted[5:9] = np.nan  # an agent that sent no horizon for a few steps
    acs[5].predicted[:, 3:] = np.nan  # and one whose horizons are unusable throughout
    t = acs[0].t
    pos = np.stack([a.state[:, 0:3] for a in acs], axis=1)
    h, v, look = 5 * M_PER_NM, 1000 * M_PER_FT, 60.0
    tau = 2.0 * np.arange(31)
    intents = [Intent(a) for a in acs]
    fast = intent_detections(intents, t, tau, pos, h, v, look)
    assert len(fast) == len(t)
    hits = 0
    for k, det in enumerate(fast):
        trajs = np.stack([it.at(k, tau) for it in intents])
        want = _brute_force(trajs, tau, h, v)
        got = {
            (int(i), int(j)): (det.t_cpa[q], det.d_cpa[q], det.t_in[q], det.t_out[q])
            for q, (i, j) in enumerate(det.pairs)
        }
        assert got.keys() == want.keys(), k
        for key, w in want.items():
            np.testing.assert_allclose(got[key], w, rtol=0, atol=1e-6)
        same = intent_based(trajs, tau, h, v, look)  # the per-step search agrees too
        assert np.array_equal(same.pairs, det.pairs)
        hits += len(want)
    assert hits > 20  # the case has conflicts to find


def _reference_conflict_events(t, detections, method):  # noqa: ANN001, ANN202
    """The runs of detections, sample by sample (how conflict_events found them before)."""
    from fleet.analysis.separation import ConflictEvent

    open_ev: dict = {}
    out = []
    for k, det in enumerate(detections):
        now = {(int(a), int(b)): q for q, (a, b) in enumerate(det.pairs)}
        for key in list(open_ev):
            if key not in now:
                out.append(open_ev.pop(key))
        for key, q in now.items():
            ev = open_ev.get(key)
            if ev is None:
                open_ev[key] = ConflictEvent(
                    *key, method, float(t[k]), last_detected_s=float(t[k]),
                    t_cpa_s=float(det.t_cpa[q]), d_cpa_m=float(det.d_cpa[q]),
                    t_in_s=float(det.t_in[q]), t_out_s=float(det.t_out[q]),
                )  # fmt: skip
            else:
                ev.last_detected_s = float(t[k])
    out += open_ev.values()
    return sorted(out, key=lambda e: (e.first_detected_s, e.i, e.j))


def test_state_based_candidates_and_conflict_runs_equal_a_dense_search(
    tmp_path: Path, monkeypatch
) -> None:
    import agents.detection as det
    from fleet.analysis.analyze import ground_velocity
    from fleet.analysis.separation import conflict_events

    path = write_synthetic_log(tmp_path / "x.mcap", 30, 60, horizon=4, wind_samples=0,
                               box_m=120e3, seed=5)  # fmt: skip
    log = read_run(path, channels=RESULT_CHANNELS)
    acs = list(log.aircraft.values())
    t = acs[0].t
    pos = np.stack([a.state[:, 0:3] for a in acs], axis=1)
    vel = np.stack([ground_velocity(a) for a in acs], axis=1)
    h, v, look = 5 * M_PER_NM, 1000 * M_PER_FT, 300.0
    fast = [det.state_based(pos[k], vel[k], h, v, look) for k in range(len(t))]
    every = np.column_stack(np.triu_indices(len(acs), 1)).astype(np.intp)
    with monkeypatch.context() as m:  # every pair a candidate
        m.setattr(det, "_pairs_swept", lambda *a: every)
        dense = [det.state_based(pos[k], vel[k], h, v, look) for k in range(len(t))]
    hits = 0
    for a, b in zip(fast, dense, strict=True):
        assert np.array_equal(a.pairs, b.pairs)
        for f in ("t_cpa", "d_cpa", "t_in", "t_out"):
            np.testing.assert_array_equal(getattr(a, f), getattr(b, f))
        hits += len(a.pairs)
    assert hits > 50
    los = det.los_events(t, pos, h, v)
    got = conflict_events(t, fast, los, "state", look)
    want = _reference_conflict_events(t, fast, "state")

    def runs(evs: list) -> list:  # the runs' fields (the reference matches no LoS)
        return [(e.i, e.j, e.first_detected_s, e.last_detected_s, e.t_cpa_s, e.d_cpa_m,
                 e.t_in_s, e.t_out_s) for e in evs]  # fmt: skip

    assert runs(got) == runs(want)
    assert len(got) > 10 and any(e.los_start_s is not None for e in got)
