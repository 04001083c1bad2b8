"""`fleet scenario export-bluesky`: the .scn parsed back against the scenario (positions, times,
altitudes, speeds), the ISA CAS conversion, and bad input (one line, exit status 2)."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pymap3d
import pytest
import tomli_w
from click.testing import CliRunner

from agents.units import M_PER_FT, MS_PER_KT
from comms.geodetic import enu_to_geodetic, geodetic_to_enu
from fleet.cli import main
from fleet.scenario import Scenario, load_scenario, parse_scenario, resolve_scenario_path
from fleet.scenario.bluesky import callsign, clock, tas_to_cas
from fleet.scenario.planning import plan_aircraft
from fleet.world.wind.build import agent_forecast
from tests.test_tracks import KNOWN_DOC

LINE = re.compile(r"^(\d{2}):(\d{2}):(\d{2})\.(\d{2})>([A-Z]+) (.*)$")


def parse_scn(text: str) -> list[tuple[float, str, list[str]]]:
    """(time [s], command, arguments) of each command line; comments skipped."""
    out = []
    for line in text.splitlines():
        if line.startswith("#") or not line.strip():
            continue
        m = LINE.match(line)
        assert m, line
        h, mi, s, cs = (int(g) for g in m.groups()[:4])
        out.append((3600 * h + 60 * mi + s + cs / 100, m.group(5), m.group(6).split()))
    return out


def _clock_s(text: str) -> float:
    h, m, s = text.split(":")
    return 3600 * int(h) + 60 * int(m) + float(s)


def export(sc_path: Path, out: Path):  # noqa: ANN201
    return CliRunner().invoke(main, ["scenario", "export-bluesky", str(sc_path), "--out", str(out)])


def geodetic_azimuth_deg(origin: tuple, pos: np.ndarray, vel: np.ndarray) -> float:
    """The true azimuth [deg] at ENU position ``pos`` of the horizontal ENU vector ``vel``, by
    pymap3d alone: from the position's latitude/longitude to those of a point 10 m along it."""
    step = np.array([vel[0], vel[1], 0.0]) * 10.0 / np.hypot(vel[0], vel[1])
    la1, lo1, _ = enu_to_geodetic(np.asarray(pos, float)[None], origin)
    la2, lo2, _ = enu_to_geodetic((np.asarray(pos, float) + step)[None], origin)
    az, _, _ = pymap3d.geodetic2aer(la2[0], lo2[0], 0.0, la1[0], lo1[0], 0.0)
    return float(az)


def check_export(sc: Scenario, text: str) -> None:
    """Every aircraft: CRE at its initial state (the heading: pymap3d's geodetic azimuth at the
    initial position of the initial air velocity), a waypoint per TW (its centre within 1 m, its
    altitude within 5 cm, the CAS of its planned airspeed, the reference's velocity minus the
    forecast wind there, to the 0.1 kt written), an RTA per TW at its time, LNAV and VNAV on."""
    cmds = parse_scn(text)
    origin = (sc.origin.lat_deg, sc.origin.lon_deg, sc.origin.alt_m)
    fc = agent_forecast(sc)
    assert sorted(t for t, _, _ in cmds) == [t for t, _, _ in cmds]  # in time order
    wpts = {a[0]: (float(a[1]), float(a[2])) for _, c, a in cmds if c == "DEFWPT"}
    assert all(a[3] == "FIX" for _, c, a in cmds if c == "DEFWPT")
    for ac in sc.aircraft:
        acid = callsign(ac.id)
        mine = [(t, c, a) for t, c, a in cmds if (a[0] if c != "DEFWPT" else "") == acid]
        assert {t for t, _, _ in mine} == {ac.tws[0].t_s}
        (cre,) = [a for _, c, a in mine if c == "CRE"]
        typed = ac.params_preset.startswith("openap:")
        assert cre[1] == (ac.params_preset.removeprefix("openap:") if typed else "A332")
        p0 = geodetic_to_enu(float(cre[2]), float(cre[3]), float(cre[5]) * M_PER_FT, origin)[0]
        assert np.linalg.norm(p0 - ac.initial.position_m) < 1.0
        v0 = np.array(ac.initial.velocity_ms)
        if ac.initial.frame == "ground" and fc is not None:
            v0 = v0 - fc.sample(np.array([ac.initial.position_m]), ac.tws[0].t_s)[0]
        hdg = geodetic_azimuth_deg(origin, np.array(ac.initial.position_m), v0)
        assert abs((float(cre[4]) - hdg + 180.0) % 360.0 - 180.0) <= 0.0051  # written to 0.01
        times = np.array([w.t_s for w in ac.tws])
        ref = plan_aircraft(ac).reference(times)
        air = ref["velocity"] - (0.0 if fc is None else fc.sample_along(ref["position"], times))
        tas = np.linalg.norm(air, axis=1)
        cas0_kt = tas_to_cas(tas[0], ac.tws[0].z_m + origin[2]) / MS_PER_KT
        assert abs(float(cre[6]) - cas0_kt) <= 0.0501
        adds = [a for _, c, a in mine if c == "ADDWPT"]
        rtas = [a for _, c, a in mine if c == "RTA"]
        assert len(adds) == len(rtas) == len(ac.tws) - 1  # they start on TW 1
        for j, (add, rta) in enumerate(zip(adds, rtas, strict=True), start=1):
            tw = ac.tws[j]
            assert add[1] == rta[1] == f"{acid}TW{j + 1}"
            lat, lon = wpts[add[1]]
            p = geodetic_to_enu(lat, lon, float(add[2]) * M_PER_FT, origin)[0]
            assert np.linalg.norm(p[:2] - tw.position[:2]) < 1.0
            assert abs(p[2] - tw.z_m) < 0.05
            cas_kt = tas_to_cas(tas[j], tw.z_m + origin[2]) / MS_PER_KT
            assert abs(float(add[3]) - cas_kt) <= 0.0501  # written to 0.1 kt
            assert _clock_s(rta[2]) == pytest.approx(tw.t_s, abs=0.005)
        assert [a[1] for _, c, a in mine if c in ("LNAV", "VNAV")] == ["ON", "ON"]


def test_the_export_parses_back_to_the_scenario(tmp_path: Path) -> None:
    path = tmp_path / "known.toml"
    path.write_text(tomli_w.dumps(KNOWN_DOC))
    out = tmp_path / "known.scn"
    r = export(path, out)
    assert r.exit_code == 0, r.output
    assert r.stdout == f"wrote {out}: 2 aircraft, 8 TWs\n"
    check_export(load_scenario(path), out.read_text())


def test_openap_types_export_as_their_type_codes(tmp_path: Path) -> None:
    doc = {**KNOWN_DOC, "aircraft": [dict(a) for a in KNOWN_DOC["aircraft"]]}
    doc["aircraft"][0]["params"] = "openap:A320"
    doc["aircraft"][1]["params"] = "openap:B738"
    path = tmp_path / "typed.toml"
    path.write_text(tomli_w.dumps(doc))
    r = export(path, tmp_path / "typed.scn")
    assert r.exit_code == 0, r.output
    text = (tmp_path / "typed.scn").read_text()
    assert "CRE DLH4AB A320 " in text and "CRE SWR12 B738 " in text
    check_export(load_scenario(path), text)


def test_a_generated_scenario_exports(tmp_path: Path) -> None:
    """`fleet scenario new` traffic (4-8 TWs per aircraft, at 780 km/h)."""
    from fleet.scenario.traffic import TrafficSpec, generate

    text = generate(TrafficSpec(4, seed=2))
    path = tmp_path / "gen.toml"
    path.write_text(text)
    r = export(path, tmp_path / "gen.scn")
    assert r.exit_code == 0, r.output
    check_export(parse_scenario(text, str(path)), (tmp_path / "gen.scn").read_text())


def test_a_shipped_scenario_not_starting_on_tw1_gets_a_waypoint_there(tmp_path: Path) -> None:
    sc = load_scenario(resolve_scenario_path("thesis-sim2"))
    r = export(resolve_scenario_path("thesis-sim2"), tmp_path / "s.scn")
    assert r.exit_code == 0, r.output
    cmds = parse_scn((tmp_path / "s.scn").read_text())
    for ac in sc.aircraft:
        acid = callsign(ac.id)
        rtas = [a for _, c, a in cmds if c == "RTA" and a[0] == acid]
        off = np.linalg.norm(np.subtract(ac.initial.position_m, ac.tws[0].position)) > 1.0
        assert len(rtas) == len(ac.tws) - (0 if off else 1)
        assert [_clock_s(a[2]) for a in rtas] == pytest.approx(
            [w.t_s for w in ac.tws][(0 if off else 1) :], abs=0.005
        )


def test_cas_of_tas_in_the_isa() -> None:
    """At sea level CAS = TAS; at 11 km a TAS of 250 m/s (Mach 0.847) has the impact pressure
    13 563 Pa and the CAS 145.46 m/s (the compressible Pitot relations with the ISA p = 22 632
    Pa, rho = 0.3639 kg/m^3, worked by hand); CAS falls with altitude at a given TAS."""
    v = np.array([50.0, 150.0, 250.0])
    np.testing.assert_allclose(tas_to_cas(v, np.zeros(3)), v, rtol=1e-6)
    assert float(tas_to_cas(250.0, 11_000.0)) == pytest.approx(145.46, abs=0.05)
    cas = tas_to_cas(np.full(4, 230.0), np.array([0.0, 3000.0, 9000.0, 12_000.0]))
    assert np.all(np.diff(cas) < 0)


def test_clock_is_bluesky_time() -> None:
    assert clock(0.0) == "00:00:00.00"
    assert clock(3725.456) == "01:02:05.46"
    assert clock(59.999) == "00:01:00.00"


def test_bad_input_is_one_line_and_exit_status_2(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text("[scenario]\nname = 1\n")
    r = export(bad, tmp_path / "x.scn")
    assert r.exit_code == 2 and r.stdout == ""
    assert r.stderr.count("\n") == 1 and r.stderr.startswith(f"error: {bad}: scenario.name: ")
    doc = {**KNOWN_DOC, "aircraft": [dict(a) for a in KNOWN_DOC["aircraft"]]}
    doc["aircraft"][1]["id"] = "dlh-4ab"  # the BlueSky callsign of DLH4AB too
    same = tmp_path / "same.toml"
    same.write_text(tomli_w.dumps(doc))
    r = export(same, tmp_path / "x.scn")
    assert r.exit_code == 2
    assert r.stderr == (
        f"error: {same}: aircraft[1].id: 'dlh-4ab' and aircraft[0].id have the same BlueSky "
        "callsign DLH4AB\n"
    )
    assert not (tmp_path / "x.scn").exists()


def test_recorded_traffic_exports(tmp_path: Path) -> None:
    """from-tracks then export-bluesky: the recorded flights as BlueSky traffic."""
    from fleet.scenario.tracks import TracksSpec, scenario_from_tracks
    from tests.test_tracks import sample_times, tracks_of

    known = parse_scenario(tomli_w.dumps(KNOWN_DOC), "known.toml")
    text = scenario_from_tracks(tracks_of(known, sample_times(2.0)), TracksSpec(source="t")).text
    path = tmp_path / "rec.toml"
    path.write_text(text)
    r = export(path, tmp_path / "rec.scn")
    assert r.exit_code == 0, r.output
    check_export(load_scenario(path), (tmp_path / "rec.scn").read_text())


KNOWN_WIND_MS = (15.0, -25.0)  # toward local east, north [m/s], everywhere, at every time
WIND_ORIGIN = (40.0, -100.0, 0.0)


def _uniform_wind(lat, lon, z, t):  # noqa: ANN001, ANN202
    e, n = KNOWN_WIND_MS
    return np.full(np.shape(lat), e), np.full(np.shape(lat), n), np.zeros(np.shape(lat))


def _northbound(aid: str, x_km: float, frame: str) -> dict:
    """780 km/h due north (the origin's north) on x = x_km at 6 km, TWs 65 km apart."""
    return {
        "id": aid,
        "model": "complex",
        "params": "thesis-sim2",
        "speed_kmh": 780.0,
        "initial": {"x_km": x_km, "y_km": -30.0, "z_km": 6.0, "vx_kmh": 0.0, "vy_kmh": 780.0,
                    "vz_kmh": 0.0, "velocity_frame": frame},
        "tws": [{"x_km": x_km, "y_km": -30.0 + 65.0 * i, "z_km": 6.0, "t_s": 300.0 * i}
                for i in range(3)],
    }  # fmt: skip


def test_speeds_and_headings_are_the_airspeed_in_a_known_wind(tmp_path: Path) -> None:
    """A GRIB2 forecast of one uniform wind (15 m/s toward east, 25 m/s toward south, local
    axes). AC N flies north on the origin's meridian (local north = the origin's): its planned
    airspeed is hypot(15, 216.67 + 25) = 242.13 m/s, not the 216.67 m/s ground speed, and
    its heading is that of (-15, 241.67), 356.45 deg. AC E flies the origin's north 150 km east
    of it, where that is 1.12 deg east of true north: its ground track, heading and airspeed
    come from pymap3d's azimuth of its track and the local wind."""
    from tests.grib_files import GribSpec, LatLonGrid, write_grib2

    spec = GribSpec(LatLonGrid(42.0, 257.5, 17, 21), _uniform_wind, vertical="w")
    write_grib2(str(tmp_path / "wind.grib2"), spec, WIND_ORIGIN)
    doc = {
        "scenario": {"name": "known-wind", "seed": 1, "duration_s": 600.0,
                     "origin": dict(zip(("lat_deg", "lon_deg", "alt_m"), WIND_ORIGIN,
                                        strict=True))},
        "wind": {"preset": "forecast-only", "forecast": "grib2", "grib2": ["wind.grib2"],
                 "margin_km": 20.0},
        "aircraft": [_northbound("N", 0.0, "ground"), _northbound("E", 150.0, "ground"),
                     _northbound("A", -100.0, "air")],
    }  # fmt: skip
    path = tmp_path / "known-wind.toml"
    path.write_text(tomli_w.dumps(doc))
    r = export(path, tmp_path / "w.scn")
    assert r.exit_code == 0, r.output
    text = (tmp_path / "w.scn").read_text()
    cmds = parse_scn(text)
    sc = load_scenario(path)
    we, wn = KNOWN_WIND_MS
    gs = 780.0 / 3.6
    z = 6000.0

    def cre(acid: str) -> list[str]:
        return next(a for _, c, a in cmds if c == "CRE" and a[0] == acid)

    def speeds(acid: str) -> list[float]:
        return [float(cre(acid)[6])] + [float(a[3]) for _, c, a in cmds
                                        if c == "ADDWPT" and a[0] == acid]  # fmt: skip

    # AC N: on the origin's meridian
    tas_n = float(np.hypot(we, gs - wn))
    assert tas_n == pytest.approx(242.13, abs=0.005)
    assert speeds("N") == pytest.approx([float(tas_to_cas(tas_n, z) / MS_PER_KT)] * 3, abs=0.0501)
    assert float(cre("N")[4]) == pytest.approx(
        np.degrees(np.arctan2(-we, gs - wn)) % 360, abs=0.006
    )
    assert float(cre("N")[4]) == pytest.approx(356.45, abs=0.006)
    # AC E: the local frame turned by the meridian convergence
    track = geodetic_azimuth_deg(WIND_ORIGIN, np.array([150e3, -30e3, z]), np.array([0.0, 1.0]))
    assert track == pytest.approx(1.12, abs=0.01)
    ground = gs * np.array([np.sin(np.radians(track)), np.cos(np.radians(track))])
    air = ground - np.array(KNOWN_WIND_MS)
    assert float(cre("E")[4]) == pytest.approx(
        np.degrees(np.arctan2(air[0], air[1])) % 360, abs=0.006
    )
    tas_e = float(np.hypot(*air))
    assert speeds("E")[0] == pytest.approx(float(tas_to_cas(tas_e, z) / MS_PER_KT), abs=0.0501)
    # AC A: an air-frame initial velocity is the heading as given (true north 100 km west)
    track_a = geodetic_azimuth_deg(WIND_ORIGIN, np.array([-100e3, -30e3, z]), np.array([0, 1.0]))
    assert float(cre("A")[4]) == pytest.approx(track_a, abs=0.006)
    assert track_a == pytest.approx(359.25, abs=0.01)
    assert "planned airspeed" in text.splitlines()[1]
    check_export(sc, text)


def test_a_calm_scenario_writes_the_ground_speed_as_airspeed(tmp_path: Path) -> None:
    doc = {**KNOWN_DOC, "wind": {"preset": "calm"}}
    path = tmp_path / "calm.toml"
    path.write_text(tomli_w.dumps(doc))
    r = export(path, tmp_path / "calm.scn")
    assert r.exit_code == 0, r.output
    cmds = parse_scn((tmp_path / "calm.scn").read_text())
    sc = load_scenario(path)
    ac = sc.aircraft[0]
    v = plan_aircraft(ac).reference(np.array([w.t_s for w in ac.tws]))["speed"]
    adds = [float(a[3]) for _, c, a in cmds if c == "ADDWPT" and a[0] == "DLH4AB"]
    z = np.array([w.z_m for w in ac.tws[1:]])
    np.testing.assert_allclose(adds, tas_to_cas(v[1:], z) / MS_PER_KT, atol=0.0501)
    check_export(sc, (tmp_path / "calm.scn").read_text())


def test_true_azimuth_is_pymap3d_s_geodetic_azimuth_far_from_the_origin() -> None:
    """The origin's north and east turned by the meridian convergence: 1.34 deg 150 km east of
    45 deg N, none on the origin's meridian; to 1e-3 deg of pymap3d's azimuth of a 10 m step."""
    from comms.geodetic import heading_from_north_deg, true_azimuth_deg

    origin = (45.0, 9.0, 0.0)
    pts = [(150e3, 0.0, 9e3), (0.0, 150e3, 0.0), (150e3, 150e3, 0.0), (-200e3, 100e3, 0.0)]
    dirs = [(1.0, 0.0), (0.0, 1.0), (1.0, 1.0), (-0.3, 1.0), (-1.0, -0.2)]
    for p in pts:
        for d in dirs:
            got = float(true_azimuth_deg(np.array(p), np.array(d), origin)[0])
            want = geodetic_azimuth_deg(origin, np.array(p), np.array(d))
            assert abs((got - want + 180.0) % 360.0 - 180.0) < 1e-3
    east = true_azimuth_deg(np.array([150e3, 0.0, 0.0]), np.array([0.0, 1.0]), origin)
    assert float(east[0]) == pytest.approx(1.34, abs=0.01)
    on = true_azimuth_deg(np.array([0.0, 150e3, 0.0]), np.array([1.0, 1.0]), origin)
    assert float(on[0]) == pytest.approx(float(heading_from_north_deg(np.pi / 4)), abs=0.01)
