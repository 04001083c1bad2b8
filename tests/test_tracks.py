"""`fleet scenario from-tracks`: recorded ADS-B tracks -> TWs; the round trip from a known plan,
the flights left out and why, and bad track files (one stderr line, exit status 2)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pymap3d
import pytest
import tomli_w
from click.testing import CliRunner

from agents.units import M_PER_FT, MS_PER_FTMIN, MS_PER_KT
from comms.geodetic import enu_to_geodetic
from fleet.cli import main
from fleet.scenario import Scenario, load_scenario, parse_scenario
from fleet.scenario.planning import plan_aircraft
from fleet.scenario.tracks import (
    MAX_GAP_S,
    Flight,
    TracksSpec,
    positions_at,
    scenario_from_tracks,
    tw_times,
)

ORIGIN = (47.0, 8.0, 0.0)
EPOCH = 1_700_000_000.0  # 2023-11-14T22:13:20Z


def _aircraft(aid: str, xy: list[tuple[float, float]], z: list[float]) -> dict:
    """An aircraft at 780 km/h with a TW every 300 s at the points (x, y) [km], altitudes z."""
    h = np.arctan2(xy[1][1] - xy[0][1], xy[1][0] - xy[0][0])
    return {
        "id": aid,
        "model": "complex",
        "params": "thesis-sim2",
        "speed_kmh": 780.0,
        "initial": {
            "x_km": xy[0][0],
            "y_km": xy[0][1],
            "z_km": z[0],
            "vx_kmh": float(780 * np.cos(h)),
            "vy_kmh": float(780 * np.sin(h)),
            "vz_kmh": 0.0,
            "velocity_frame": "ground",
        },
        "tws": [
            {"x_km": x, "y_km": y, "z_km": zz, "t_s": 300.0 * i}
            for i, ((x, y), zz) in enumerate(zip(xy, z, strict=True))
        ],
        "controller": {"Ts_s": 2.0, "horizon": 20, "program": "componentwise"},
    }


KNOWN_DOC = {
    "scenario": {
        "name": "known",
        "seed": 3,
        "duration_s": 900.0,
        "origin": dict(zip(("lat_deg", "lon_deg", "alt_m"), ORIGIN, strict=True)),
    },
    "wind": {"preset": "thesis", "jet_speed_kmh": 90.0},
    "world": {"hold": "linearized"},
    "aircraft": [
        _aircraft("DLH4AB", [(0, 0), (65, 5), (128, 25), (190, 30)], [9, 9, 9.3, 9.3]),
        _aircraft("SWR12", [(100, -60), (40, -80), (-20, -70), (-80, -85)], [8, 8, 8, 8.3]),
    ],
}


@pytest.fixture(scope="module")
def known() -> Scenario:
    return parse_scenario(tomli_w.dumps(KNOWN_DOC), "known.toml")


def sample_times(step_s: float, end_s: float = 900.0) -> np.ndarray:
    """0, then every step_s from 0.6 step_s (the TWs in between fall between samples), end."""
    return np.concatenate([[0.0], np.arange(0.6 * step_s, end_s, step_s), [end_s]])


def tracks_of(sc: Scenario, times: np.ndarray) -> pd.DataFrame:
    """ADS-B rows of the scenario's planned references at ``times``: WGS84 positions by the
    flat-earth map (comms.geodetic), the track as pymap3d's azimuth of the velocity's tangent
    line at the point, ground speed [kt], vertical rate [ft/min], altitude [ft]."""
    rows = []
    for k, ac in enumerate(sc.aircraft):
        ref = plan_aircraft(ac).reference(times)
        p, v = ref["position"], ref["velocity"]
        lat, lon, alt = enu_to_geodetic(p, ORIGIN)
        vh = np.column_stack([v[:, 0], v[:, 1], np.zeros(len(v))])
        la2, lo2, _ = enu_to_geodetic(p + vh, ORIGIN)
        la1, lo1, _ = enu_to_geodetic(p - vh, ORIGIN)
        track, _, _ = pymap3d.geodetic2aer(la2, lo2, 0.0, la1, lo1, 0.0)
        rows.append(
            pd.DataFrame(
                {
                    "timestamp": EPOCH + times,
                    "icao24": f"4b{k:04x}",
                    "callsign": ac.id,
                    "latitude": lat,
                    "longitude": lon,
                    "altitude": alt / M_PER_FT,
                    "groundspeed": np.hypot(v[:, 0], v[:, 1]) / MS_PER_KT,
                    "track": track,
                    "vertical_rate": v[:, 2] / MS_PER_FTMIN,
                    "typecode": ["A320", "B738"][k % 2],
                }
            )
        )
    return pd.concat(rows, ignore_index=True)


def iso(unix: pd.Series) -> pd.Series:
    return pd.to_datetime(unix, unit="s", utc=True).dt.strftime("%Y-%m-%dT%H:%M:%S.%fZ")


def from_tracks(*args: str):  # noqa: ANN201
    return CliRunner().invoke(main, ["scenario", "from-tracks", *args])


def assert_same_tws(known: Scenario, got: Scenario, pos_m: float, t_s: float) -> None:
    assert [a.id for a in got.aircraft] == [a.id for a in known.aircraft]
    for a, b in zip(known.aircraft, got.aircraft, strict=True):
        assert len(b.tws) == len(a.tws), a.id
        for u, w in zip(a.tws, b.tws, strict=True):
            assert np.linalg.norm(u.position - w.position) < pos_m, (a.id, u, w)
            assert abs(u.t_s - w.t_s) < t_s, (a.id, u, w)
        assert np.linalg.norm(np.subtract(b.initial.position_m, a.tws[0].position)) < pos_m
        assert b.initial.frame == "ground"


# --------------------------------------------------------------------------------------------
# the round trip


@pytest.mark.parametrize("kind", ["csv-iso", "csv-unix", "parquet-unix", "parquet-datetime"])
def test_tracks_of_a_known_plan_give_back_its_tws(known: Scenario, tmp_path: Path, kind: str):
    """Tracks sampled every 2 s from the planned references (the inner TW times between two
    samples) give back the plan's TWs within 1 m and 0.5 s, from CSV and Parquet, with ISO
    8601 or Unix-second timestamps."""
    table = tracks_of(known, sample_times(2.0))
    fmt, stamps = kind.split("-")
    if stamps == "iso":
        table["timestamp"] = iso(table["timestamp"])
    elif stamps == "datetime":
        table["timestamp"] = pd.to_datetime(table["timestamp"], unit="s", utc=True)
    path = tmp_path / f"tracks.{fmt}"
    if fmt == "csv":
        table.to_csv(path, index=False)
    else:
        table.to_parquet(path, index=False)
    out = tmp_path / "from.toml"
    r = from_tracks(str(path), "--out", str(out), "--origin", "47,8")
    assert r.exit_code == 0, r.output
    assert r.stderr == ""
    assert "wrote" in r.stdout and "2 aircraft, 0 flight(s) left out" in r.stdout
    got = load_scenario(out)
    assert (got.origin.lat_deg, got.origin.lon_deg, got.origin.alt_m) == ORIGIN
    assert_same_tws(known, got, pos_m=1.0, t_s=0.5)
    text = out.read_text()
    assert "2023-11-14T22:13:20Z" in text  # the recorded start, in the header
    assert "# t = 0 is the common start 2023-11-14T22:13:20Z (UTC; " in text
    # every option used, in the header's command line
    assert (
        f"from `fleet scenario from-tracks {path} --out {out} --tw-every-s 300 --origin 47.0,8.0`"
        in text
    )


def test_the_interpolation_error_grows_with_the_sampling_period(known: Scenario) -> None:
    """At recorded times the TWs are the recorded points (to the file's millimetre); between
    them the Hermite curve's error grows with the period: < 1 m at 2 s, more at 10 s."""
    spec = TracksSpec(source="t", origin=ORIGIN[:2])

    def worst(times: np.ndarray) -> float:
        sc = parse_scenario(scenario_from_tracks(tracks_of(known, times), spec).text, "x")
        return max(
            float(np.linalg.norm(u.position - w.position))
            for a, b in zip(known.aircraft, sc.aircraft, strict=True)
            for u, w in zip(a.tws, b.tws, strict=True)
        )

    on_samples = np.arange(0.0, 901.0, 5.0)  # every TW time is a sample
    assert worst(on_samples) < 2e-3
    assert worst(sample_times(2.0)) < 1.0 < worst(sample_times(10.0))


def test_the_round_trip_scenario_flies(known: Scenario) -> None:
    """The scenario written from the tracks flies under its MPCs: every aircraft steps, no
    fallback, and tracks its reference to within 50 m over the first 15 steps."""
    from fleet.run.session import run

    text = scenario_from_tracks(
        tracks_of(known, sample_times(2.0)), TracksSpec(source="t", origin=ORIGIN[:2])
    ).text
    sc = parse_scenario(text, "from.toml")
    recs = run(sc, steps=15)
    assert sorted(r.aircraft_id for r in recs) == ["DLH4AB", "SWR12"]
    for r in recs:
        assert len(r.inputs) == 15 and r.fallbacks == []
        assert np.abs(r.xi).max() < 50.0, (r.aircraft_id, np.abs(r.xi).max(axis=0))


def test_the_default_origin_is_the_centre_of_the_tracks_box(known: Scenario) -> None:
    table = tracks_of(known, sample_times(2.0))
    sc = parse_scenario(scenario_from_tracks(table, TracksSpec(source="t")).text, "x")
    assert sc.origin.lat_deg == pytest.approx(
        0.5 * (table.latitude.min() + table.latitude.max()), abs=1e-12
    )
    assert sc.origin.lon_deg == pytest.approx(
        0.5 * (table.longitude.min() + table.longitude.max()), abs=1e-12
    )
    # the same TWs, in another frame: distances between TWs are kept (flat earth: to ~1e-4)
    a, b = known.aircraft[0].tws, sc.aircraft[0].tws
    for j in range(1, len(a)):
        d_known = np.linalg.norm(a[j].position - a[0].position)
        d_got = np.linalg.norm(b[j].position - b[0].position)
        assert d_got == pytest.approx(d_known, rel=2e-4)


# --------------------------------------------------------------------------------------------
# TW placement


def test_tw_times_every_spacing_and_the_last_point() -> None:
    assert tw_times(0.0, 900.0, 300.0).tolist() == [0.0, 300.0, 600.0, 900.0]
    assert tw_times(0.0, 1000.0, 300.0).tolist() == [0.0, 300.0, 600.0, 1000.0]  # replaces 900
    assert tw_times(0.0, 1100.0, 300.0).tolist() == [0.0, 300.0, 600.0, 900.0, 1100.0]
    assert tw_times(10.0, 110.0, 300.0).tolist() == [10.0, 110.0]  # the first is kept
    assert tw_times(0.0, 1.0, 300.0).tolist() == [0.0, 1.0]
    t0 = 1_700_000_000.25  # Unix times: the spacing measured from the first point
    assert (tw_times(t0, t0 + 601.0, 300.0) - t0).tolist() == [0.0, 300.0, 601.0]
    assert (tw_times(t0, t0 + 0.5, 300.0) - t0).tolist() == [0.0, 0.5]


def test_between_samples_the_hermite_curve_is_exact_for_cubic_motion() -> None:
    """p(t) = a + b t + c t^2 + d t^3 per axis, sampled with its velocity at uneven times: the
    cubic Hermite curve is p itself."""
    rng = np.random.default_rng(4)
    a, b, c, d = rng.normal(size=(4, 3)) * np.array([[1e4], [200.0], [0.5], [1e-3]])
    t = np.array([0.0, 3.0, 4.5, 11.0, 20.0])
    pos = a + b * t[:, None] + c * t[:, None] ** 2 + d * t[:, None] ** 3
    vel = b + 2 * c * t[:, None] + 3 * d * t[:, None] ** 2
    f = Flight("x", "X", t, pos, vel)
    q = np.array([1.0, 3.0, 7.3, 19.9])
    want = a + b * q[:, None] + c * q[:, None] ** 2 + d * q[:, None] ** 3
    np.testing.assert_allclose(positions_at(f, q), want, rtol=0, atol=1e-8)


# --------------------------------------------------------------------------------------------
# flights that cannot be flown


def test_flights_that_cannot_be_flown_are_reported_one_line_each(
    known: Scenario, tmp_path: Path
) -> None:
    table = tracks_of(known, sample_times(2.0))
    a = table[table.callsign == "DLH4AB"]
    t = a.timestamp - EPOCH

    def copy(callsign: str, icao: str) -> pd.DataFrame:
        return a.assign(callsign=callsign, icao24=icao)

    gap = copy("GAP1", "aa0001")[(t < 400) | (t > 400 + MAX_GAP_S + 40)]
    jump = copy("JUMP1", "aa0002")
    jump.loc[jump.index[100], "latitude"] += 0.3  # 33 km in 2 s
    high = copy("HIGH1", "aa0003").assign(altitude=a.altitude + 25_000.0)  # ~17 km
    climb = copy("CLIMB1", "aa0004")
    climb.loc[climb.index[200], "altitude"] += 3000.0  # 3000 ft in 2 s: 90 000 ft/min
    slow = copy("SLOW1", "aa0005").assign(
        timestamp=EPOCH + 2 * t, groundspeed=a.groundspeed / 2, vertical_rate=a.vertical_rate / 2
    )  # 390 km/h: below the type's Vmin (650 km/h)
    one = copy("ONE1", "aa0006").iloc[:1]
    empty = copy("EMPTY1", "aa0007").assign(altitude=np.nan)  # rows with no altitude: no points
    bad = pd.concat([gap, jump, high, climb, slow, one, empty])
    path = tmp_path / "mixed.csv"
    pd.concat([table, bad]).to_csv(path, index=False)
    out = tmp_path / "mixed.toml"
    r = from_tracks(str(path), "--out", str(out), "--origin", "47,8")
    assert r.exit_code == 0, r.output
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 7, lines
    why = {ln.split("flight ", 1)[1].split(":", 1)[0]: ln for ln in lines}
    assert all(ln.startswith(f"{path}: left out: flight ") for ln in lines)
    assert why["aa0001/GAP1"].endswith(
        "gap: no point for 102 s after 2023-11-14T22:19:59.200Z (limit 60 s)"
    )
    assert "JUMP1: implausible jump: " in why["aa0002/JUMP1"]
    assert why["aa0002/JUMP1"].endswith(
        " kt over the ground between 2023-11-14T22:16:37.200Z and 2023-11-14T22:16:39.200Z "
        "(limit 800 kt)"
    )
    assert why["aa0003/HIGH1"].endswith(
        "HIGH1: altitude 54528 ft at 2023-11-14T22:13:20Z outside the scenario's [0, 49213] ft"
    )
    assert "CLIMB1: implausible jump: " in why["aa0004/CLIMB1"]
    assert why["aa0004/CLIMB1"].endswith(
        " ft/min vertically between 2023-11-14T22:19:57.200Z and 2023-11-14T22:19:59.200Z "
        "(limit 15000 ft/min)"
    )
    assert (
        "SLOW1: no feasible plan: TW 1 -> TW 7: nominal speed 393 km/h outside [650, 910]"
        in (why["aa0005/SLOW1"])
    )
    assert "1 point(s)" in why["aa0006/ONE1"]
    assert "0 point(s)" in why["aa0007/EMPTY1"]
    assert "2 aircraft, 7 flight(s) left out" in r.stdout
    got = load_scenario(out)
    assert_same_tws(known, got, pos_m=1.0, t_s=0.5)  # the rest are written


def test_a_row_without_callsign_belongs_to_its_aircraft_if_it_has_one_callsign() -> None:
    from fleet.scenario.tracks import filled_callsigns

    table = pd.DataFrame(
        {
            "icao24": ["a1", "a1", "a1", "b2", "b2", "b2", "c3"],
            "callsign": ["EZY1", "", "EZY1", "SWR1", "", "SWR2", ""],
        }
    )
    got = filled_callsigns(table).tolist()
    assert got == ["EZY1", "EZY1", "EZY1", "SWR1", "", "SWR2", ""]  # b2: two, c3: none
    # the flights counted (the progress bar's total) are those of the filled callsigns: a1
    # once, b2 three times (SWR1, none, SWR2), c3 once; not the raw pairs (a1 twice)
    from fleet.scenario.tracks import flight_count

    assert flight_count(table) == 5
    assert len(table[["icao24", "callsign"]].drop_duplicates()) == 6


def test_a_callsign_flown_by_two_aircraft_gets_their_icao24(known: Scenario) -> None:
    table = tracks_of(known, sample_times(2.0)).assign(callsign="EZY 12")
    sc = parse_scenario(scenario_from_tracks(table, TracksSpec(source="t")).text, "x")
    assert [a.id for a in sc.aircraft] == ["EZY_12-4b0000", "EZY_12-4b0001"]


# --------------------------------------------------------------------------------------------
# bad files: one stderr line naming the file, the column and the reason; exit status 2


def _bad(tmp_path: Path, name: str, content: bytes | pd.DataFrame, *more: str) -> str:
    path = tmp_path / name
    if isinstance(content, bytes):
        path.write_bytes(content)
    elif name.endswith(".csv"):
        content.to_csv(path, index=False)
    else:
        content.to_parquet(path, index=False)
    r = from_tracks(str(path), "--out", str(tmp_path / "x.toml"), *more)
    assert r.exit_code == 2, r.output
    assert r.stdout == ""
    lines = r.stderr.splitlines()
    assert len(lines) == 1, lines
    assert lines[0].startswith(f"error: {path}: ")
    assert not (tmp_path / "x.toml").exists()
    return lines[0].split(f"{path}: ", 1)[1]


def test_bad_track_files_get_one_line_and_exit_status_2(known: Scenario, tmp_path: Path):
    good = tracks_of(known, sample_times(30.0))
    assert _bad(tmp_path, "t.json", b"{}").startswith("(file): unknown table format '.json'")
    assert _bad(tmp_path, "e.csv", b"").startswith("(file): empty")
    assert _bad(tmp_path, "b.csv", b'a,b\n1,"2\n').startswith("(file): not a valid CSV table")
    assert _bad(tmp_path, "p.parquet", b"PAR1 not really").startswith("(file): not a Parquet")
    assert _bad(tmp_path, "m.csv", good.drop(columns="track")).startswith("track: missing column")
    assert _bad(tmp_path, "m.parquet", good.drop(columns="icao24")).startswith("icao24: missing")
    assert _bad(tmp_path, "h.csv", good.iloc[:0]) == "(file): no rows"
    stamps = good.assign(timestamp=iso(good.timestamp))
    stamps.loc[5, "timestamp"] = "yesterday"
    assert _bad(tmp_path, "s.csv", stamps) == (
        "timestamp: row 6: 'yesterday' is neither an ISO 8601 time nor Unix seconds"
    )
    alt = good.astype({"altitude": object})
    alt.loc[3, "altitude"] = "FL350"
    assert _bad(tmp_path, "a.parquet", alt.astype({"altitude": str})) == (
        "altitude: row 4: 'FL350' is not a number"
    )
    lat = good.copy()
    lat.loc[2, "latitude"] = 91.0
    assert _bad(tmp_path, "l.csv", lat) == "latitude: row 3: 91 deg outside [-90, 90] deg"
    icao = good.astype({"icao24": object})
    icao.loc[7, "icao24"] = None
    assert _bad(tmp_path, "i.csv", icao).startswith("icao24: row 8: empty")
    assert _bad(tmp_path, "y.csv", good, "--types-from", "aircraft_type").startswith(
        "aircraft_type: missing column"
    )
    nowhere = good.assign(latitude=np.nan)
    assert _bad(tmp_path, "w.csv", nowhere) == "no row has a latitude and a longitude"
    missing = tmp_path / "nope.csv"
    r = from_tracks(str(missing), "--out", str(tmp_path / "x.toml"))
    assert r.exit_code == 2 and r.stderr == f"error: {missing}: (file): no such file\n"


def test_types_from_writes_openap_params_and_the_typed_scenario_flies(
    known: Scenario, tmp_path: Path
) -> None:
    """--types-from COLUMN: params = "openap:<TYPE>" (upper case) of the flight's first
    non-empty cell, planned with that type's limits; a flight with no type, or a type OpenAP
    does not know, is left out. The typed scenario flies."""
    from fleet.run.session import run

    table = tracks_of(known, sample_times(2.0)).rename(columns={"typecode": "ac_type"})
    table["ac_type"] = table["ac_type"].str.lower()  # a320, b738
    a = table[table.callsign == "DLH4AB"]
    untyped = a.assign(callsign="NOTYPE1", icao24="aa0010", ac_type=None)
    unknown = a.assign(callsign="ZZZ1", icao24="aa0011", ac_type="ZZZZ")
    path = tmp_path / "typed.csv"
    pd.concat([table, untyped, unknown]).to_csv(path, index=False)
    out = tmp_path / "typed.toml"
    r = from_tracks(str(path), "--out", str(out), "--origin", "47,8", "--types-from", "ac_type")
    assert r.exit_code == 0, r.output
    lines = r.stderr.splitlines()
    assert lines[0] == f"{path}: left out: flight aa0010/NOTYPE1: no type in column 'ac_type'"
    assert lines[1].startswith(
        f"{path}: left out: flight aa0011/ZZZ1: not a valid scenario aircraft: params: unknown "
        "OpenAP aircraft type 'ZZZZ' (known: "
    )
    assert "ZZZZ" in lines[1] and len(lines) == 2
    text = out.read_text()
    assert "--tw-every-s 300 --origin 47.0,8.0 --types-from ac_type` " in text  # the header
    assert text.count('params = "openap:A320"') == 1 and text.count('params = "openap:B738"') == 1
    sc = load_scenario(out)
    assert [(ac.id, ac.params_preset) for ac in sc.aircraft] == [
        ("DLH4AB", "openap:A320"),
        ("SWR12", "openap:B738"),
    ]
    assert_same_tws(known, sc, pos_m=1.0, t_s=0.5)
    for ac in sc.aircraft:  # the type's own limits, not the thesis preset's
        assert ac.params.v_min_ms < ac.speed_ms < ac.params.v_max_ms
        assert ac.params.wing_area_m2 < 200.0  # narrow-bodies (the A330 preset: 280 m^2)
        plan_aircraft(ac)
    recs = run(sc, steps=10)
    for rec in recs:
        assert rec.fallbacks == [] and np.abs(rec.xi).max() < 50.0, rec.aircraft_id


def test_the_fleet_command_exits_2_with_one_line(tmp_path: Path) -> None:
    """The installed entry point (not only click's runner): a bad track file, exit status 2."""
    import subprocess
    import sys

    bad = tmp_path / "bad.csv"
    bad.write_text("timestamp,icao24\n1,abc\n")
    r = subprocess.run(
        [sys.executable, "-m", "fleet", "scenario", "from-tracks", str(bad), "--out", "x.toml"],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=tmp_path,
    )
    assert r.returncode == 2, r.stderr
    assert r.stderr == (
        f"error: {bad}: callsign: missing column (the table has timestamp, icao24; needs "
        "timestamp, icao24, callsign, latitude, longitude, altitude, groundspeed, track, "
        "vertical_rate)\n"
    )


# --------------------------------------------------------------------------------------------
# one time base: t = 0 is one recorded time for every flight


def _reference(sc: Scenario, aid: str, times: np.ndarray) -> np.ndarray:
    ac = next(a for a in sc.aircraft if a.id == aid)
    return plan_aircraft(ac).reference(times)["position"]


def _offset(known: Scenario, offset_s: float) -> pd.DataFrame:
    """The known tracks with SWR12 recorded ``offset_s`` later."""
    table = tracks_of(known, sample_times(2.0))
    later = table.callsign == "SWR12"
    table.loc[later, "timestamp"] += offset_s
    return table


def test_the_recorded_timing_between_flights_is_kept(known: Scenario) -> None:
    """SWR12 recorded 60 s after DLH4AB: by default t = 0 is SWR12's start (both airborne
    over the first 300 s), DLH4AB starts at its recorded state 60 s into its flight, and each
    TW is at its recorded time minus that start: the two flights keep their 60 s offset."""
    r = scenario_from_tracks(_offset(known, 60.0), TracksSpec(source="t", origin=ORIGIN[:2]))
    assert r.rejected == []
    sc = parse_scenario(r.text, "x")
    dlh, swr = sc.aircraft
    assert [w.t_s for w in swr.tws] == [0.0, 300.0, 600.0, 900.0]  # recorded EPOCH + 60 + t
    assert [w.t_s for w in dlh.tws] == [0.0, 300.0, 600.0, 840.0]  # recorded EPOCH + 60 + t
    assert swr.tws[-1].t_s - dlh.tws[-1].t_s == 60.0  # both end 900 s after their own start
    want = _reference(known, "DLH4AB", np.array([60.0, 360.0, 660.0, 900.0]))
    got = np.array([w.position for w in dlh.tws])
    assert np.abs(got - want).max() < 1.0
    assert np.linalg.norm(np.subtract(dlh.initial.position_m, want[0])) < 1.0
    ref = plan_aircraft(known.aircraft[0]).reference(np.array([60.0]))["velocity"][0]
    assert np.linalg.norm(np.subtract(dlh.initial.velocity_ms, ref)) < 0.05
    want = _reference(known, "SWR12", np.array([0.0, 300.0, 600.0, 900.0]))
    assert np.abs(np.array([w.position for w in swr.tws]) - want).max() < 1.0
    assert "# t = 0 is the common start 2023-11-14T22:14:20Z (UTC; the most flights" in r.text


def test_start_utc_sets_the_common_start(known: Scenario, tmp_path: Path) -> None:
    """--start-utc T: t = 0 is T for every flight; a flight not airborne over [T, T + the TW
    spacing] is left out naming the start."""
    path = tmp_path / "offset.csv"
    _offset(known, 60.0).to_csv(path, index=False)
    out = tmp_path / "s.toml"
    args = ("--out", str(out), "--origin", "47,8")
    r = from_tracks(str(path), *args, "--start-utc", "2023-11-14T22:15:00Z")  # EPOCH + 100
    assert r.exit_code == 0, r.output
    assert r.stderr == ""
    sc = load_scenario(out)
    dlh, swr = sc.aircraft
    assert [w.t_s for w in dlh.tws] == [0.0, 300.0, 600.0, 800.0]
    assert [w.t_s for w in swr.tws] == [0.0, 300.0, 600.0, 860.0]
    got = np.array([w.position for w in dlh.tws])
    assert np.abs(got - _reference(known, "DLH4AB", np.array([100, 400, 700, 900.0]))).max() < 1
    got = np.array([w.position for w in swr.tws])
    assert np.abs(got - _reference(known, "SWR12", np.array([40, 340, 640, 900.0]))).max() < 1
    text = out.read_text()
    assert "--start-utc 2023-11-14T22:15:00Z` " in text
    assert "# t = 0 is the common start 2023-11-14T22:15:00Z (UTC; --start-utc)" in text
    # no zone: UTC; SWR12 starts 60 s later
    r = from_tracks(str(path), *args, "--start-utc", "2023-11-14T22:13:20")
    assert r.exit_code == 0, r.output
    assert r.stderr == (
        f"{path}: left out: flight 4b0001/SWR12: not airborne at the common start "
        "2023-11-14T22:13:20Z (recorded 2023-11-14T22:14:20Z to 2023-11-14T22:29:20Z; needs "
        "300 s from the start)\n"
    )
    assert [a.id for a in load_scenario(out).aircraft] == ["DLH4AB"]
    r = from_tracks(str(path), *args, "--start-utc", "yesterday")
    assert r.exit_code == 2 and "--start-utc" in r.stderr and "'yesterday'" in r.stderr


def test_when_no_flight_can_be_flown_each_reason_comes_before_the_error(
    known: Scenario, tmp_path: Path
) -> None:
    good = tracks_of(known, sample_times(2.0))
    slow = good.assign(
        timestamp=EPOCH + 3 * (good.timestamp - EPOCH),
        groundspeed=good.groundspeed / 3,
        vertical_rate=good.vertical_rate / 3,
    )  # 262 km/h: below Vmin (650 km/h)
    path = tmp_path / "n.csv"
    slow.to_csv(path, index=False)
    out = tmp_path / "n.toml"
    r = from_tracks(str(path), "--out", str(out), "--origin", "47,8")
    assert r.exit_code == 2 and r.stdout == ""
    lines = r.stderr.splitlines()
    assert len(lines) == 3, lines
    assert lines[0].startswith(
        f"{path}: left out: flight 4b0000/DLH4AB: no feasible plan: TW 1 -> "
    )
    assert "nominal speed 262 km/h outside [650, 910]" in lines[0]
    assert lines[1].startswith(f"{path}: left out: flight 4b0001/SWR12: no feasible plan: ")
    assert lines[2] == f"error: {path}: none of the 2 flight(s) can be flown"
    assert not out.exists()
    # none airborne at the start given: each named, then the error
    path = tmp_path / "late.csv"
    good.to_csv(path, index=False)
    r = from_tracks(str(path), "--out", str(out), "--start-utc", "2023-11-14T22:25:00Z")
    assert r.exit_code == 2
    lines = r.stderr.splitlines()
    assert len(lines) == 3 and lines[2].endswith("none of the 2 flight(s) can be flown")
    assert all("not airborne at the common start 2023-11-14T22:25:00Z" in ln for ln in lines[:2])
    assert not out.exists()


# --------------------------------------------------------------------------------------------
# the written file's wind


def _fast(known: Scenario, speed_kmh: float) -> Scenario:
    """The known scenario flown at ``speed_kmh`` (the same TWs, earlier)."""
    import copy

    doc = copy.deepcopy(KNOWN_DOC)
    for ac in doc["aircraft"]:
        ac["speed_kmh"] = speed_kmh
        ac["initial"]["vx_kmh"] *= speed_kmh / 780.0
        ac["initial"]["vy_kmh"] *= speed_kmh / 780.0
        for tw in ac["tws"]:
            tw["t_s"] *= 780.0 / speed_kmh
    doc["scenario"]["duration_s"] = 900.0 * 780.0 / speed_kmh
    return parse_scenario(tomli_w.dumps(doc), "fast.toml")


def test_a_flight_the_written_wind_makes_too_fast_is_left_out(
    known: Scenario, tmp_path: Path
) -> None:
    """At 880 km/h over the ground (Vmax 910 km/h), SWR12 flies west into the thesis jet: its
    ground velocity minus the written scenario's truth wind is a TAS above Vmax, which
    `fleet run` refuses. It is left out with that reason; the file written starts in its
    wind (the world `fleet run` builds from it)."""
    from fleet.world.plant import world_from_scenario

    fast = _fast(known, 880.0)
    path = tmp_path / "fast.csv"
    tracks_of(fast, sample_times(2.0, fast.duration_s)).to_csv(path, index=False)
    out = tmp_path / "fast.toml"
    r = from_tracks(str(path), "--out", str(out), "--origin", "47,8")
    assert r.exit_code == 0, r.output
    lines = r.stderr.splitlines()
    assert len(lines) == 1, lines
    assert lines[0].startswith(
        f"{path}: left out: flight 4b0001/SWR12: not valid in the written scenario's wind: "
        "initial.velocity_frame: the ground velocity minus the truth wind gives TAS "
    )
    assert lines[0].endswith("km/h, outside [Vmin, Vmax] = [650, 910] km/h (2.4)")
    assert float(lines[0].split("gives TAS ")[1].split(" ")[0]) > 910.0
    assert "1 aircraft, 1 flight(s) left out" in r.stdout
    sc = load_scenario(out)
    assert [a.id for a in sc.aircraft] == ["DLH4AB"]
    world_from_scenario(sc)  # fleet run's initial-state check passes
