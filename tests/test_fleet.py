"""The fleet: the traffic generator, the MAVLink codec, in-process and multi-process lockstep
runs that agree, a killed agent, bad frames, the UDP bridge, run isolation on one Zenoh
network."""

from __future__ import annotations

import dataclasses
import json
import os
import signal
import subprocess
import sys
import threading
import tomllib
from pathlib import Path

import numpy as np
import pymap3d
import pytest

from comms.bus import InProcessBus
from comms.geodetic import true_azimuth_deg
from comms.mavlink.codec import (
    ADSB_FLAGS,
    FrameCache,
    MavDecoder,
    MavEncoder,
    aircraft_frames,
    callsign,
    icao_address,
    system_ids,
)
from comms.mavlink.dialect import mavlink as M
from fleet.analysis.summary import summary
from fleet.run.session import recording_for, run
from fleet.scenario import load_scenario
from fleet.scenario.traffic import GeneratorError, TrafficSpec, generate
from tests.conftest import line_scenario

ORIGIN = (45.46, 9.19, 0.0)


def fleet(*args: str, timeout: float = 600) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "fleet", *args], capture_output=True, text=True, timeout=timeout
    )


@pytest.fixture(scope="module")
def four(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("four") / "four.toml"
    r = fleet("scenario", "new", "--aircraft", "4", "--seed", "1", "--out", str(path))
    assert r.returncode == 0, r.stderr
    return path


def _no_timing(doc: dict) -> dict:
    for a in doc["aircraft"]:
        a.pop("solve_ms", None)
    return doc


# ---------------------------------------------------------------------------------------------
# the generator


def test_generated_traffic_has_designed_crossings_and_merges(four: Path) -> None:
    doc = tomllib.loads(four.read_text())
    sc = load_scenario(four)  # only keys the loader accepts
    assert len(sc.aircraft) == 4 and sc.duration_s == 900.0
    half = 150.0
    for a in doc["aircraft"]:
        assert 4 <= len(a["tws"]) <= 8 and a["tws"][0]["t_s"] == 0.0
        assert a["tws"][-1]["t_s"] == pytest.approx(900.0, abs=0.1)
        assert all(abs(t["x_km"]) <= half and abs(t["y_km"]) <= half for t in a["tws"])
        assert all(6.0 <= t["z_km"] <= 10.0 for t in a["tws"])
    # AC1, AC2 cross: a common TW, same position, altitude and time
    tw1 = {(t["x_km"], t["y_km"], t["z_km"], t["t_s"]) for t in doc["aircraft"][0]["tws"]}
    tw2 = {(t["x_km"], t["y_km"], t["z_km"], t["t_s"]) for t in doc["aircraft"][1]["tws"]}
    assert len(tw1 & tw2) == 1
    # AC3, AC4 merge: the same point, 60 s apart
    p3 = {(t["x_km"], t["y_km"]): t["t_s"] for t in doc["aircraft"][2]["tws"]}
    p4 = {(t["x_km"], t["y_km"]): t["t_s"] for t in doc["aircraft"][3]["tws"]}
    common = set(p3) & set(p4)
    assert common and all(abs(p4[c] - p3[c] - 60.0) < 0.2 for c in common)


def test_generator_is_deterministic_and_refuses_what_it_cannot_build() -> None:
    assert generate(TrafficSpec(3, 5, crossings=1, merges=0)) == generate(
        TrafficSpec(3, 5, crossings=1, merges=0)
    )
    with pytest.raises(GeneratorError, match="need 4 aircraft, got 3"):
        generate(TrafficSpec(3, 5, crossings=1, merges=1))
    with pytest.raises(GeneratorError, match="--box-km"):
        generate(TrafficSpec(2, 5, box_km=50, crossings=0, merges=0))


def test_scenario_new_bad_input_exits_2(tmp_path: Path) -> None:
    r = fleet(
        "scenario",
        "new",
        "--aircraft",
        "2",
        "--seed",
        "1",
        "--out",
        str(tmp_path / "x.toml"),
        "--crossings",
        "2",
    )
    assert r.returncode == 2 and "need 4 aircraft, got 2" in r.stderr


# ---------------------------------------------------------------------------------------------
# the codec


def test_adsb_vehicle_fields_and_conventions() -> None:
    enc = MavEncoder(*system_ids(0))
    s = np.array([-60e3, 40e3, 6000.0, 230.0, np.radians(30.0), 0.0, 15e4])
    frames = aircraft_frames(enc, "AC7", 10.0, s, np.zeros(3), 0.4, 0.1, 0.0, ORIGIN)
    msgs = MavDecoder().decode(b"".join(frames))
    assert [m.get_type() for m in msgs] == [
        "HEARTBEAT",
        "ADSB_VEHICLE",
        "GLOBAL_POSITION_INT",
        "ATTITUDE",
        "VFR_HUD",
    ]
    adsb, gpi, att, hud = msgs[1], msgs[2], msgs[3], msgs[4]
    lat, lon, _ = pymap3d.enu2geodetic(s[0], s[1], 0.0, *ORIGIN)
    assert adsb.lat == round(lat * 1e7) and adsb.lon == round(lon * 1e7)
    assert adsb.altitude == 6_000_000  # mm: origin altitude + z
    # psi = 30 deg from east, counter-clockwise = 060 from the origin's north; MAVLink's
    # headings are true: from the local north, which 60 km west of the origin (at 45.5 N) is
    # turned by the meridian convergence (~0.55 deg). The true azimuth of a 1 m step along psi
    # (pymap3d's, in the local frame of the aircraft's position):
    psi = np.radians(30.0)
    lat1, lon1, h1 = pymap3d.enu2geodetic(s[0], s[1], 0.0, *ORIGIN)
    lat2, lon2, h2 = pymap3d.enu2geodetic(s[0] + np.cos(psi), s[1] + np.sin(psi), 0.0, *ORIGIN)
    true = float(pymap3d.geodetic2aer(lat2, lon2, h2, lat1, lon1, h1)[0])
    assert 59.3 < true < 59.6
    assert adsb.heading == round(true * 100)
    assert adsb.hor_velocity == 23000 and adsb.flags == ADSB_FLAGS and adsb.tslc <= 1
    assert adsb.flags & M.ADSB_FLAGS_VALID_COORDS and adsb.flags & M.ADSB_FLAGS_SIMULATED
    assert adsb.ICAO_address == icao_address("AC7") and adsb.callsign == callsign("AC7")
    assert gpi.vx == round(230 * np.cos(np.radians(true)) * 100)  # local north
    assert gpi.vy == round(230 * np.sin(np.radians(true)) * 100)  # local east
    assert gpi.hdg == round(true * 100) and hud.heading == round(true)
    assert att.roll == pytest.approx(0.1) and att.yaw == pytest.approx(np.radians(true))
    assert hud.airspeed == pytest.approx(230.0) and hud.throttle == 40


def test_adsb_courses_are_true_and_come_back_as_the_enu_ground_velocity() -> None:
    """Far from the origin (300 km east, 250 km north, 400 km west) the ADS-B course differs
    from the origin-frame one by the meridian convergence (up to ~3 deg), and a receiver's
    ground_velocity turns it back into the ENU ground velocity, to the frame's quantization
    (0.01 deg of course, 1 cm/s)."""
    from comms.mavlink.codec import traffic_report
    from fleet.run.node import ground_velocity

    rng = np.random.default_rng(3)
    reps, want, off = [], [], []
    for i, (x, y) in enumerate([(300e3, 0.0), (0.0, 250e3), (-400e3, -100e3), (150e3, 150e3)]):
        psi, wind = rng.uniform(0, 2 * np.pi), rng.normal(0.0, 15.0, 3)
        s = np.array([x, y, 9000.0, 240.0, psi, 0.01, 15e4])
        frames = aircraft_frames(MavEncoder(*system_ids(i)), f"AC{i}", 5.0, s, wind, 0.5, 0.0,
                                 0.0, ORIGIN)  # fmt: skip
        adsb = MavDecoder().decode(frames[1])[0]
        reps.append(traffic_report(adsb))
        g = np.array([240 * np.cos(0.01) * np.cos(psi), 240 * np.cos(0.01) * np.sin(psi),
                      240 * np.sin(0.01)]) + wind  # fmt: skip
        want.append(g)
        origin_course = np.degrees(np.arctan2(g[0], g[1])) % 360
        off.append(abs((adsb.heading / 100 - origin_course + 180) % 360 - 180))
    got = ground_velocity(reps, ORIGIN)
    err = np.abs(got - np.array(want))
    assert err[:, :2].max() < 0.03 and err[:, 2].max() <= 0.005 + 1e-9, err
    assert max(off) > 2.0  # 400 km west: the convergence is ~3 deg, well above the 0.01 deg


def test_icao_addresses_and_system_ids_are_distinct_for_a_fleet() -> None:
    ids = [f"AC{i}" for i in range(1, 1001)]
    assert len({icao_address(i) for i in ids}) == 1000
    assert len({system_ids(i) for i in range(1000)}) == 1000


# ---------------------------------------------------------------------------------------------
# in-process vs processes


def test_inprocess_and_processes_modes_give_the_same_summary(four: Path, tmp_path: Path):
    a = fleet("run", str(four), "--out", str(tmp_path / "i"), "--steps", "15", "-q")
    assert a.returncode == 0, a.stderr
    b = fleet(
        "run", str(four), "--out", str(tmp_path / "p"), "--steps", "15", "-q", "--mode", "processes"
    )
    assert b.returncode == 0, b.stderr
    si = json.loads((tmp_path / "i" / "summary.json").read_text())
    sp = json.loads((tmp_path / "p" / "summary.json").read_text())
    assert len(sp["aircraft"]) == 4
    assert _no_timing(si) == _no_timing(sp)
    from logs.reader import read_run

    for d, mode in (("i", "inprocess"), ("p", "processes")):  # each flew as it says
        assert read_run(tmp_path / d / "run.mcap").metadata["mode"] == mode
    assert (tmp_path / "p" / "agents").is_dir() and not (tmp_path / "i" / "agents").exists()
    assert all(a["agent_lost_at_s"] is None for a in sp["aircraft"])
    assert sp["frames"]["world"]["accepted"] > 0
    # the recorded summary of the processes run is the same too
    r = fleet("summary", str(tmp_path / "p" / "run.mcap"))
    assert _no_timing(json.loads(r.stdout)) == _no_timing(si)


@dataclasses.dataclass
class Killed:
    log: object  # logs.reader.RunLog
    doc: dict  # summary.json
    lost: list[str]
    k_kill: int  # the applied step after which the agent was killed


def _kill_run(sc, out: Path, victim: str, k_kill: int, delay_s: float, steps: int) -> Killed:  # noqa: ANN001
    """A processes run in which ``victim``'s agent process is SIGKILLed ``delay_s`` after the
    world's applied record of step ``k_kill``: a random moment inside the next step."""
    from comms.zenoh_bus import ZenohBus, free_tcp_port
    from fleet.run.processes import ProcessesHost
    from fleet.run.session import run_to_directory
    from logs import schema as S
    from logs.reader import read_run

    bus = ZenohBus(listen=[f"tcp/127.0.0.1:{free_tcp_port()}"])
    host = ProcessesHost(out / "agents", key=os.urandom(32), timeout_s=60.0)
    fired = threading.Event()

    def on_applied(key: str, payload: bytes) -> None:
        if S.Applied.FromString(payload).step == k_kill and not fired.is_set():
            fired.set()
            threading.Timer(delay_s, os.kill, (host.pids[victim], signal.SIGKILL)).start()

    sub = bus.subscribe(f"twfleet/killed/aircraft/{victim}/applied", on_applied)
    try:
        outcome = run_to_directory(sc, out, host, bus=bus, steps=steps, run_id="killed")
    finally:
        sub.undeclare()
        bus.close()
    assert fired.is_set()
    return Killed(read_run(out / "run.mcap"), outcome.summary, outcome.lost, k_kill)


def _check_killed(res: Killed, victim: str, steps: int) -> int:
    """The log's applied inputs of the victim are u = 0 from its lost step on, its states
    those of u = 0 flight, exactly one applied record per aircraft per step; the step."""
    log = res.log
    assert res.lost == [victim]
    lost = {a["id"]: a["agent_lost_at_s"] for a in res.doc["aircraft"]}
    assert lost.pop(victim) is not None and set(lost.values()) == {None}
    ev = [e for e in log.events if e["kind"] == "agent_lost"]
    assert len(ev) == 1 and ev[0]["aircraft_id"] == victim and "exited" in ev[0]["reason"]
    k = ev[0]["step"]
    assert res.k_kill < k < steps  # lost in a step after the kill
    for aid, a in log.aircraft.items():
        steps_ = [m.step for m in _channel(log, aid, "applied")]
        assert steps_ == list(range(steps)), aid  # one per step, none twice
        assert len(a.t) == steps + 1 and len(a.inputs) == steps
    a = log.aircraft[victim]
    assert a.source[:k] == ["agent"] * k and a.source[k:] == ["lost"] * (steps - k)
    assert np.all(a.u[k:] == 0) and np.any(a.u[:k] != 0)
    # u = 0 flight: straight at constant TAS, heading and path angle
    for col in (3, 4, 5):
        assert np.ptp(a.state[k:, col]) < 1e-9 * max(1.0, abs(a.state[k, col]))
    # before, the world flew what the agent proposed (its control telemetry)
    proposed = {c.step: np.array(c.u) for c in _channel(log, victim, "control")}
    for j in range(k):
        np.testing.assert_array_equal(a.u[j], proposed[j])
    return k


def _channel(log, aid: str, channel: str) -> list:  # noqa: ANN001
    from logs import schema as S

    keys = log.contents.messages.get(f"twfleet/killed/aircraft/{aid}/{channel}", [])
    return [S.CHANNELS[channel].FromString(p) for p in keys]


def test_a_killed_agent_is_lost_and_its_aircraft_flies_u_zero(four: Path, tmp_path: Path):
    sc = load_scenario(four)
    res = _kill_run(sc, tmp_path / "k", "AC2", 9, 0.0, 60)
    k = _check_killed(res, "AC2", 60)
    assert not res.log.truncated  # the MCAP is complete
    # the others fly exactly as in a run where nobody died, the victim until it died
    ref = run(sc, steps=60)
    for i, aid in enumerate(("AC1", "AC2", "AC3", "AC4")):
        if aid != "AC2":
            assert np.array_equal(res.log.aircraft[aid].state, ref[i].states)
    assert np.array_equal(res.log.aircraft["AC2"].state[: k + 1], ref[1].states[: k + 1])


@pytest.mark.slow
def test_an_agent_killed_at_random_moments_under_load_is_lost_from_that_step_on(
    four: Path, tmp_path: Path
) -> None:
    """20 kills, each at a random step and a random moment in it, with a CPU-burning process
    keeping the 2 cores busy: the log never contradicts what the world flew."""
    sc = load_scenario(four)
    sc = dataclasses.replace(sc, aircraft=sc.aircraft[:2])
    rng = np.random.default_rng(20261215)
    burner = subprocess.Popen([sys.executable, "-c", "while True: pass"])
    try:
        for trial in range(20):
            victim = ("AC1", "AC2")[trial % 2]
            k_kill = int(rng.integers(1, 25))  # >= 15 steps (>= 60 ms) after it remain
            res = _kill_run(sc, tmp_path / f"t{trial}", victim, k_kill, rng.uniform(0, 0.03), 40)
            _check_killed(res, victim, 40)
    finally:
        burner.kill()
        burner.wait()


def test_an_agent_that_stops_answering_is_lost_in_process(four: Path, monkeypatch) -> None:
    from fleet.run import node as agent_node

    real = agent_node.AgentNode.control

    def hang(self, k, t, state, ahead=None):  # noqa: ANN001
        if self.id == "AC3" and k >= 7:
            raise RuntimeError("stuck")  # the bus counts it; no command comes
        return real(self, k, t, state, ahead)

    monkeypatch.setattr(agent_node.AgentNode, "control", hang)
    sc = load_scenario(four)
    recs = run(sc, steps=12)
    assert recs[2].lost_at_s == 14.0 and np.all(recs[2].u[7:] == 0)
    assert [r.lost_at_s for i, r in enumerate(recs) if i != 2] == [None] * 3
    assert len(recs[2].fallbacks) == 5


def test_an_agent_lost_between_its_telemetry_and_its_command_is_logged_as_flown(
    four: Path, monkeypatch
) -> None:
    """The race of the old log: AC3's agent publishes its control telemetry for step 7 and
    dies before its command. The world flies u = 0; the log's applied record says so, and
    the reader, the summary and the RunRecords take it, not the agent's proposal."""
    from fleet.run import node as agent_node

    real = agent_node.AgentNode.control

    class NoCommand:
        def __init__(self, bus) -> None:  # noqa: ANN001
            self.bus = bus

        def publish(self, key: str, payload: bytes) -> None:
            if key.endswith("/command"):
                raise RuntimeError("died before the command")
            self.bus.publish(key, payload)

    def die_late(self, k, t, state, ahead=None):  # noqa: ANN001
        if self.id == "AC3" and k >= 7 and not isinstance(self.bus, NoCommand):
            self.bus = NoCommand(self.bus)
        return real(self, k, t, state, ahead)

    monkeypatch.setattr(agent_node.AgentNode, "control", die_late)
    sc = load_scenario(four)
    with recording_for(sc, "late") as rec:
        recs = run(sc, steps=12, recording=rec)
    log = rec.log()
    from logs import schema as S

    proposed = [
        S.Control.FromString(p) for p in log.contents.messages["twfleet/late/aircraft/AC3/control"]
    ]
    assert [c.step for c in proposed] == list(range(8))  # up to step 7, then nothing is sent
    assert np.any(np.array(proposed[7].u) != 0)  # and step 7's proposal was not u = 0
    a = log.aircraft["AC3"]
    assert a.source == ["agent"] * 7 + ["lost"] * 5
    assert np.all(a.u[7:] == 0) and np.array_equal(recs[2].u, a.u)
    assert recs[2].lost_at_s == 14.0 and np.ptp(a.state[7:, 3]) < 1e-9 * a.state[7, 3]


# ---------------------------------------------------------------------------------------------
# bad frames


def _garbage(rng: np.random.Generator) -> bytes:
    b = rng.integers(0, 256, int(rng.integers(10, 60)), dtype=np.uint8)
    return bytes(b[(b != 0xFD) & (b != 0xFE)]) or b"\x00"


def test_bad_frames_are_dropped_counted_and_change_nothing(four: Path) -> None:
    """10^4 payloads, one bad frame each, on the agents' and the world's MAVLink keys."""
    sc = load_scenario(four)
    key = bytes(range(32))
    clean = run(sc, steps=20, key=key)
    bus = InProcessBus()
    recording = recording_for(sc, "bad", bus=bus)
    rng = np.random.default_rng(0)
    good = MavEncoder(*system_ids(0), key, link_id=0)
    forger = MavEncoder(*system_ids(0), bytes(32 * [7]))
    plain = MavEncoder(*system_ids(0))
    spoof = MavEncoder(200, 1, key)  # the run key, a system id no aircraft has
    s = np.array([0.0, 0.0, 6000.0, 230.0, 0.0, 0.0, 15e4])
    captured = [good.state(0, 0.0, s)]  # a genuine frame, to be replayed
    kinds = ("garbage", "truncated", "bad_crc", "unsigned", "bad_signature", "wrong_source")
    sent = {
        ("world" if t == "command" else "agent"): dict.fromkeys(kinds, 0)
        for t in ("command", "state")
    }

    def bad(kind: str, target: str) -> bytes:
        frame = (
            good.state(0, 0.0, s)
            if target == "state"
            else good.command(0, np.zeros(4), np.ones(3), 0)
        )
        if kind == "garbage":
            return _garbage(rng)
        if kind == "truncated":
            return frame[:20]
        if kind == "bad_crc":
            b = bytearray(frame)
            b[12] ^= 0x55
            return bytes(b)
        if kind == "unsigned":
            return (
                plain.state(0, 0.0, s)
                if target == "state"
                else plain.command(0, np.zeros(4), np.ones(3), 0)
            )
        if kind == "bad_signature":
            return captured[0] if rng.random() < 0.5 else forger.state(0, 0.0, s)
        return (
            spoof.state(0, 0.0, s)
            if target == "state"
            else spoof.command(0, np.zeros(4), np.ones(3), 0)
        )

    def inject(key_: str, payload: bytes) -> None:
        from logs import schema as S

        k = S.Clock.FromString(payload).step
        if k >= 20:
            return
        for j in range(500):
            kind = kinds[j % len(kinds)]
            target = "state" if j % 2 else "command"
            aid = "AC1"
            bus.publish(f"twfleet/bad/mav/{aid}/{target}", bad(kind, target))
            sent["agent" if target == "state" else "world"][kind] += 1

    bus.subscribe("twfleet/bad/clock", inject)
    with recording:
        recs = run(sc, steps=20, recording=recording, key=key)
    assert sum(sum(v.values()) for v in sent.values()) == 10_000
    for a, b in zip(clean, recs, strict=True):  # nothing changed
        assert np.array_equal(a.states, b.states) and np.array_equal(a.u, b.u)
    doc = summary(sc, recs)
    world = doc["frames"]["world"]
    ac1 = doc["frames"]["agents"]["AC1"]
    for kind in kinds:
        assert world[kind] == sent["world"][kind], kind
        assert ac1[kind] == sent["agent"][kind], kind
    assert all(doc["frames"]["agents"][i]["garbage"] == 0 for i in ("AC2", "AC3", "AC4"))
    assert bus.errors == 0


# ---------------------------------------------------------------------------------------------
# the UDP bridge and run isolation


def test_udp_bridge_streams_adsb_for_every_aircraft(four: Path) -> None:
    os.environ["MAVLINK20"] = "1"
    from pymavlink import mavutil

    from comms.udp_bridge import UdpBridge
    from comms.zenoh_bus import free_tcp_port

    port = free_tcp_port()
    conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", dialect="common")
    got: list = []
    stop = threading.Event()
    arrived = threading.Condition()

    def reader() -> None:
        while not stop.is_set():
            m = conn.recv_match(blocking=True, timeout=0.2)
            if m is not None:
                with arrived:
                    got.append(m)
                    arrived.notify_all()

    th = threading.Thread(target=reader, daemon=True)
    th.start()
    sc = load_scenario(four)
    bridge = UdpBridge("127.0.0.1", port)
    rec = recording_for(sc, "bridge")
    with rec:
        recs = run(sc, steps=5, bridge=bridge, recording=rec)
    log = rec.log()
    with arrived:  # 4 aircraft x 6 steps x (HEARTBEAT + ADSB_VEHICLE) datagrams, sent
        arrived.wait_for(lambda: len(got) >= 2 * 4 * 6, timeout=30)
    stop.set()
    th.join(2)
    bridge.close()
    adsb = [m for m in got if m.get_type() == "ADSB_VEHICLE"]
    beats = [m for m in got if m.get_type() == "HEARTBEAT"]
    assert len(adsb) == 4 * 6 and len(beats) == 4 * 6 and bridge.errors == 0
    drift = []  # course minus heading [deg]: the wind's drift, what the course adds
    for i, ac in enumerate(sc.aircraft):
        mine = [m for m in adsb if m.ICAO_address == icao_address(ac.id)]
        assert len(mine) == 6
        for k, m in enumerate(mine):
            x, y, z, v, psi, gam = recs[i].states[k, :6]
            lat, lon, _ = pymap3d.enu2geodetic(x, y, 0.0, *ORIGIN)
            assert abs(m.lat / 1e7 - lat) < 1.5e-7 and abs(m.lon / 1e7 - lon) < 1.5e-7
            assert abs(m.altitude / 1000 - z) < 1e-3
            # course over ground: the air velocity plus the truth wind the log recorded, as a
            # true azimuth (from the local north there)
            w = log.aircraft[ac.id].wind_truth[k]
            ge, gn = v * np.cos(gam) * np.cos(psi) + w[0], v * np.cos(gam) * np.sin(psi) + w[1]
            cog = float(true_azimuth_deg(np.array([[x, y, z]]), np.array([[ge, gn]]), ORIGIN)[0])
            assert abs((m.heading / 100.0 - cog + 180) % 360 - 180) < 0.011
            air = np.array([[np.cos(psi), np.sin(psi)]])
            hdg = float(true_azimuth_deg(np.array([[x, y, z]]), air, ORIGIN)[0])
            drift.append(abs((hdg - cog + 180) % 360 - 180))
            assert m.flags & M.ADSB_FLAGS_VALID_COORDS and m.tslc <= 1
            assert m.callsign == callsign(ac.id)
    assert max(drift) > 0.5


def test_two_runs_on_one_zenoh_network_do_not_interfere(four: Path, tmp_path: Path) -> None:
    """Both worlds join one peer (a hub session); a spy on it sees both runs' keys."""
    from comms.zenoh_bus import ZenohBus, free_tcp_port

    port = free_tcp_port()
    hub = ZenohBus(listen=[f"tcp/127.0.0.1:{port}"])
    seen: set[str] = set()
    hub.subscribe("twfleet/*/clock", lambda k, p: seen.add(k.split("/")[1]))
    try:
        procs = [
            subprocess.Popen(
                [
                    sys.executable,
                    "-m",
                    "fleet",
                    "run",
                    str(four),
                    "--out",
                    str(tmp_path / rid),
                    "--steps",
                    "12",
                    "--mode",
                    "processes",
                    "--run-id",
                    rid,
                    "-q",
                    "--zenoh-connect",
                    f"tcp/127.0.0.1:{port}",
                    *extra,
                ],
                stdout=subprocess.PIPE,
                stderr=subprocess.PIPE,
                text=True,
            )
            for rid, extra in (("runA", []), ("runB", ["--seed", "9"]))
        ]
        outs = [p.communicate(timeout=600) for p in procs]
    finally:
        hub.close()
    for p, (_, err) in zip(procs, outs, strict=True):
        assert p.returncode == 0, err
    assert seen == {"runA", "runB"}  # the same network
    for rid, seed in (("runA", None), ("runB", 9)):
        doc = json.loads((tmp_path / rid / "summary.json").read_text())
        solo = summary(
            load_scenario(four) if seed is None else _seeded(four, seed),
            run(_seeded(four, seed), steps=12),
        )
        assert _no_timing(doc)["aircraft"] == _no_timing(solo)["aircraft"]


def _seeded(path: Path, seed: int | None):  # noqa: ANN202
    import dataclasses

    sc = load_scenario(path)
    return sc if seed is None else dataclasses.replace(sc, seed=seed)


def test_agents_announce_their_plan_with_the_tw_sizes() -> None:
    from comms.bus import InProcessBus

    sc = load_scenario(Path(__file__).parents[1] / "scenarios" / "thesis-sim2.toml")
    bus = InProcessBus()
    got: list = []
    dec = MavDecoder()
    bus.subscribe("twfleet/run/mav/*/plan", lambda k, p: got.extend(dec.decode(p)))
    with recording_for(sc, "run", bus=bus) as rec:
        run(sc, steps=1, recording=rec)
    assert [m.index for m in got] == list(range(1, 13)) and {m.count for m in got} == {12}
    tw = sc.aircraft[0].tws
    for m, w in zip(got, tw, strict=True):
        assert (m.t, m.x, m.y, m.z) == (w.t_s, w.x_m, w.y_m, w.z_m)
        assert (m.half_width, m.half_height) == (w.half_width_m, w.half_height_m)


# ---------------------------------------------------------------------------------------------
# traffic: ADS-B range, frames decoded once


def _line(traffic: str, xs_km: dict[str, float]):  # noqa: ANN202
    return line_scenario({a: (x, 20, "componentwise") for a, x in xs_km.items()}, traffic)


def test_the_traffic_picture_holds_the_aircraft_within_ads_b_range(tmp_path: Path) -> None:
    """Three aircraft on one line, all flying east at the same speed: B 1 km inside the
    150 NM range of A, C 1 km outside it (and 2 km from B). The pictures hold exactly the
    aircraft within range, as pymap3d measures the distances between their reported
    geodetic positions."""
    from agents.units import M_PER_NM
    from comms.geodetic import enu_to_geodetic

    r_km = 150 * M_PER_NM / 1e3
    xs = {"A": -140.0, "B": -140.0 + r_km - 1.0, "C": -140.0 + r_km + 1.0}
    sc = _line("", xs)
    assert sc.traffic.range_m == pytest.approx(150 * 1852.0)
    from logs.reader import read_run

    with recording_for(sc, "line", path=tmp_path / "line.mcap") as rec:
        run(sc, steps=3, recording=rec)
    log = read_run(tmp_path / "line.mcap")
    pos = {a: log.aircraft[a].state[:3, 0:3] for a in xs}
    for k in range(3):
        geo = {a: np.array(enu_to_geodetic(pos[a][k][None], ORIGIN)).ravel() for a in xs}
        d_ab, d_ac = (
            float(np.linalg.norm(pymap3d.geodetic2enu(*geo[b], *geo["A"]))) for b in ("B", "C")
        )
        assert d_ab < 150 * 1852.0 < d_ac
        seen = {a: {e.aircraft_id for e in log.aircraft[a].traffic[k].nearest} for a in xs}
        assert seen == {"A": {"B"}, "B": {"A", "C"}, "C": {"B"}}
        assert [log.aircraft[a].traffic[k].known for a in xs] == [1, 2, 1]
    unlimited = _line('[traffic]\nrange_nm = "unlimited"', xs)
    assert unlimited.traffic.range_m is None
    with recording_for(unlimited, "line", path=tmp_path / "u.mcap") as rec:
        run(unlimited, steps=1, recording=rec)
    assert [read_run(tmp_path / "u.mcap").aircraft[a].traffic[0].known for a in xs] == [2, 2, 2]


def test_in_range_is_the_brute_force_neighbour_set() -> None:
    from fleet.run.lockstep import in_range

    rng = np.random.default_rng(3)
    p = rng.uniform(-300e3, 300e3, (200, 3)) * [1, 1, 0.02]
    live = sorted(rng.choice(200, 150, replace=False).tolist())
    d = np.linalg.norm(p[:, None] - p[None], axis=2)
    want = [[j for j in range(200) if j != i and d[i, j] <= 150e3] for i in live]
    assert in_range(p, live, 150e3) == want
    assert in_range(p, live, None) == [[j for j in range(200) if j != i] for i in live]


def test_a_shared_frame_cache_decodes_each_frame_once_and_still_catches_replays() -> None:
    key = bytes(range(32))
    encs = [MavEncoder(*system_ids(i), key) for i in range(5)]
    s = np.array([0.0, 0, 6e3, 230, 0, 0, 1e5])
    frames = [
        aircraft_frames(e, f"AC{i}", 1.0, s + [1e3 * i, 0, 0, 0, 0, 0, 0], np.zeros(3), 0.5,
                        0.0, 0.0, ORIGIN)[1]
        for i, e in enumerate(encs)
    ]  # fmt: skip
    payload = b"".join(frames)
    cache = FrameCache(key)
    decs = [MavDecoder(key, cache) for _ in range(4)]
    got = [d.decode(payload) for d in decs]
    assert cache.misses == 5 and cache.hits == 3 * 5  # decoded by the first receiver only
    assert all(d.counts.frames == 5 for d in decs)
    assert all(a is b for g in got[1:] for a, b in zip(got[0], g, strict=True))
    # the replay check reads each stream's (system, component) from the frame's header bytes
    assert (
        [(f[5], f[6]) for f in frames]
        == [(m.get_srcSystem(), m.get_srcComponent()) for m in got[0]]
        == [system_ids(i) for i in range(5)]
    )
    plain = MavDecoder(key)
    assert [m.ICAO_address for m in plain.decode(payload)] == [m.ICAO_address for m in got[0]]
    # the same frames again to one receiver: replays on its streams, dropped as pymavlink does
    assert decs[0].decode(payload) == [] and decs[0].counts.dropped["bad_signature"] == 5
    assert plain.decode(payload) == [] and plain.counts.dropped["bad_signature"] == 5
    # a damaged frame is parsed (and counted) in full, not taken from the cache
    bad = bytearray(frames[2])
    bad[12] ^= 0xFF
    d = MavDecoder(key, cache)
    assert len(d.decode(bytes(bad))) == 0 and d.counts.dropped["bad_crc"] == 1
    with pytest.raises(ValueError, match="one signing key"):
        MavDecoder(bytes(32), cache)


# ---------------------------------------------------------------------------------------------
# worker processes


@pytest.fixture(scope="module")
def eight(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("eight") / "eight.toml"
    r = fleet("scenario", "new", "--aircraft", "8", "--seed", "2", "--out", str(path))
    assert r.returncode == 0, r.stderr
    return path


def test_one_and_two_workers_give_the_same_summary(eight: Path, tmp_path: Path) -> None:
    from logs.reader import read_run

    docs = {}
    for w in (1, 2):
        r = fleet("run", str(eight), "--out", str(tmp_path / f"w{w}"), "--steps", "12", "-q",
                  "--workers", str(w))  # fmt: skip
        assert r.returncode == 0, r.stderr
        docs[w] = json.loads((tmp_path / f"w{w}" / "summary.json").read_text())
        assert read_run(tmp_path / f"w{w}" / "run.mcap").metadata["workers"] == str(w)
    assert len(docs[2]["aircraft"]) == 8
    assert _no_timing(docs[1]) == _no_timing(docs[2])


def test_a_worker_that_dies_loses_its_agents_and_the_run_completes(eight: Path) -> None:
    """Worker 2 of 2 (AC5-AC8) is killed after step 4's applied record: its aircraft fly on
    with u = 0, the others are untouched, the record is complete and says so."""
    from fleet.run.prepare import prepare
    from fleet.run.session import fly
    from fleet.run.workers import WorkersHost
    from logs import schema as S

    sc = load_scenario(eight)
    prep = prepare(sc, 10)
    host = WorkersHost(2, timeout_s=60.0)
    fired = threading.Event()
    rec = recording_for(sc, "wk")

    def on_applied(key: str, payload: bytes) -> None:
        if S.Applied.FromString(payload).step == 4 and not fired.is_set():
            fired.set()
            os.kill(host.pids[1], signal.SIGKILL)

    rec.bus.subscribe("twfleet/wk/aircraft/AC8/applied", on_applied)
    with rec:
        world = fly(prep, host, rec)
    assert fired.is_set() and sorted(world.lost) == ["AC5", "AC6", "AC7", "AC8"]
    log = rec.log()
    ref = run(sc, steps=10)
    for i, aid in enumerate(sc.aircraft):
        a = log.aircraft[aid.id]
        if i < 4:
            assert np.array_equal(a.state, ref[i].states) and np.array_equal(a.u, ref[i].u)
        else:
            k = a.source.index("lost")
            assert 4 < k < 10 and np.all(a.u[k:] == 0)
            assert np.array_equal(a.state[: k + 1], ref[i].states[: k + 1])
