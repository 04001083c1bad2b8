"""`fleet scenario export-bluesky`: the .scn parsed back against the scenario (positions, times,
altitudes, speeds), the ISA CAS conversion, and bad input (one line, exit status 2)."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
import tomli_w
from click.testing import CliRunner

from agents.units import M_PER_FT, MS_PER_KT
from comms.geodetic import geodetic_to_enu, heading_from_north_deg
from fleet.cli import main
from fleet.scenario import Scenario, load_scenario, parse_scenario, resolve_scenario_path
from fleet.scenario.bluesky import callsign, clock, tas_to_cas
from fleet.scenario.planning import plan_aircraft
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


def check_export(sc: Scenario, text: str) -> None:
    """Every aircraft: CRE at its initial state, a waypoint per TW (its centre within 1 m, its
    altitude within 5 cm, the CAS of its planned speed to the 0.1 kt written), an RTA per TW at its
    time, LNAV and VNAV on."""
    cmds = parse_scn(text)
    origin = (sc.origin.lat_deg, sc.origin.lon_deg, sc.origin.alt_m)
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
        assert float(cre[4]) == pytest.approx(heading_from_north_deg(ac.initial.heading_rad), 0.01)
        ref = plan_aircraft(ac).reference(np.array([w.t_s for w in ac.tws]))
        cas0_kt = tas_to_cas(ref["speed"][0], ac.tws[0].z_m + origin[2]) / MS_PER_KT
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
            cas_kt = tas_to_cas(ref["speed"][j], tw.z_m + origin[2]) / MS_PER_KT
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
