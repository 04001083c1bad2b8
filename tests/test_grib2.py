"""GRIB2 forecasts: files built with ecCodes from analytic fields on a Lambert conformal (RAP-like,
grid-relative winds) and a regular latitude-longitude (GFS-like) grid, read, re-gridded and
sampled against the analytic field; the Omega conversion; the rotation; the scenario keys; the
probe command; and one clear line with exit status 2 for each kind of bad file."""

from __future__ import annotations

import dataclasses
import json
import re
import subprocess
import sys

import numpy as np
import pytest
from click.testing import CliRunner

from agents.atmosphere import altitude_from_pressure
from comms.geodetic import enu_to_geodetic, geodetic_to_enu
from fleet.cli import main
from fleet.scenario import ScenarioError, load_scenario, parse_scenario
from fleet.world.wind.build import build_truth_wind
from fleet.world.wind.grib2 import read_grib2
from fleet.world.wind.grid import WindGrid
from fleet.world.wind.probe import probe_wind
from fleet.world.wind.regrid import (
    CoverageError,
    Needs,
    lambert_cone_constant,
    lambert_rotation_rad,
    meridian_convergence_rad,
    regrid,
    rotate,
)
from tests.grib_files import (
    LEVELS_HPA,
    GribSpec,
    LatLonGrid,
    grid_points,
    grid_x_axis_angle,
    lambert_around,
    temperature_k,
    write_constant,
    write_grib2,
)

ORIGIN = (40.0, -100.0, 0.0)
NEEDS = Needs(ORIGIN, (2000.0, 9000.0), (0.0, 3600.0))
GRID = WindGrid.covering(-90e3, 90e3, -70e3, 80e3)


def _xy(lat, lon):
    p = geodetic_to_enu(np.ravel(lat), np.ravel(lon), np.zeros(np.size(lat)), ORIGIN)
    return p[:, 0].reshape(np.shape(lat)), p[:, 1].reshape(np.shape(lat))


def linear_wind(lat, lon, z, t):
    """Toward local east, north, up [m/s]: linear in the origin's ENU x, y, in z and in t."""
    x, y = _xy(lat, lon)
    east = 12.0 + 5e-5 * x - 3e-5 * y + 1e-3 * z + 1e-3 * t
    north = -4.0 + 2e-5 * x + 4e-5 * y + 5e-4 * z - 5e-4 * t
    up = 0.05 + 1e-7 * x - 2e-7 * y + 1e-6 * z
    return east, north, up


WAVE_M = 400e3  # the smooth field's wavelength
WAVE_MS = 15.0  # and amplitude


def smooth_wind(lat, lon, z, t):
    """A field with curvature: sinusoids of x and y (interpolation error ~ h^2/8 |f''|)."""
    x, y = _xy(lat, lon)
    k = 2 * np.pi / WAVE_M
    east = 10.0 + WAVE_MS * np.sin(k * x) * np.cos(k * y) + 1e-3 * z
    north = WAVE_MS * np.cos(k * x + 0.3) + 1e-4 * t
    up = 0.1 * np.sin(k * y)
    return east, north, up


def tilted_gh(p, x):
    """Level heights: (2.11) plus a tilt of 40 m per 100 km east (linear in x)."""
    return altitude_from_pressure(p) + 40.0 * x / 100e3


LAMBERT = lambert_around(ORIGIN[0], ORIGIN[1], 24)  # RAP's LoV 265 deg = -95: alpha ~ -2.1 deg
LATLON = LatLonGrid(42.0, 257.5, 17, 21)  # 0.25 deg, lat 38..42, lon -102.5..-97.5


def _write(tmp_path, name, spec):
    path = tmp_path / name
    write_grib2(str(path), spec, ORIGIN)
    return str(path)


def _sample_points(n=200, seed=0, grid=GRID):
    """Random points inside the grid at 2..9 km, as ENU (n, 3) and geodetic."""
    rng = np.random.default_rng(seed)
    pos = np.column_stack(
        [
            rng.uniform(grid.x_m[0], grid.x_m[-1], n),
            rng.uniform(grid.y_m[0], grid.y_m[-1], n),
            rng.uniform(2000.0, 9000.0, n),
        ]
    )
    lat, lon, alt = enu_to_geodetic(pos, ORIGIN)
    return pos, lat, lon, alt


def _local(fc, pos, lat, lon, t):
    """The forecast at ENU points turned to local east/north."""
    s = fc.sample(pos, t)
    e, n = rotate(s[:, 0], s[:, 1], -meridian_convergence_rad(lat, lon, ORIGIN))
    return e, n, s[:, 2]


# ---------------------------------------------------------------------------------------------
# rotation


def test_lambert_rotation_matches_the_grid_geometry_from_eccodes():
    """alpha = n (lon - LoV) against the direction of the grid's x axis computed from ecCodes'
    own latitudes and longitudes (RAP's LoV and standard parallel, and a secant cone)."""
    assert lambert_cone_constant(25.0, 25.0) == pytest.approx(np.sin(np.radians(25.0)))
    for grid in (LAMBERT, dataclasses.replace(LAMBERT, latin1=33.0, latin2=45.0, lov=262.5)):
        lat, lon = grid_points(grid)
        alpha = lambert_rotation_rad(lon, grid.lov, grid.latin1, grid.latin2)
        geometry = grid_x_axis_angle(lat, lon)
        assert np.abs(alpha).max() > np.radians(1.0)  # the test point is off the LoV meridian
        np.testing.assert_allclose(alpha[:, 1:-1], geometry[:, 1:-1], atol=1e-6)


def test_meridian_convergence_is_zero_on_the_origin_meridian_and_about_dlon_sin_lat():
    """East of the origin, local north leans toward the pole, west in the origin's frame:
    gamma ~ -dlon sin(lat)."""
    g = meridian_convergence_rad(np.array([40.0, 41.0, 40.0]), np.array([-100.0, -100.0, -98.0]),
                                 ORIGIN)  # fmt: skip
    assert g[0] == pytest.approx(0.0, abs=1e-12) and g[1] == pytest.approx(0.0, abs=1e-12)
    assert g[2] == pytest.approx(-np.radians(2.0) * np.sin(np.radians(40.0)), rel=0.01)


# ---------------------------------------------------------------------------------------------
# values against the analytic fields


@pytest.mark.parametrize(
    ("grid", "relative", "vertical", "gh"),
    [
        (LAMBERT, True, "omega", tilted_gh),  # RAP-like: grid-relative, Omega, gh
        (LATLON, False, "w", None),  # GFS-like: w in m/s, levels from (2.11)
    ],
    ids=["lambert", "latlon"],
)
def test_linear_field_is_reproduced_on_both_grids(tmp_path, grid, relative, vertical, gh):
    """A field linear in space and time is reproduced up to the rotation's curvature and the
    GRIB packing (< 2 mm/s); the vertical wind (from Omega by rho g, or w) to 1e-6 m/s."""
    spec = GribSpec(grid, linear_wind, vertical=vertical, grid_relative=relative, gh=gh)
    f = read_grib2(_write(tmp_path, "a.grib2", spec), "wind.grib2[0]")
    assert f.uv_relative_to_grid is relative and f.vertical_is_omega is (vertical == "omega")
    fc, members = regrid([f], GRID, NEEDS)
    assert members.shape == (1, 2, GRID.n_points, 3)
    np.testing.assert_array_equal(fc.times_s, [0.0, 3600.0])
    pos, lat, lon, alt = _sample_points()
    for t in (0.0, 1000.0, 3600.0):
        e, n, u = _local(fc, pos, lat, lon, t)
        te, tn, tu = linear_wind(lat, lon, alt, t)
        np.testing.assert_allclose(e, te, atol=2e-3)
        np.testing.assert_allclose(n, tn, atol=2e-3)
        np.testing.assert_allclose(u, tu, atol=1e-6)


def test_without_rotation_grid_relative_winds_would_be_wrong(tmp_path):
    """The grid-relative rotation matters: read as earth-relative, the Lambert winds are off by
    about |w| alpha (~0.5 m/s here), far beyond the tolerance above."""
    spec = GribSpec(LAMBERT, linear_wind, grid_relative=True, gh=tilted_gh)
    f = read_grib2(_write(tmp_path, "a.grib2", spec), "wind.grib2[0]")
    fc, _ = regrid([dataclasses.replace(f, uv_relative_to_grid=False)], GRID, NEEDS)
    pos, lat, lon, alt = _sample_points()
    e, n, _ = _local(fc, pos, lat, lon, 0.0)
    te, tn, _ = linear_wind(lat, lon, alt, 0.0)
    assert np.abs(n - tn).max() > 0.2


@pytest.mark.parametrize("grid", [LAMBERT, LATLON], ids=["lambert", "latlon"])
def test_smooth_field_within_the_interpolation_bound(tmp_path, grid):
    """A curved field: the error stays within the linear-interpolation bound h^2/8 |f''|
    (h the diagonal of the file's cell), and is not zero (the test sees interpolation)."""
    spec = GribSpec(grid, smooth_wind, grid_relative=grid is LAMBERT, gh=tilted_gh)
    f = read_grib2(_write(tmp_path, "a.grib2", spec), "wind.grib2[0]")
    fc, _ = regrid([f], GRID, NEEDS)
    pos, lat, lon, alt = _sample_points(400)
    e, n, u = _local(fc, pos, lat, lon, 600.0)
    te, tn, tu = smooth_wind(lat, lon, alt, 600.0)
    h = 13545.0 * np.sqrt(2) if grid is LAMBERT else np.hypot(27.8e3, 21.3e3)
    h += GRID.spacing_m * np.sqrt(2)  # the project's grid interpolates once more
    bound = h**2 / 8 * 2 * WAVE_MS * (2 * np.pi / WAVE_M) ** 2
    err = np.hypot(e - te, n - tn)
    assert 1e-3 < err.max() < bound
    np.testing.assert_allclose(u, tu, atol=0.1 * bound)


def test_omega_conversion_with_and_without_the_file_temperature(tmp_path):
    """w = -Omega / (rho g), rho = p / (R T): T from the file's t, else the (2.11) atmosphere;
    with t written by the analytic 2 K / 100 km gradient the two differ."""
    for temperature in (True, False):
        spec = GribSpec(LATLON, linear_wind, temperature=temperature)
        f = read_grib2(_write(tmp_path, f"t{temperature}.grib2", spec), "wind.grib2[0]")
        assert (f.temperature_k is not None) is temperature
        fc, _ = regrid([f], GRID, NEEDS)
        pos, lat, lon, alt = _sample_points()
        np.testing.assert_allclose(
            fc.sample(pos, 0.0)[:, 2], linear_wind(lat, lon, alt, 0.0)[2], atol=1e-6
        )
        # the Forecast keeps its invariant wz = -Omega / (rho g) on the project's grid
        p = np.tile(GRID.p_pa, GRID.nx * GRID.ny)
        rho = p / (287.05 * fc.temperature_k[0])
        np.testing.assert_allclose(fc.wind[0, :, 2], -fc.omega_pa_s[0] / (rho * 9.80665))


def test_omega_conversion_against_a_hand_computed_value(tmp_path):
    """Omega = -1 Pa/s at 500 hPa and 253 K (the file's t): rho = p / (R_dry T) =
    50000 / (287.05 * 253) = 0.688480 kg/m^3, w = -Omega / (rho g) = 1 / (0.688480 *
    9.80665) = +0.14811 m/s (rising air), computed here by hand, not by the project's
    functions; the project samples it at the 500 hPa level's altitude."""
    r_dry, g, p, temp, omega = 287.05, 9.80665, 50000.0, 253.0, -1.0
    rho = p / (r_dry * temp)
    w = -omega / (rho * g)
    assert rho == pytest.approx(0.688480, abs=1e-6) and w == pytest.approx(0.14811, abs=1e-5)
    path = str(tmp_path / "omega.grib2")
    write_constant(path, LATLON, {"u": 0.0, "v": 0.0, "w": omega, "t": temp})
    f = read_grib2(path, "wind.grib2[0]")
    assert f.vertical_is_omega and f.gh_m is None  # levels at (2.11) of their pressure
    fc, _ = regrid([f], GRID, NEEDS)
    iz = int(np.flatnonzero(GRID.p_pa == p)[0])  # 500 hPa is one of the project's levels
    z = GRID.z_m[iz]
    pts = np.array([[0.0, 0.0, z], [-60e3, 50e3, z], [70e3, -40e3, z]])
    for t in (0.0, 1800.0):
        np.testing.assert_allclose(fc.sample(pts, t), [[0.0, 0.0, w]] * 3, rtol=1e-9, atol=1e-12)
    # and by the probe command, through a scenario on that file
    path_sc = tmp_path / "s.toml"
    path_sc.write_text(_scenario_text('forecast = "grib2"\ngrib2 = ["omega.grib2"]')
                       .replace('preset = "thesis"', 'preset = "forecast-only"'))  # fmt: skip
    csv_path = _probes_csv(tmp_path, [40.0], [-100.0], [z], [100.0])
    out = tmp_path / "o.json"
    r = CliRunner().invoke(main, ["wind", str(path_sc), "--probe", csv_path, "--json", str(out)])
    assert r.exit_code == 0, r.output
    (probe,) = json.loads(out.read_text())["probes"]
    np.testing.assert_allclose(probe["forecast_ms"], [0.0, 0.0, w], rtol=1e-9, atol=1e-12)


def test_forecast_times_from_several_files_and_start_time(tmp_path):
    """One file per forecast hour (rap_f00, rap_f01, rap_f02), given out of order; t = 0 at
    the first valid time or at start_utc."""
    files = []
    for h in (2, 0, 1):
        spec = GribSpec(LAMBERT, linear_wind, steps_h=(h,), grid_relative=True, gh=tilted_gh)
        files.append(read_grib2(_write(tmp_path, f"rap_f0{h}.grib2", spec), f"k{h}"))
    fc, _ = regrid(files, GRID, NEEDS)
    np.testing.assert_array_equal(fc.times_s, [0.0, 3600.0, 7200.0])
    start = files[1].valid_s[0] + 1800.0  # t = 0 half an hour after the first valid time
    late = dataclasses.replace(NEEDS, start_s=start, times_s=(0.0, 3600.0))
    fc2, _ = regrid(files, GRID, late)
    np.testing.assert_array_equal(fc2.times_s, [-1800.0, 1800.0, 5400.0])
    pos, lat, lon, alt = _sample_points()
    np.testing.assert_allclose(fc2.sample(pos, 0.0), fc.sample(pos, 1800.0), atol=1e-12)


def test_ensemble_members_mean_and_deviations(tmp_path):
    """A GEFS-style file with perturbationNumber members: the forecast is their mean and the
    members keep their offsets from it."""
    offsets = {0: 0.0, 1: 2.0, 2: -1.0, 3: 3.0}
    spec = GribSpec(LATLON, linear_wind, members=tuple(offsets), member_offset_ms=offsets.get)
    f = read_grib2(_write(tmp_path, "gefs.grib2", spec), "wind.grib2[0]")
    assert f.members == (0, 1, 2, 3)
    fc, members = regrid([f], GRID, NEEDS)
    pos, lat, lon, alt = _sample_points()
    e, _, _ = _local(fc, pos, lat, lon, 0.0)
    np.testing.assert_allclose(e, linear_wind(lat, lon, alt, 0.0)[0] + 1.0, atol=2e-3)
    dev = members - members.mean(axis=0)
    # the offsets are toward local east, turned by the meridian convergence into the frame
    np.testing.assert_allclose(np.hypot(dev[..., 0], dev[..., 1]).max(axis=(1, 2)),
                               [1.0, 1.0, 2.0, 2.0], atol=1e-3)  # fmt: skip


# ---------------------------------------------------------------------------------------------
# coverage errors (pure)


def test_coverage_errors_name_the_file_and_what_is_missing(tmp_path):
    spec = GribSpec(LAMBERT, linear_wind, grid_relative=True, gh=tilted_gh)
    f = read_grib2(_write(tmp_path, "rap.grib2", spec), "wind.grib2[0]")
    far = WindGrid.covering(-400e3, 400e3, -50e3, 50e3)
    with pytest.raises(CoverageError, match="does not cover the airspace") as e:
        regrid([f], far, NEEDS)
    assert e.value.file.endswith("rap.grib2") and e.value.key == "wind.grib2[0]"
    with pytest.raises(CoverageError, match="does not cover the altitudes"):
        regrid([f], GRID, dataclasses.replace(NEEDS, altitudes_m=(500.0, 9000.0)))
    with pytest.raises(CoverageError, match="last valid time .* is before the run's end"):
        regrid([f], GRID, dataclasses.replace(NEEDS, times_s=(0.0, 3700.0)))
    with pytest.raises(CoverageError, match="first valid time .* is after the run's start"):
        regrid([f], GRID, dataclasses.replace(NEEDS, start_s=f.valid_s[0] - 60.0))


# ---------------------------------------------------------------------------------------------
# scenarios, the CLI


def _scenario_text(grib2: str, extra_wind: str = "", seed: int = 5) -> str:
    return f"""
[scenario]
name = "grib"
seed = {seed}
duration_s = 300
origin = {{ lat_deg = {ORIGIN[0]}, lon_deg = {ORIGIN[1]}, alt_m = 0.0 }}
[wind]
preset = "thesis"
margin_km = 20
{grib2}
{extra_wind}
[[aircraft]]
id = "A"
model = "complex"
params = "thesis-sim2"
speed_kmh = 850
initial = {{ x_km = -35, y_km = 0, z_km = 6, vx_kmh = 850, vy_kmh = 0, vz_kmh = 0 }}
tws = [
    {{ x_km = -35, y_km = 0, z_km = 6, t_s = 0 }},
    {{ x_km = 35.8, y_km = 0, z_km = 6, t_s = 300 }},
]
"""


def _grib_scenario(tmp_path, specs: dict[str, GribSpec], extra_wind: str = "") -> str:
    for name, spec in specs.items():
        _write(tmp_path, name, spec)
    files = ", ".join(f'"{n}"' for n in specs)
    text = _scenario_text(f'forecast = "grib2"\ngrib2 = [{files}]', extra_wind)
    path = tmp_path / "grib.toml"
    path.write_text(text)
    return str(path)


RAP_F00_F01 = {
    f"rap_f0{h}.grib2": GribSpec(
        LAMBERT, linear_wind, steps_h=(h,), grid_relative=True, gh=tilted_gh
    )
    for h in (0, 1)
}


def test_scenario_keys_paths_relative_to_the_file_and_start_utc(tmp_path):
    path = _grib_scenario(tmp_path, RAP_F00_F01, 'start_utc = "2026-12-15T00:00:00Z"')
    sc = load_scenario(path)
    assert sc.wind.forecast == "grib2"
    assert sc.wind.grib2 == (str(tmp_path / "rap_f00.grib2"), str(tmp_path / "rap_f01.grib2"))
    assert sc.wind.start_utc.isoformat() == "2026-12-15T00:00:00+00:00"
    synthetic = parse_scenario(_scenario_text(""))
    assert synthetic.wind.forecast == "synthetic" and synthetic.wind.grib2 == ()
    bad = [
        ('grib2 = ["a.grib2"]', "wind.grib2", 'need forecast = "grib2"'),
        ('forecast = "grib2"', "wind.grib2", "needs at least one GRIB2 file"),
        ('forecast = "grib2"\ngrib2 = ["a"]\nstart_utc = "tomorrow"', "wind.start_utc", "ISO"),
        (
            'forecast = "grib2"\ngrib2 = ["a"]\nstart_utc = "2026-12-15T00:00"',
            "wind.start_utc",
            "with its zone",
        ),  # fmt: skip
        ('forecast = "grib"', "wind.forecast", "unknown value"),
    ]
    for lines, key, reason in bad:
        with pytest.raises(ScenarioError, match=reason) as e:
            parse_scenario(_scenario_text(lines))
        assert e.value.key == key
    calm = _scenario_text('forecast = "grib2"\ngrib2 = ["a"]').replace('"thesis"', '"calm"')
    with pytest.raises(ScenarioError, match="has no forecast"):
        parse_scenario(calm)


def test_synthetic_only_wind_keys_are_refused_with_a_grib2_forecast(tmp_path):
    """jet_speed_kmh, jet_direction_deg and forecast_interval_s set the synthetic forecast:
    with forecast = "grib2" they would be silently ignored, so each is refused by name (even
    at its default value); the synthetic forecast keeps them."""
    grib = 'forecast = "grib2"\ngrib2 = ["a.grib2"]'
    for line in ("jet_speed_kmh = 80", "jet_direction_deg = 10", "forecast_interval_s = 3600"):
        with pytest.raises(ScenarioError, match="applies to the synthetic forecast only") as e:
            parse_scenario(_scenario_text(grib, line), source=str(tmp_path / "g.toml"))
        assert e.value.key == f"wind.{line.split()[0]}" and e.value.file == str(tmp_path / "g.toml")
        assert parse_scenario(_scenario_text("", line)).wind.forecast == "synthetic"
    path = _grib_scenario(tmp_path, RAP_F00_F01, "jet_speed_kmh = 80")
    out = tmp_path / "o.json"
    r = CliRunner().invoke(main, ["wind", path, "--json", str(out)])
    assert r.exit_code == 2 and not out.exists(), r.output
    (line,) = r.output.strip().splitlines()
    assert line.startswith(f"error: {path}: wind.jet_speed_kmh: applies to the synthetic "
                           'forecast only: with forecast = "grib2" the GRIB2 files are the '
                           "forecast"), line  # fmt: skip


def test_the_stochastic_part_goes_on_top_as_with_the_synthetic_forecast(tmp_path):
    """The truth wind of a GRIB2 scenario: its forecast is the file's, its stochastic field is
    the synthetic scenario's of the same seed, bit for bit (same grid, same stream)."""
    sc = load_scenario(_grib_scenario(tmp_path, RAP_F00_F01))
    truth = build_truth_wind(sc)
    synthetic = build_truth_wind(parse_scenario(_scenario_text("")))
    assert (truth.grid.x0_m, truth.grid.y0_m, truth.grid.nx, truth.grid.ny) == (
        synthetic.grid.x0_m, synthetic.grid.y0_m, synthetic.grid.nx, synthetic.grid.ny
    )  # fmt: skip
    np.testing.assert_array_equal(truth.grid.z_m, synthetic.grid.z_m)
    np.testing.assert_array_equal(truth.field.values, synthetic.field.values)
    pos, lat, lon, alt = _sample_points(grid=truth.grid)
    fc, st = truth.sample_parts(pos, 100.0)
    _, st_syn = synthetic.sample_parts(pos, 100.0)
    np.testing.assert_array_equal(st, st_syn)
    e, n, u = _local(truth.forecast, pos, lat, lon, 100.0)
    np.testing.assert_allclose(e, linear_wind(lat, lon, alt, 100.0)[0], atol=2e-3)


def _probes_csv(tmp_path, lat, lon, alt, t) -> str:
    rows = ["lat_deg,lon_deg,alt_m,t_s"] + [
        f"{float(a)!r},{float(b)!r},{float(c)!r},{float(d)!r}"
        for a, b, c, d in zip(lat, lon, alt, t, strict=True)
    ]
    path = tmp_path / "probes.csv"
    path.write_text("\n".join(rows) + "\n")
    return str(path)


def test_probe_command_grib2_equals_the_analytic_field(tmp_path):
    scenario = _grib_scenario(tmp_path, RAP_F00_F01)
    grid = build_truth_wind(load_scenario(scenario)).grid
    pos, lat, lon, alt = _sample_points(30, seed=3, grid=grid)
    t = np.sort(np.random.default_rng(4).uniform(0, 300, 30))[::-1]  # not in time order
    csv_path = _probes_csv(tmp_path, lat, lon, alt, t)
    out = tmp_path / "out" / "probes.json"
    r = CliRunner().invoke(main, ["wind", scenario, "--probe", csv_path, "--json", str(out)])
    assert r.exit_code == 0, r.output
    probes = json.loads(out.read_text())["probes"]
    assert len(probes) == 30 and set(probes[0]) == {
        "lat_deg", "lon_deg", "alt_m", "t_s", "forecast_ms", "truth_ms"
    }  # fmt: skip
    fc = np.array([p["forecast_ms"] for p in probes])
    tot = np.array([p["truth_ms"] for p in probes])
    te, tn, tu = linear_wind(lat, lon, alt, t)
    np.testing.assert_allclose(fc, np.column_stack([te, tn, tu]), atol=2e-3)
    # truth = forecast + the stochastic part of the scenario's seed, in the local frame
    truth = build_truth_wind(load_scenario(scenario))
    f_ref, t_ref = probe_wind(truth, ORIGIN, lat, lon, alt, t)
    np.testing.assert_allclose(tot, t_ref, atol=1e-12)
    np.testing.assert_allclose(fc, f_ref, atol=1e-12)
    assert 0.1 < np.abs(tot - fc).max() < 20.0  # the thesis' field: a few m/s


def test_probe_command_on_a_synthetic_scenario(tmp_path):
    """Same command, synthetic forecast: the forecast part is the synthetic forecast at the
    probe's ENU point, turned to local east/north."""
    lat, lon, alt, t = [45.46, 45.2], [9.19, 9.0], [6000.0, 4000.0], [0.0, 120.0]
    csv_path = _probes_csv(tmp_path, lat, lon, alt, t)
    out = tmp_path / "p.json"
    r = CliRunner().invoke(main, ["wind", "thesis-sim2", "--probe", csv_path, "--json", str(out)])
    assert r.exit_code == 0, r.output
    probes = json.loads(out.read_text())["probes"]
    from fleet.scenario import resolve_scenario_path

    sc = load_scenario(resolve_scenario_path("thesis-sim2"))
    truth = build_truth_wind(sc)
    pos = geodetic_to_enu(np.array(lat), np.array(lon), np.array(alt), (45.46, 9.19, 0.0))
    for i, p in enumerate(probes):
        s = truth.forecast.sample(pos[i : i + 1], t[i])[0]
        g = meridian_convergence_rad(np.array(lat[i]), np.array(lon[i]), (45.46, 9.19, 0.0))
        e, n = rotate(s[0], s[1], -g)
        np.testing.assert_allclose(p["forecast_ms"], [e, n, s[2]], atol=1e-9)
        assert p["truth_ms"] != p["forecast_ms"]
    assert probes[0]["forecast_ms"][:2] == pytest.approx(list(truth.forecast.sample(
        np.array([[0.0, 0.0, 6000.0]]), 0.0)[0, :2]), abs=1e-9)  # fmt: skip


def test_probe_csv_errors(tmp_path):
    scenario = _grib_scenario(tmp_path, RAP_F00_F01)
    out = str(tmp_path / "o.json")
    cases = [
        ("lat_deg,lon_deg,alt_m\n40,-100,6000\n", "missing column(s) t_s"),
        ("lat_deg,lon_deg,alt_m,t_s\n40,-100,high,0\n", "row 2.alt_m: must be a finite number"),
        ("lat_deg,lon_deg,alt_m,t_s\n40,-100,6000,-5\n", "row 2.t_s: must be within"),
    ]
    for text, message in cases:
        path = tmp_path / "bad.csv"
        path.write_text(text)
        r = CliRunner().invoke(main, ["wind", scenario, "--probe", str(path), "--json", out])
        assert r.exit_code == 2 and message in r.output, r.output
    r = CliRunner().invoke(main, ["wind", scenario, "--probe", str(path)])
    assert r.exit_code == 2 and "--probe needs --json OUT.json" in r.output


def _probe_refused(tmp_path, scenario: str, rows: list[str]) -> list[str]:
    """``fleet wind SCENARIO --probe`` on a CSV of a good probe then ``rows``: exit status 2,
    no OUT.json; the error's one line."""
    path = tmp_path / "probes.csv"
    path.write_text("\n".join(["lat_deg,lon_deg,alt_m,t_s", *rows]) + "\n")
    out = tmp_path / "out.json"
    r = CliRunner().invoke(main, ["wind", scenario, "--probe", str(path), "--json", str(out)])
    assert r.exit_code == 2, r.output
    assert not out.exists()
    lines = r.output.strip().splitlines()
    assert len(lines) == 1, r.output
    assert lines[0].startswith(f"error: {path}: row {len(rows) + 1}: "), lines[0]
    return lines


def test_probes_outside_the_grib2_grid_levels_or_valid_times_are_refused(tmp_path):
    """The wind grid spans x -65..65 km (the TWs +- 35.8 km plus 20 km margin, to 13 km
    cells), the files' levels 850..250 hPa (~1.5..10.4 km over the grid), their valid times
    0..3600 s: a probe beyond any of them is refused (it would read the edge value)."""
    scenario = _grib_scenario(tmp_path, RAP_F00_F01)
    truth = build_truth_wind(load_scenario(scenario))
    g, fc = truth.grid, truth.forecast
    assert (g.x_m[0], g.x_m[-1]) == (-65e3, 65e3)
    bottom, top = fc.z_span_m
    assert 1300.0 < bottom < 1600.0 and 10200.0 < top < 10500.0  # 850 and 250 hPa by (2.11)
    good = "40.0,-100.0,6000.0,3600.0"  # the last valid time is inside
    (far_lat, far_lon, _) = enu_to_geodetic(np.array([[80e3, 0.0, 0.0]]), ORIGIN)
    far = f"{float(far_lat[0])!r},{float(far_lon[0])!r},6000.0,0.0"
    cases = [
        ([far], "outside the wind grid's horizontal extent: the probe is at x 80.0 km"),
        (["39.0,-100.0,6000,0"], "y -111.0 km"),  # a degree south
        (["40.0,-100.0,12000,0"], "alt_m 12000.0 m is outside the altitudes the GRIB2 levels "
                                  f"cover over the wind grid: {bottom:.1f}..{top:.1f} m"),
        (["40.0,-100.0,1000,0"], "alt_m 1000.0 m is outside"),
        (["40.0,-100.0,6000,3600.5"], "t_s 3600.5 s is outside the GRIB2 files' valid times: "
                                      "0..3600 s"),
    ]  # fmt: skip
    for rows, message in cases:
        (line,) = _probe_refused(tmp_path, scenario, [good, *rows])
        assert message in line, line
    # start_utc half an hour in: the valid times are -1800..1800 s from t = 0
    late = _grib_scenario(tmp_path, RAP_F00_F01, 'start_utc = "2026-12-15T00:30:00Z"')
    (line,) = _probe_refused(tmp_path, late, ["40.0,-100.0,6000,0", "40.0,-100.0,6000,1801"])
    assert "t_s 1801 s is outside the GRIB2 files' valid times: -1800..1800 s" in line


def test_probes_outside_the_synthetic_grid_or_forecast_times_are_refused(tmp_path):
    """Synthetic forecast: the wind grid's box and levels (2.11), and its forecast times (the
    run's 1800 s to a whole forecast interval: 0..3600 s)."""
    from fleet.scenario import resolve_scenario_path

    scenario = str(resolve_scenario_path("thesis-sim2"))
    truth = build_truth_wind(load_scenario(scenario))
    g = truth.grid
    np.testing.assert_array_equal(truth.forecast.times_s, [0.0, 3600.0])
    good = "45.46,9.19,6000,3600"
    cases = [
        (["45.46,12.0,6000,0"], "outside the wind grid's horizontal extent"),
        (["45.46,9.19,20000,0"], "alt_m 20000.0 m is outside the wind grid's levels: "
                                 f"{g.z_m[0]:.1f}..{g.z_m[-1]:.1f} m"),
        (["45.46,9.19,0,0"], "alt_m 0.0 m is outside the wind grid's levels"),
        (["45.46,9.19,6000,3601"], "t_s 3601 s is outside the synthetic forecast's times: "
                                   "0..3600 s"),
    ]  # fmt: skip
    for rows, message in cases:
        (line,) = _probe_refused(tmp_path, scenario, [good, *rows])
        assert message in line, line
    # without a forecast in time (stochastic-only): the run's times, 0..1800 s
    text = open(scenario).read().replace('preset = "thesis"', 'preset = "stochastic-only"')
    (tmp_path / "st.toml").write_text(text)
    (line,) = _probe_refused(tmp_path, str(tmp_path / "st.toml"),
                             ["45.46,9.19,6000,1800", "45.46,9.19,6000,1900"])  # fmt: skip
    assert "t_s 1900 s is outside the run's times: 0..1800 s" in line


def _fleet_wind(path: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "fleet", "wind", path, "--json"],
        capture_output=True,
        text=True,
        check=False,
    )


@pytest.mark.parametrize(
    ("specs", "extra", "bad", "message"),
    [
        (  # the airspace: the file's grid lies west of the scenario
            {"a.grib2": GribSpec(LatLonGrid(42.0, 240.0, 17, 21), linear_wind)},
            "",
            "a.grib2",
            "does not cover the airspace",
        ),
        (  # the altitudes: levels 850..700 hPa only (up to ~3 km), the aircraft at 6 km
            {"a.grib2": GribSpec(LATLON, linear_wind, levels_hpa=(850, 700))},
            "",
            "a.grib2",
            "does not cover the altitudes",
        ),
        (  # the run's times: t = 0 at 00:59, the run lasts 300 s, the files end at 01:00
            RAP_F00_F01,
            'start_utc = "2026-12-15T00:59:00Z"',
            "rap_f01.grib2",
            "does not cover the run's times",
        ),
        (  # a missing variable
            {"a.grib2": GribSpec(LATLON, linear_wind, skip=("v",))},
            "",
            "a.grib2",
            "no isobaric v wind component",
        ),
        (  # no vertical velocity
            {"a.grib2": GribSpec(LATLON, linear_wind, vertical="none")},
            "",
            "a.grib2",
            "no isobaric vertical velocity",
        ),
    ],
    ids=["airspace", "altitudes", "times", "variable", "vertical"],
)
def test_bad_files_one_line_and_exit_status_2(tmp_path, specs, extra, bad, message):
    r = _fleet_wind(_grib_scenario(tmp_path, specs, extra))
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], r.stderr
    assert lines[0].startswith(f"error: {tmp_path / bad}: wind.grib2[")


def test_non_grib_and_missing_files_one_line_and_exit_status_2(tmp_path):
    (tmp_path / "notes.grib2").write_text("this is not a GRIB file\n")
    (tmp_path / "cut.grib2").write_bytes(b"GRIB\x00\x00\x00\x02" + b"\x00" * 20)
    for name, message in [
        ("notes.grib2", "not a GRIB file"),
        ("cut.grib2", "not a readable GRIB file"),
        ("missing.grib2", "cannot read"),
    ]:
        text = _scenario_text(f'forecast = "grib2"\ngrib2 = ["{name}"]')
        path = tmp_path / "s.toml"
        path.write_text(text)
        r = _fleet_wind(str(path))
        assert r.returncode == 2, r.stderr
        lines = r.stderr.strip().splitlines()
        assert len(lines) == 1 and message in lines[0], r.stderr
        assert lines[0].startswith(f"error: {tmp_path / name}: wind.grib2[0]: ")


def test_wind_json_flag_still_prints_the_statistics_for_a_grib2_scenario(tmp_path):
    r = CliRunner().invoke(main, ["wind", _grib_scenario(tmp_path, RAP_F00_F01), "--json",
                                  "--t-s", "0,100"])  # fmt: skip
    assert r.exit_code == 0, r.output
    data = json.loads(r.stdout)
    assert [t["t_s"] for t in data["times"]] == [0.0, 100.0]
    # at 6 km, x = y = 0: 12 + 6 = 18 m/s east, -4 + 3 = -1 m/s north (km/h in the statistics)
    assert 40.0 < data["times"][0]["forecast_speed_mean_kmh"] < 90.0


def test_variables_on_other_level_sets_are_read_on_their_common_levels(tmp_path):
    """t on more levels than u, v, w (one dataset cannot hold them: one pass per variable):
    the levels common to all are kept, and t is right on them."""
    a = _write(tmp_path, "a.grib2", GribSpec(LATLON, linear_wind, temperature=False))
    more = GribSpec(LATLON, linear_wind, levels_hpa=(900, 850, 700, 600, 500, 300, 250),
                    skip=("u", "v", "w"))  # fmt: skip
    b = _write(tmp_path, "b.grib2", more)
    both = tmp_path / "both.grib2"
    both.write_bytes(open(a, "rb").read() + open(b, "rb").read())
    f = read_grib2(str(both), "wind.grib2[0]")
    np.testing.assert_array_equal(f.p_pa, np.array(LEVELS_HPA) * 100.0)
    assert f.temperature_k is not None and f.temperature_k.shape == f.u.shape
    lat, lon = grid_points(LATLON)
    x, _ = _xy(lat, lon)
    np.testing.assert_allclose(f.temperature_k[0, 0, 2], temperature_k(50000.0, x), atol=1e-3)


# ---------------------------------------------------------------------------------------------
# ensembles: the members as the MPC's scenarios

OFFSETS = {0: 0.0, 1: 2.0, 2: -1.0, 3: 3.0}  # m/s toward local east, per perturbationNumber
GEFS = {"gefs.grib2": GribSpec(LATLON, linear_wind, members=tuple(OFFSETS),
                               member_offset_ms=OFFSETS.get)}  # fmt: skip


def _ensemble_scenario(tmp_path, specs=GEFS):
    path = _grib_scenario(tmp_path, specs)
    text = open(path).read() + '[aircraft.controller]\nwind_model = "ensemble"\n'
    (tmp_path / "ens.toml").write_text(text)
    return str(tmp_path / "ens.toml")


def test_member_deviations_along_a_path(tmp_path):
    """Forecast.member_deviations: each member minus the mean, at each point at its time."""
    f = read_grib2(_write(tmp_path, "gefs.grib2", GEFS["gefs.grib2"]), "wind.grib2[0]")
    fc, members = regrid([f], GRID, NEEDS)
    pos, lat, lon, _ = _sample_points(20)
    t = np.linspace(0.0, 3600.0, 20)
    dev = fc.member_deviations(pos, t)
    assert dev.shape == (4, 20, 3)
    g = meridian_convergence_rad(lat, lon, ORIGIN)
    for k, off in enumerate(OFFSETS.values()):
        e, n = rotate(dev[k, :, 0], dev[k, :, 1], -g)  # to local east/north
        np.testing.assert_allclose(e, off - 1.0, atol=1e-3)
        np.testing.assert_allclose(n, 0.0, atol=1e-3)
    np.testing.assert_allclose(dev[..., 2], 0.0, atol=1e-9)
    np.testing.assert_allclose(dev.sum(axis=0), 0.0, atol=1e-9)


def test_ensemble_wind_model_uses_the_members_as_scenarios(tmp_path):
    """wind_model = "ensemble": the agent's scenarios are the forecast plus each member's
    deviation along the predicted path (4 members, 4 scenarios); a short closed loop flies
    within the limits."""
    from fleet.analysis.summary import summary
    from fleet.run.agents import ensemble_of, make_agent
    from fleet.run.session import run_single
    from fleet.scenario.planning import plan_aircraft

    sc = load_scenario(_ensemble_scenario(tmp_path))
    assert sc.aircraft[0].controller.wind_model == "ensemble"
    fc = build_truth_wind(sc).forecast
    agent = make_agent(sc, sc.aircraft[0], plan_aircraft(sc.aircraft[0]), fc.box_means,
                       ensemble_of(fc))  # fmt: skip
    ac = sc.aircraft[0]
    state = np.array([*ac.initial.position_m, ac.speed_ms, 0.0, 0.0, ac.params.mass_kg])
    wf = agent.forecast_model(state, 0.0)
    winds = agent._winds(wf, state, 0.0)
    assert winds.shape == (4, agent.m, 3)
    np.testing.assert_allclose(winds - wf[None], fc.member_deviations(
        agent._future_positions(state), agent.ts * np.arange(agent.m)), atol=1e-12)  # fmt: skip
    s = summary(sc, run_single(sc, steps=30))["aircraft"][0]
    assert max(s["limit_ratio_max"].values()) <= 1 + 1e-9 and s["fallbacks"] == 0


def test_an_ensemble_run_records_the_members_as_its_scenario_count(tmp_path):
    """`fleet run` of an ensemble scenario: the MPC solves with one scenario per member (4),
    and that is what the log's Plan and each step's control message, summary.json and the
    printed table say (not the 59 of (5.21) for epsilon = 0.1)."""
    from fleet.run.agents import scenario_count, scenarios_used
    from logs.reader import read_run

    sc = load_scenario(_ensemble_scenario(tmp_path))
    assert scenario_count(sc.aircraft[0]) == 59  # what the Plan used to record
    fc = build_truth_wind(sc).forecast
    assert scenarios_used(sc.aircraft[0], fc) == 4
    out = tmp_path / "out"
    r = CliRunner().invoke(
        main, ["run", _ensemble_scenario(tmp_path), "--out", str(out), "--steps", "4", "--quiet"]
    )
    assert r.exit_code == 0, r.output
    assert re.search(r"scenarios N +4$", r.output, re.M), r.output
    s = json.loads((out / "summary.json").read_text())["aircraft"][0]
    assert s["n_scenarios"] == 4
    log = read_run(str(next(out.glob("*.mcap"))))
    a = log.aircraft["A"]
    assert a.plan.n_scenarios == 4
    np.testing.assert_array_equal(a.n_scenarios, [4, 4, 4, 4])  # what each step solved with
    # the synthetic scenario keeps its N
    synthetic = parse_scenario(_scenario_text(""))
    assert scenarios_used(synthetic.aircraft[0], build_truth_wind(synthetic).forecast) == 59
    # and a controller that ignores the wind (Sim 3) solves with the forecast alone
    from fleet.scenario import resolve_scenario_path

    sim3 = load_scenario(resolve_scenario_path("thesis-sim3")).aircraft[0]
    assert (sim3.controller.program, scenarios_used(sim3, None)) == ("no-wind", 1)


def test_ensemble_wind_model_needs_members(tmp_path):
    with pytest.raises(ScenarioError, match='"ensemble" needs a GRIB2 forecast'):
        parse_scenario(_scenario_text("") + '[aircraft.controller]\nwind_model = "ensemble"\n')
    path = _ensemble_scenario(tmp_path, RAP_F00_F01)
    r = _fleet_wind(path)
    assert r.returncode == 2 and "no ensemble members (perturbationNumber)" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


def test_the_agent_processes_copy_keeps_the_grib2_files(tmp_path):
    """--mode processes writes the scenario's text to its work folder: the copy names the
    same GRIB2 files (absolute), so the agent processes read the forecast the world reads."""
    from fleet.run.processes import _portable_text

    sc = load_scenario(_grib_scenario(tmp_path, RAP_F00_F01))
    other = tmp_path / "work"
    other.mkdir()
    (other / "scenario.toml").write_text(_portable_text(sc))
    copy = load_scenario(other / "scenario.toml")
    assert copy.wind == sc.wind and copy.aircraft == sc.aircraft
    synthetic = parse_scenario(_scenario_text(""))
    assert _portable_text(synthetic) == synthetic.text


@pytest.mark.slow
def test_processes_mode_flies_a_grib2_ensemble_scenario(tmp_path):
    """The agent process reads the files too, and its agent uses the members."""
    out = tmp_path / "out"
    r = subprocess.run(
        [sys.executable, "-m", "fleet", "run", _ensemble_scenario(tmp_path), "--out", str(out),
         "--steps", "10", "--mode", "processes", "--quiet"],
        capture_output=True, text=True, check=False,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    s = json.loads((out / "summary.json").read_text())["aircraft"][0]
    assert s["fallbacks"] == 0


def test_wind_json_with_a_path_writes_the_statistics_there(tmp_path):
    out = tmp_path / "stats" / "wind.json"
    r = CliRunner().invoke(main, ["wind", "thesis-sim2", "--t-s", "0,300", "--json", str(out)])
    assert r.exit_code == 0, r.output
    data = json.loads(out.read_text())
    assert data["grid"]["nz"] == 37 and [t["t_s"] for t in data["times"]] == [0.0, 300.0]
    assert "k(z)" in r.stdout  # the table still goes to stdout
