"""Telemetry: the MCAP recorder and reader, the summary from the log, cut-short and bad files,
the Rerun replay and Rerun's own MCAP importer, the plots."""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import KW_ONLY
from pathlib import Path

import numpy as np
import pytest

from comms.bus import InProcessBus
from fleet.analysis.summary import summary, summary_from_log
from fleet.run.session import recording_for, run
from fleet.scenario import load_scenario, resolve_scenario_path
from logs.reader import LogError, read_mcap, read_run
from logs.recorder import McapRecorder
from tests.conftest import SCENARIO

RERUN = Path(sys.executable).with_name("rerun")


def fleet(*args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "fleet", *args], capture_output=True, text=True, timeout=timeout
    )


@dataclasses.dataclass
class Recorded:
    scenario: object
    records: list
    path: Path
    captured: list[tuple[str, bytes]]
    _: KW_ONLY
    bus: InProcessBus
    recorder: McapRecorder


def record(tmp: Path, name: str, steps: int, run_id: str = "t1", **kw: object) -> Recorded:
    sc = load_scenario(resolve_scenario_path(name))
    bus = InProcessBus()
    captured: list[tuple[str, bytes]] = []
    bus.subscribe(
        f"twfleet/{run_id}/**",
        lambda k, p: None if f"{run_id}/mav/" in k else captured.append((k, p)),
    )
    path = tmp / f"{name}.mcap"
    with recording_for(sc, run_id, bus=bus, path=path, chunk_s=4.0, wind_samples=3) as rec:
        recs = run(sc, steps=steps, recording=rec, **kw)
    return Recorded(sc, recs, path, captured, bus=bus, recorder=rec.recorder)


@pytest.fixture(scope="module")
def sim2(tmp_path_factory: pytest.TempPathFactory) -> Recorded:
    return record(tmp_path_factory.mktemp("sim2"), "thesis-sim2", 30)


@pytest.fixture(scope="module")
def sim1(tmp_path_factory: pytest.TempPathFactory) -> Recorded:
    return record(tmp_path_factory.mktemp("sim1"), "thesis-sim1", 8)


def _eq(a: np.ndarray, b: np.ndarray) -> bool:
    return a.shape == b.shape and np.array_equal(a, b, equal_nan=True)


@pytest.mark.parametrize("which", ["sim2", "sim1"])
def test_our_reader_returns_every_field_bit_identical(which: str, request) -> None:
    r: Recorded = request.getfixturevalue(which)
    (rec,) = r.records
    log = read_run(r.path)
    assert log.contents.complete and not log.truncated
    a = log.aircraft[r.scenario.aircraft[0].id]
    assert _eq(a.t, rec.t) and _eq(a.state, rec.states) and _eq(a.inputs, rec.inputs)
    assert _eq(a.u, rec.u) and _eq(a.xi, rec.xi) and _eq(a.solve_ms, rec.solve_ms)
    assert _eq(a.bounds[:, 0, :], rec.bounds)
    assert _eq(a.measured, rec.states)  # no measurement noise in the thesis scenarios
    assert a.tw_crossings == rec.tw
    assert a.bounds.shape[1] == r.scenario.aircraft[0].controller.horizon
    assert a.predicted.shape == (len(rec.inputs), a.bounds.shape[1], 3)
    assert a.wind_samples.shape[1:] == (3, a.bounds.shape[1], 3)
    # the truth wind at the aircraft is the world's field there: 10-120 km/h at these levels
    assert np.all(
        (np.linalg.norm(a.wind_truth, axis=1) > 2) & (np.linalg.norm(a.wind_truth, axis=1) < 40)
    )
    # the predicted horizon starts one step ahead of the state, at ~V Ts
    step = np.linalg.norm(a.predicted[:, 0] - a.state[:-1, 0:3], axis=1)
    v_ts = a.state[:-1, 3] * r.scenario.aircraft[0].controller.ts_s
    assert np.all(np.abs(step / v_ts - 1) < 0.15)


def test_plain_mcap_reader_with_protobuf_decoder_reads_the_same(sim2: Recorded) -> None:
    """No project code: mcap's reader and mcap-protobuf's decoder, schemas from the file."""
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory

    with open(sim2.path, "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        got = [
            (ch.topic, msg.data, dec)
            for _, ch, msg, dec in reader.iter_decoded_messages(log_time_order=False)
        ]
        stats = reader.get_summary().statistics
    assert [(t, d) for t, d, _ in got] == sim2.captured  # same bytes, same order
    for _, data, dec in got:
        assert dec.SerializeToString() == data  # decoded field by field from the embedded schema
    (rec,) = sim2.records
    states = [dec for t, _, dec in got if t.endswith("/state")]
    x = np.array([s.true_state.x_m for s in states])
    tas = np.array([s.true_state.tas_ms for s in states])
    assert np.array_equal(x, rec.states[:, 0]) and np.array_equal(tas, rec.states[:, 3])
    ctrl = [dec for t, _, dec in got if t.endswith("/control")]
    assert np.array_equal([c.thrust_n for c in ctrl], rec.inputs[:, 0])
    assert np.array_equal([list(c.u) for c in ctrl], rec.u)
    fixes = [dec for t, _, dec in got if t.endswith("/location")]
    assert fixes[0].DESCRIPTOR.full_name == "foxglove.LocationFix"
    # the scenario origin is Milan; the aircraft starts 60 km west and south of it, at 6 km
    assert 44.9 < fixes[0].latitude < 45.0 and 8.4 < fixes[0].longitude < 8.5
    assert fixes[0].altitude == 6000.0  # flat earth: origin altitude (0) + z
    assert stats.message_count == len(sim2.captured)


def test_nothing_lost_and_metadata_recorded(sim2: Recorded) -> None:
    telemetry = sim2.bus.published - sim2.recorder.ignored  # MAVLink frames are not recorded
    assert sim2.recorder.recorded == telemetry == len(sim2.captured)
    # MAVLink payloads: the command (agent -> world) at 0..K-1, telemetry (for ground
    # stations) at 0..K, the plan announcement and the end; the traffic and state of each
    # step (world -> agent) are handed over in process, not published (InProcessHost)
    assert sim2.recorder.ignored == 30 + 31 + 2
    assert sim2.recorder.unknown == 0 and sim2.bus.errors == 0
    cont = read_mcap(sim2.path)
    assert cont.count == telemetry
    meta = cont.metadata["run"]
    assert meta["run_id"] == "t1" and meta["seed"] == "7" and meta["scenario"] == "thesis-sim2"
    assert meta["git_revision"] and meta["version.piqp"] and meta["version.mcap"]
    assert cont.attachments["scenario.toml"].decode() == sim2.scenario.text
    # every channel, with its schema (events only when something happens: nothing here)
    per = {
        "plan": "twfleet.Plan",
        "state": "twfleet.AircraftState",
        "tracking": "twfleet.Tracking",
        "horizon": "twfleet.Horizon",
        "control": "twfleet.Control",
        "applied": "twfleet.Applied",
        "traffic": "twfleet.Traffic",
        "report": "twfleet.AgentReport",
        "wind_samples": "twfleet.WindSamples",
        "tw_crossing": "twfleet.TWCrossing",
        "location": "foxglove.LocationFix",
        "pose": "foxglove.PoseInFrame",
    }
    want = {f"twfleet/t1/aircraft/AC1/{c}": s for c, s in per.items()}
    assert cont.topics == {
        **want,
        "twfleet/t1/clock": "twfleet.Clock",
        "twfleet/t1/report": "twfleet.AgentReport",
    }


def test_summary_from_the_log_equals_the_live_summary(sim2: Recorded, sim1: Recorded) -> None:
    for r in (sim2, sim1):
        assert summary_from_log(read_run(r.path)) == summary(r.scenario, r.records)


def test_recording_does_not_change_the_run(sim2: Recorded) -> None:
    (plain,) = run(sim2.scenario, steps=30)
    (rec,) = sim2.records
    assert np.array_equal(plain.states, rec.states) and np.array_equal(plain.u, rec.u)


def test_fallbacks_reach_the_events_channel(tmp_path: Path, monkeypatch) -> None:
    from agents import statespace_mpc as mpc_mod

    real = mpc_mod.StateSpaceComponentwiseMPC.solve
    calls = {"n": 0}

    def failing(self, *a, **k):  # noqa: ANN001, ANN002, ANN003
        calls["n"] += 1
        res = real(self, *a, **k)
        if calls["n"] in (5, 6):  # steps 4 and 5
            return dataclasses.replace(res, status="piqp: Status.PIQP_PRIMAL_INFEASIBLE")
        return res

    monkeypatch.setattr(mpc_mod.StateSpaceComponentwiseMPC, "solve", failing)
    r = record(tmp_path, "thesis-sim2", 10, run_id="fb")
    log = read_run(r.path)
    assert [(e["step"], e["kind"], e["aircraft_id"]) for e in log.events] == [
        (4, "infeasible", "AC1"),
        (5, "infeasible", "AC1"),
    ]
    assert "PRIMAL_INFEASIBLE" in log.events[0]["reason"]
    assert log.aircraft["AC1"].fallback[4].startswith("mpc piqp")
    assert summary_from_log(log)["aircraft"][0]["fallbacks"] == 2


# ---------------------------------------------------------------------------------------------
# the command line: fleet run / summary / replay / plot, a killed run, bad files


@pytest.fixture(scope="module")
def cli_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("cli")
    r = fleet("run", "thesis-sim2", "--out", str(out), "--steps", "12", "--seed", "3")
    assert r.returncode == 0, r.stderr
    assert r.stderr == ""  # no progress bar when stderr is not a terminal
    assert (out / "run.mcap").stat().st_size > 10_000
    return out


def test_fleet_summary_prints_the_same_json(cli_run: Path) -> None:
    r = fleet("summary", str(cli_run / "run.mcap"))
    assert r.returncode == 0 and r.stderr == ""
    assert json.loads(r.stdout) == json.loads((cli_run / "summary.json").read_text())


def test_fleet_replay_rrd_holds_the_mcap_positions(cli_run: Path, tmp_path: Path) -> None:
    from rerun.chunk import RrdReader

    rrd = tmp_path / "x.rrd"
    r = fleet("replay", str(cli_run / "run.mcap"), "--rrd", str(rrd))
    assert r.returncode == 0, r.stderr
    a = read_run(cli_run / "run.mcap").aircraft["AC1"]
    store = RrdReader(rrd).stream().collect()
    table = store.reader(index="step", contents="/world/aircraft/AC1").to_arrow_table()
    steps = table.column("step").to_pylist()
    pos = table.column("/world/aircraft/AC1:Points3D:positions").to_pylist()
    for k in (0, 5, 12):
        got = np.array(pos[steps.index(k)][0])
        assert np.array_equal(got, a.state[k, 0:3].astype(np.float32))  # Rerun stores float32
    series = store.reader(index="step", contents="/plots/AC1/tas").to_arrow_table()
    assert series.num_rows == 13


def test_rerun_builtin_importer_shows_locationfix_as_geopoints(
    cli_run: Path, tmp_path: Path
) -> None:
    from rerun.chunk import RrdReader

    env = dict(os.environ, XDG_CONFIG_HOME=str(tmp_path / "c"), XDG_DATA_HOME=str(tmp_path / "d"))
    out = tmp_path / "imported.rrd"
    r = subprocess.run(
        [str(RERUN), "mcap", "convert", str(cli_run / "run.mcap"), "-o", str(out)],
        capture_output=True,
        text=True,
        timeout=120,
        env=env,
    )
    assert r.returncode == 0, r.stderr
    entity = "/twfleet/thesis-sim2-3/aircraft/AC1/location"
    store = RrdReader(out).stream().collect()
    table = store.reader(index="message_log_time", contents=entity).to_arrow_table()
    pts = table.column(f"{entity}:GeoPoints:positions").to_pylist()
    log = read_run(cli_run / "run.mcap", with_location=True)
    loc = log.aircraft["AC1"].location
    assert len(pts) == len(loc) == 13
    got = np.array([p[0] for p in pts])  # (lat, lon) in degrees
    assert np.allclose(got, loc[:, 0:2], rtol=0, atol=1e-9)


def test_fleet_plot_writes_the_thesis_figures(cli_run: Path, tmp_path: Path) -> None:
    r = fleet("plot", str(cli_run / "run.mcap"), "--out", str(tmp_path))
    assert r.returncode == 0, r.stderr
    for name in ("trajectory", "states", "inputs", "error", "wind"):
        png = tmp_path / f"AC1-{name}.png"
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 20_000


def _mcap_bytes(cli_run: Path) -> bytes:
    return (cli_run / "run.mcap").read_bytes()


@pytest.mark.parametrize(
    ("content", "reason"),
    [
        (b"this is not an MCAP file\n", "not an MCAP file"),
        (b"", "not an MCAP file"),
        ("header", "no complete data chunk"),
    ],
    ids=["text", "empty", "header-only"],
)
def test_bad_files_exit_2_with_a_clear_error(cli_run: Path, tmp_path: Path, content, reason):
    path = tmp_path / "bad.mcap"
    data = _mcap_bytes(cli_run)
    path.write_bytes(data[:400] if content == "header" else content)
    for args in (
        ("summary", str(path)),
        ("replay", str(path), "--rrd", str(tmp_path / "x.rrd")),
        ("plot", str(path), "--out", str(tmp_path / "png")),
        ("analyze", str(path)),
    ):
        r = fleet(*args)
        assert r.returncode == 2, (args, r.stderr)
        assert str(path) in r.stderr and reason in r.stderr
        assert "Traceback" not in r.stderr


def test_a_corrupted_file_exits_2_naming_the_damage(cli_run: Path, tmp_path: Path) -> None:
    cont = read_mcap(cli_run / "run.mcap")
    from mcap.reader import make_reader

    with open(cli_run / "run.mcap", "rb") as fh:
        chunks = make_reader(fh).get_summary().chunk_indexes
    assert len(chunks) >= 3  # a chunk at least every 5 s of sim time (Ts = 2 s, 12 steps)
    last = chunks[-1]
    data = bytearray(_mcap_bytes(cli_run))
    at = last.chunk_start_offset + last.chunk_length // 2
    data[at : at + 64] = bytes(64)  # zero a run of bytes inside the last chunk
    path = tmp_path / "corrupt.mcap"
    path.write_bytes(bytes(data))
    with pytest.raises(LogError, match="corrupted after"):
        read_mcap(path)
    assert cont.count > 0
    for args in (
        ("summary", str(path)),
        ("analyze", str(path)),
        ("plot", str(path), "--out", str(tmp_path / "png")),
    ):
        r = fleet(*args)
        assert r.returncode == 2 and "corrupted after" in r.stderr and str(path) in r.stderr


def test_a_run_killed_midway_leaves_a_readable_log(tmp_path: Path) -> None:
    out = tmp_path / "killed"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "fleet",
            "run",
            "thesis-sim2",
            "--out",
            str(out),
            "--steps",
            "900",
            "--chunk-s",
            "4",
            "-q",
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    path = out / "run.mcap"
    deadline = time.monotonic() + 240
    try:
        while time.monotonic() < deadline:  # until a few chunks are on disk
            if path.exists() and path.stat().st_size > 150_000:
                break
            time.sleep(0.2)
        else:
            pytest.fail("the run wrote no chunk in 240 s")
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    with pytest.raises(LogError):
        read_mcap(tmp_path / "nonexistent.mcap")
    log = read_run(path)
    assert log.truncated and log.contents.reached_s > 8
    a = log.aircraft["AC1"]
    k = len(a.inputs)
    assert k >= 4 and len(a.t) == k + 1
    for args in (
        ("summary", str(path)),
        ("replay", str(path), "--rrd", str(tmp_path / "k.rrd")),
        ("plot", str(path), "--out", str(tmp_path / "png")),
        ("analyze", str(path)),
    ):
        r = fleet(*args)
        assert r.returncode == 0, (args, r.stderr)
        assert "incomplete" in r.stderr and f"reaches t = {log.contents.reached_s:g} s" in r.stderr
    doc = json.loads(fleet("summary", str(path)).stdout)
    assert doc["aircraft"][0]["steps"] == k


def test_rerun_cli_is_installed() -> None:
    assert RERUN.exists() or shutil.which("rerun")


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_fleet_replay_serves_a_web_viewer_until_interrupted(cli_run: Path) -> None:
    import urllib.request

    web, grpc = _free_port(), _free_port()
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "fleet",
            "replay",
            str(cli_run / "run.mcap"),
            "--serve-web",
            "--web-port",
            str(web),
            "--grpc-port",
            str(grpc),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        lines = [proc.stdout.readline(), proc.stdout.readline()]
        assert f"127.0.0.1:{grpc}" in lines[1], lines
        with urllib.request.urlopen(f"http://127.0.0.1:{web}/", timeout=60) as resp:
            assert resp.status == 200
    finally:
        proc.send_signal(signal.SIGINT)
        rc = proc.wait(timeout=120)  # the viewer's shutdown, slow on a loaded machine
    assert rc == 0, proc.stderr.read()


def test_progress_bar_only_on_a_terminal_and_not_with_quiet(monkeypatch) -> None:
    import io

    from fleet import cli

    class Tty(io.StringIO):
        def isatty(self) -> bool:
            return True

    monkeypatch.setattr(sys, "stderr", Tty())
    assert not cli.progress(10, quiet=False, what="x").disable
    assert cli.progress(10, quiet=True, what="x").disable
    monkeypatch.setattr(sys, "stderr", io.StringIO())
    assert cli.progress(10, quiet=False, what="x").disable


AIRCRAFT = """
[[aircraft]]
id = "%s"
model = "complex"
params = "thesis-sim2"
speed_kmh = 850
initial = { x_km = %g, y_km = -60, z_km = 6, vx_kmh = 600, vy_kmh = 600, vz_kmh = 0 }
tws = [
    { x_km = %g, y_km = -60, z_km = 6, t_s = 0 },
    { x_km = %g, y_km = -30, z_km = 5, t_s = 160 },
    { x_km = %g, y_km = -30, z_km = 4, t_s = 350 },
]
[aircraft.controller]
Ts_s = 2
horizon = 20
program = "componentwise"
"""


def test_two_aircraft_fly_in_lockstep_and_are_recorded_apart(tmp_path: Path) -> None:
    from fleet.scenario import parse_scenario

    body = "".join(AIRCRAFT % (i, x, x, x + 20, x + 60) for i, x in (("AC1", -60), ("B-2", -20)))
    sc = parse_scenario(SCENARIO % ("two-aircraft", "", body), "two.toml")
    bus = InProcessBus()
    with recording_for(sc, "two", bus=bus, path=tmp_path / "two.mcap") as recording:
        recs = run(sc, steps=6, recording=recording)
    rec = recording.recorder
    log = read_run(tmp_path / "two.mcap")
    assert list(log.aircraft) == ["AC1", "B-2"] and rec.recorded == bus.published - rec.ignored
    # each agent's traffic picture holds the other aircraft, 40 km east or west of it
    for aid, other, east in (("AC1", "B2", 40e3), ("B-2", "AC1", -40e3)):
        tr = log.aircraft[aid].traffic
        assert len(tr) == 6 and all(t.known == 1 for t in tr)
        e = tr[3].nearest[0]
        assert e.aircraft_id == other and abs(e.east_m - east) < 2e3 and abs(e.up_m) < 50
    for r in recs:
        assert np.array_equal(log.aircraft[r.aircraft_id].state, r.states)
    # 40 km apart, both on their own reference (start on TW 1)
    d = recs[1].states[:, 0] - recs[0].states[:, 0]
    assert np.allclose(d[0], 40e3) and np.all(np.abs(d - 40e3) < 2e3)
    doc = summary_from_log(log)
    assert doc == summary(sc, recs) and [a["id"] for a in doc["aircraft"]] == ["AC1", "B-2"]


def test_aircraft_with_different_ts_cannot_share_a_lockstep_run() -> None:
    from fleet.run.session import RunError
    from fleet.scenario import parse_scenario

    body = AIRCRAFT % ("AC1", -60, -60, -40, 0) + (AIRCRAFT % ("AC2", -20, -20, 0, 40)).replace(
        "Ts_s = 2", "Ts_s = 5"
    )
    sc = parse_scenario(SCENARIO % ("two-aircraft", "", body), "two.toml")
    with pytest.raises(RunError, match=r"two.toml: aircraft\[1\].controller.Ts_s"):
        run(sc, steps=2)


def test_synthetic_fleet_log_reads_back(tmp_path: Path) -> None:
    from logs.synthetic import write_synthetic_log

    log = read_run(write_synthetic_log(tmp_path / "syn.mcap", 3, 10, horizon=5, wind_samples=2))
    assert list(log.aircraft) == ["AC1", "AC2", "AC3"]
    a = log.aircraft["AC2"]
    assert a.state.shape == (11, 7) and a.inputs.shape == (10, 4)
    assert a.bounds.shape == (10, 5, 3) and a.predicted.shape == (10, 5, 3)
    assert a.wind_samples.shape == (10, 2, 5, 3)
    # straight, level, at constant speed along the reference, errors of a few metres
    assert np.all(np.linalg.norm(a.xi, axis=1) < 60) and np.ptp(a.state[:, 3]) == 0


def test_a_log_cut_anywhere_reads_or_says_so_but_is_never_called_corrupted(
    cli_run: Path, tmp_path: Path
) -> None:
    data = _mcap_bytes(cli_run)
    path = tmp_path / "cut.mcap"
    read, empty = 0, 0
    for cut in range(8, len(data), 1499):
        path.write_bytes(data[:cut])
        try:
            cont = read_mcap(path)
        except LogError as exc:
            assert "no complete data chunk" in str(exc), (cut, str(exc))
            empty += 1
            continue
        assert not cont.complete and cont.count > 0
        read += 1
    assert read > 10 and empty > 0


def test_a_log_from_before_the_applied_channel_reads_as_its_code_recorded_it() -> None:
    """tests/data/pre-applied.mcap (commit 4f09b67, no ``applied`` channel; AC2's agent lost
    at step 5, after which the world published its own controls): the reader takes the
    controls as the record, with the same values the old code's RunRecords held."""
    data = Path(__file__).parent / "data"
    log = read_run(data / "pre-applied.mcap")
    want = json.loads((data / "pre-applied.json").read_text())
    assert list(log.aircraft) == ["AC1", "AC2"]
    for aid, w in want.items():
        a = log.aircraft[aid]
        np.testing.assert_array_equal(a.u, w["u"])
        np.testing.assert_array_equal(a.inputs, w["inputs"])
        np.testing.assert_array_equal(a.state, w["states"])
    a2 = log.aircraft["AC2"]
    assert a2.source == ["agent"] * 5 + ["lost"] * 5 and np.all(a2.u[5:] == 0)
    assert log.aircraft["AC1"].source == ["agent"] * 10
    doc = summary_from_log(log)
    assert [a["steps"] for a in doc["aircraft"]] == [10, 10]
    assert doc["aircraft"][1]["agent_lost_at_s"] is not None


class _LateBus(InProcessBus):
    """A bus delivering on its own thread, as Zenoh does: what is published is delivered only
    after the publisher has finished (``go``)."""

    def __init__(self) -> None:
        super().__init__()
        import queue
        import threading

        self.go = threading.Event()
        self._q: queue.SimpleQueue = queue.SimpleQueue()
        threading.Thread(target=self._deliver, daemon=True).start()

    def publish(self, key: str, payload: bytes) -> None:
        self._q.put((key, bytes(payload)))

    def _deliver(self) -> None:
        self.go.wait()
        while True:
            InProcessBus.publish(self, *self._q.get())


def test_a_recording_waits_for_the_messages_still_on_their_way(tmp_path: Path) -> None:
    from logs.recording import Recording

    bus = _LateBus()
    path = tmp_path / "late.mcap"
    with Recording(
        "late", ["AC1"], (45.0, 9.0, 0.0), {}, scenario_text="", bus=bus, path=path
    ) as rec:
        for k in range(50):
            rec.publisher.clock(float(k), k)
        bus.go.set()  # delivery starts as the run ends: the exit must wait for all 50
    assert rec.recorder.recorded == 50
    assert len(read_mcap(path).messages["twfleet/late/clock"]) == 50


def test_pose_quaternions_are_scipys_intrinsic_zyx_rotations() -> None:
    """The PoseInFrame orientation is the intrinsic Z-Y-X rotation (yaw, -gamma, roll) that
    scipy's Rotation.from_euler gives, quaternion for quaternion (x, y, z, w), sign included,
    over every quadrant of each angle; and a unit quaternion that turns the body x axis onto
    the heading and flight-path angle."""
    from scipy.spatial.transform import Rotation

    from logs.publisher import zyx_quaternions

    rng = np.random.default_rng(3)
    a = rng.uniform(-7.0, 7.0, (2000, 3))
    q = zyx_quaternions(a[:, 0], a[:, 1], a[:, 2])
    np.testing.assert_allclose(q, Rotation.from_euler("ZYX", a).as_quat(), rtol=0, atol=1e-15)
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-15)
    psi, gamma = 0.7, 0.1
    nose = Rotation.from_quat(zyx_quaternions(np.array([psi]), np.array([-gamma]), np.zeros(1)))
    np.testing.assert_allclose(
        nose.apply([1.0, 0.0, 0.0])[0],
        [np.cos(gamma) * np.cos(psi), np.cos(gamma) * np.sin(psi), np.sin(gamma)],
        atol=1e-15,
    )
