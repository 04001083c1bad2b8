"""Scenario files: shipped scenarios carry the thesis numbers (Sec. 4.5, Table 4.1; Sec. 5.5)
in SI, defaults and overrides behave, and every malformed file fails with one precise line."""

from __future__ import annotations

import math
import pickle
import typing
from pathlib import Path

import numpy as np
import pytest

from agents.params import PRESETS
from agents.units import M_PER_FT as FT
from agents.units import MS_PER_KMH as KMH
from fleet.scenario import (
    ScenarioError,
    load_scenario,
    parse_scenario,
    resolve_scenario_path,
    shipped_scenarios,
)
from fleet.scenario import files as sc

MALFORMED = Path(__file__).parent / "malformed"
MALFORMED_FILES = sorted(MALFORMED.glob("*.toml"))

SHIPPED = [
    "thesis-sim1",
    "thesis-sim2",
    "thesis-sim3",
    "table41a",
    "table41b",
    "table41c",
    "table41c-shortest",
    "thesis-mass",
]

# Table 4.1 of the thesis: (x km, y km, z km, t s)
TABLE41 = {
    "a": [(-40, 0, 3, 0), (0, 0, 4, 180), (40, 60, 5, 500), (60, -20, 5, 950),
          (100, 0, 4, 1150), (140, 0, 4, 1340), (140, 40, 3, 1520), (140, 60, 3, 1620),
          (100, 80, 4, 1820)],
    "b": [(-40, 0, 3, 0), (0, 0, 4, 170), (40, 60, 5, 500), (60, -20, 5, 930),
          (100, 0, 4, 1115), (140, 0, 4, 1350), (140, 40, 3, 1515), (140, 60, 3, 1600),
          (100, 80, 4, 1820)],
    "c": [(-60, -60, 6, 0), (-40, -30, 5, 160), (0, -30, 4, 350), (-15, 0, 5, 520),
          (20, 0, 5, 720), (40, 20, 4, 840), (60, 40, 4, 960), (30, 70, 4, 1170),
          (40, 100, 5, 1340), (80, 60, 4, 1600), (70, 20, 3, 1780), (60, -20, 2, 1960)],
}  # fmt: skip
# TW 10 of Table 4.1(c): the extracted text reads (60, 80) km, but that is 60.8 km from TW 11,
# which 180 s at the constant 850 km/h the thesis reports cannot cover (42.5 km); (80, 60) fits
# every leg and the x range of Fig. 4.6. tests/test_trajectory.py pins the consequence.

MINIMAL = """
[scenario]
name = "minimal"
seed = 3
duration_s = 100

[[aircraft]]
id = "A"
model = "complex"
params = "thesis-sim2"
speed_kmh = 850
initial = { x_km = 0, y_km = 0, z_km = 10, vx_kmh = 800, vy_kmh = 0, vz_kmh = 0 }
tws = [ { x_km = 0, y_km = 0, z_km = 10, t_s = 0 }, { x_km = 20, y_km = 0, z_km = 10, t_s = 90 } ]
"""


def _with_aircraft_keys(extra: str) -> str:
    return MINIMAL.replace("speed_kmh = 850\n", f"speed_kmh = 850\n{extra}\n")


def _tws(s: sc.Scenario) -> list[tuple[float, float, float, float]]:
    return [(w.x_m / 1e3, w.y_m / 1e3, w.z_m / 1e3, w.t_s) for w in s.aircraft[0].tws]


# ---------------------------------------------------------------------------------------------
# shipped scenarios


def test_shipped_list() -> None:
    assert sorted(shipped_scenarios()) == sorted(SHIPPED)


@pytest.mark.parametrize("name", SHIPPED)
def test_every_shipped_scenario_loads(name: str) -> None:
    path = resolve_scenario_path(name)
    assert path == resolve_scenario_path(f"{name}.toml")
    s = load_scenario(path)
    assert s.name == name
    assert s.text == path.read_text(encoding="utf-8")
    assert s.source == str(path)
    assert len(s.aircraft) == 1
    a = s.aircraft[0]
    assert a.params.model == a.model
    assert a.tws[0].t_s == 0.0
    head = s.text.split("[scenario]")[0]
    assert "Sec." in head  # says what it reproduces
    assert "t in s, distances in m, z in km inside" in head
    assert "k(z) = z/3 + 5, wind std in km/h" in head


def test_thesis_sim2_in_si() -> None:
    s = load_scenario(resolve_scenario_path("thesis-sim2"))
    assert (s.seed, s.duration_s) == (7, 1800.0)
    assert s.duration_s / s.aircraft[0].controller.ts_s == 900  # 900 steps, Sec. 5.5.3
    assert (s.origin.lat_deg, s.origin.lon_deg, s.origin.alt_m) == (45.46, 9.19, 0.0)
    assert s.wind.preset == "thesis"
    a = s.aircraft[0]
    assert a.id == "AC1" and a.model == "complex" and a.params_preset == "thesis-sim2"
    assert a.initial.position_m == (-60000.0, -60000.0, 6000.0)
    assert a.initial.velocity_ms == pytest.approx((600 / 3.6, 600 / 3.6, 0.0), rel=1e-15)
    assert a.initial.heading_rad == pytest.approx(math.pi / 4)
    assert a.initial.path_angle_rad == 0.0
    assert a.speed_ms == pytest.approx(850 / 3.6)
    c = a.controller
    assert (c.ts_s, c.horizon, c.program) == (2.0, 20, "componentwise")
    assert (c.epsilon, c.beta, c.scenarios) == (0.1, 1e-6, "receding")
    assert (c.wind_model, c.ar_order, c.forgetting) == ("ar-rls", 3, 0.992)
    assert len(a.tws) == 12
    assert a.tws[11].t_s == 1960.0
    np.testing.assert_array_equal(a.tws[11].position, [60000.0, -20000.0, 2000.0])
    assert _tws(s) == [tuple(map(float, w)) for w in TABLE41["c"]]
    p = a.params
    assert p.v_max_ms == pytest.approx(910 / 3.6) and p.v_min_ms == pytest.approx(650 / 3.6)
    assert (p.cd, p.cl, p.b1, p.b2, p.a) == (0.026, 0.24, 12.6, 377.0, 59.0)
    assert p.mass_kg == 150e3 and p.wing_area_m2 == 280.0
    assert p.thrust_max_n == 552e3 and p.thrust_min_n == pytest.approx(552e3 / 200)
    assert p.phi_max_rad == pytest.approx(math.radians(40))
    assert (p.gamma_min_rad, p.gamma_max_rad) == pytest.approx((math.radians(-3), math.radians(5)))
    assert a.dref == "timed" and a.turn_radius_m is None and a.vertical_radius_m is None


def test_thesis_sim1() -> None:
    s = load_scenario(resolve_scenario_path("thesis-sim1"))
    a = s.aircraft[0]
    assert a.model == "simple" and a.params.model == "simple"
    assert a.initial.position_m == (-40000.0, 0.0, 3000.0)
    # x0 = [-40, 0, 3, 601, 601, 0]: 601 sqrt(2) ~ 850 km/h = V
    assert abs(a.initial.speed_ms / KMH - 850.0) < 1.0
    assert a.params.v_min_ms == pytest.approx(600 * KMH)
    assert a.params.v_max_ms == pytest.approx(900 * KMH)
    c = a.controller
    assert (c.ts_s, c.horizon, c.program, c.scenarios) == (5.0, 12, "two-norm", "finite-horizon")
    assert (c.epsilon, c.beta, c.wind_model, c.ar_order, c.forgetting) == (
        0.1, 1e-6, "ar-rls", 3, 0.992,
    )  # fmt: skip
    assert s.duration_s == 1820.0
    assert _tws(s) == [tuple(map(float, w)) for w in TABLE41["b"]]


def test_thesis_sim3_ignores_wind_in_mpc_only() -> None:
    s2 = load_scenario(resolve_scenario_path("thesis-sim2"))
    s3 = load_scenario(resolve_scenario_path("thesis-sim3"))
    c3 = s3.aircraft[0].controller
    assert (c3.program, c3.wind_model) == ("no-wind", "none")
    assert s3.wind == s2.wind and s3.wind.preset == "thesis"
    assert s3.seed == s2.seed  # "the same ... actual wind disturbance realization", Sec. 5.5.3
    a2, a3 = s2.aircraft[0], s3.aircraft[0]
    assert (a3.initial, a3.tws, a3.params) == (a2.initial, a2.tws, a2.params)
    assert (c3.ts_s, c3.horizon) == (a2.controller.ts_s, a2.controller.horizon)


@pytest.mark.parametrize(
    ("name", "table", "model", "dref"),
    [
        ("table41a", "a", "simple", "timed"),
        ("table41b", "b", "simple", "timed"),
        ("table41c", "c", "complex", "timed"),
        ("table41c-shortest", "c", "complex", "shortest"),
    ],
)
def test_table41(name: str, table: str, model: str, dref: str) -> None:
    s = load_scenario(resolve_scenario_path(name))
    a = s.aircraft[0]
    assert _tws(s) == [tuple(map(float, w)) for w in TABLE41[table]]
    assert (a.model, a.dref) == (model, dref)
    assert a.turn_radius_m == 8000.0 and a.vertical_radius_m == 41000.0
    assert a.speed_ms == pytest.approx(850 * KMH)
    assert s.duration_s == a.tws[-1].t_s
    # at TW 1, flying horizontally toward TW 2 at 850 km/h
    assert a.initial.position_m == tuple(a.tws[0].position)
    vx, vy, vz = a.initial.velocity_ms
    assert vz == 0.0 and math.hypot(vx, vy) == pytest.approx(850 * KMH, rel=1e-12)
    d = a.tws[1].position - a.tws[0].position
    assert a.initial.heading_rad == pytest.approx(math.atan2(d[1], d[0]) % (2 * math.pi))
    assert a.params.v_min_ms <= a.initial.speed_ms <= a.params.v_max_ms


# ---------------------------------------------------------------------------------------------
# defaults, overrides, units


def test_defaults_fill_in() -> None:
    s = parse_scenario(MINIMAL)
    assert s.source == "<string>" and s.text == MINIMAL
    assert (s.origin.lat_deg, s.origin.lon_deg, s.origin.alt_m) == (0.0, 0.0, 0.0)
    assert s.wind == sc.WindConfig(
        preset="thesis",
        step_s=5.0,
        margin_m=50e3,
        forecast_interval_s=3600.0,
        jet_speed_ms=None,
        jet_direction_rad=None,
        stochastic_scale=1.0,
    )
    assert s.world == sc.WorldConfig(
        substeps=10, hold="inputs", position_noise_m=0.0, velocity_noise_ms=0.0
    )
    a = s.aircraft[0]
    assert a.controller == sc.ControllerConfig(
        ts_s=2.0,
        horizon=20,
        program="componentwise",
        epsilon=0.1,
        beta=1e-6,
        scenarios="receding",
        wind_model="ar-rls",
        ar_order=3,
        forgetting=0.992,
    )
    assert a.dref == "timed" and a.turn_radius_m is None and a.vertical_radius_m is None
    assert a.params == PRESETS["thesis-sim2"]
    w = a.tws[0]
    assert (w.half_width_m, w.half_height_m, w.time_tol_s) == (1000.0, 150.0, 10.0)
    assert a.controller.avoidance == "none"
    assert s.separation == sc.SeparationConfig(h_nm=5.0, v_ft=1000.0, lookahead_s=300.0)


def test_optional_tables_converted_to_si() -> None:
    text = MINIMAL.replace(
        "[[aircraft]]",
        """[wind]
preset = "stochastic-only"
step_s = 2.5
margin_km = 20
forecast_interval_s = 1800
jet_speed_kmh = 180
jet_direction_deg = 90
stochastic_scale = 0.5

[world]
substeps = 20
position_noise_m = 3
velocity_noise_ms = 0.5

[[aircraft]]""",
    ).replace(
        "t_s = 90 }",
        "t_s = 90, half_width_m = 500, half_height_m = 60.5, time_tol_s = 0 }",
    )
    text += '\n[aircraft.controller]\nscenarios = 100\nprogram = "multi-chance"\n'
    s = parse_scenario(text)
    w = s.wind
    assert (w.preset, w.step_s, w.margin_m, w.forecast_interval_s) == (
        "stochastic-only", 2.5, 20e3, 1800.0,
    )  # fmt: skip
    assert w.jet_speed_ms == pytest.approx(50.0)
    assert w.jet_direction_rad == pytest.approx(math.pi / 2)
    assert w.stochastic_scale == 0.5
    assert s.world == sc.WorldConfig(
        substeps=20, hold="inputs", position_noise_m=3.0, velocity_noise_ms=0.5
    )
    tw = s.aircraft[0].tws[1]
    assert (tw.half_width_m, tw.half_height_m, tw.time_tol_s) == (500.0, 60.5, 0.0)
    c = s.aircraft[0].controller
    assert c.scenarios == 100 and isinstance(c.scenarios, int) and c.program == "multi-chance"
    assert c.ts_s == 2.0  # the rest of the table keeps its defaults


def test_mass_override_changes_only_mass() -> None:
    base = parse_scenario(MINIMAL).aircraft[0].params
    p = parse_scenario(_with_aircraft_keys("mass_kg = 160000")).aircraft[0].params
    assert p.mass_kg == 160000.0
    assert p == base.replace(mass_kg=160000.0)


def test_every_override_with_unit_conversion() -> None:
    extra = """mass_kg = 120000
wing_area_m2 = 361.6
eta_kg_per_ns = 1.7e-5
cd0 = 0.02
cd2 = 0.05
cd = 0.03
cl = 0.3
b1 = 10
b2 = 300
a = 50
v_min_kmh = 500
v_max_kmh = 950
a_l_fts2 = 3
a_n_fts2 = 6
thrust_min_kn = 2
thrust_max_kn = 600
phi_max_deg = 30
gamma_min_deg = -4
gamma_max_deg = 6"""
    p = parse_scenario(_with_aircraft_keys(extra)).aircraft[0].params
    expected = PRESETS["thesis-sim2"].replace(
        mass_kg=120000.0,
        wing_area_m2=361.6,
        eta_kg_per_ns=1.7e-5,
        cd0=0.02,
        cd2=0.05,
        cd=0.03,
        cl=0.3,
        b1=10.0,
        b2=300.0,
        a=50.0,
        v_min_ms=500 * KMH,
        v_max_ms=950 * KMH,
        a_l_ms2=3 * FT,
        a_n_ms2=6 * FT,
        thrust_min_n=2e3,
        thrust_max_n=600e3,
        phi_max_rad=math.radians(30),
        gamma_min_rad=math.radians(-4),
        gamma_max_rad=math.radians(6),
    )
    assert p == expected


def test_params_model_follows_aircraft_model() -> None:
    text = MINIMAL.replace('model = "complex"', 'model = "simple"')
    a = parse_scenario(text).aircraft[0]
    assert a.model == "simple" and a.params.model == "simple"
    assert a.params == PRESETS["thesis-sim2"].replace(model="simple")


def test_overridden_vmax_admits_faster_initial_state() -> None:
    text = _with_aircraft_keys("v_max_kmh = 1000").replace("vx_kmh = 800", "vx_kmh = 950")
    a = parse_scenario(text).aircraft[0]
    assert a.initial.speed_ms == pytest.approx(950 * KMH)
    with pytest.raises(ScenarioError) as e:
        parse_scenario(MINIMAL.replace("vx_kmh = 800", "vx_kmh = 950"))
    assert e.value.key == "aircraft[0].initial"
    assert "950 km/h" in e.value.reason and "[650, 910] km/h" in e.value.reason


def test_initial_state_angles() -> None:
    st = sc.InitialState(position_m=(0.0, 0.0, 0.0), velocity_ms=(0.0, -200.0, 10.0))
    assert st.heading_rad == pytest.approx(1.5 * math.pi)  # from x, counter-clockwise
    assert st.speed_ms == pytest.approx(math.hypot(200.0, 10.0))
    assert st.path_angle_rad == pytest.approx(math.asin(10.0 / st.speed_ms))


def test_int_accepted_for_float_and_ints_stay_ints() -> None:
    s = parse_scenario(MINIMAL)
    assert isinstance(s.duration_s, float) and isinstance(s.seed, int)
    assert isinstance(s.aircraft[0].controller.horizon, int)


def test_literal_sets_match_public_constants() -> None:
    def choices(model: type, field: str) -> tuple[str, ...]:
        return typing.get_args(model.model_fields[field].annotation)

    assert choices(sc._AircraftIn, "model") == sc.MODELS
    assert choices(sc._AircraftIn, "dref") == sc.DREFS
    assert choices(sc._ControllerIn, "program") == sc.PROGRAMS
    assert choices(sc._ControllerIn, "wind_model") == sc.WIND_MODELS
    assert choices(sc._WindIn, "preset") == sc.WIND_PRESETS
    assert choices(sc._ControllerIn, "avoidance") == sc.AVOIDANCE


def test_separation_defaults_in_si() -> None:
    sep = parse_scenario(MINIMAL).separation
    assert (sep.h_nm, sep.v_ft, sep.lookahead_s) == (5.0, 1000.0, 300.0)
    assert (sep.h_m, sep.v_m) == (9260.0, 304.8)  # 5 NM, 1000 ft
    assert sc.SeparationConfig() == sep


def test_separation_and_avoidance_round_trip_to_si() -> None:
    text = MINIMAL + "\n[separation]\nh_nm = 3\nv_ft = 2000.0\nlookahead_s = 120\n"
    text += '\n[aircraft.controller]\navoidance = "mvp"\n'
    s = parse_scenario(text)
    sep = s.separation
    assert (sep.h_nm, sep.v_ft, sep.lookahead_s) == (3.0, 2000.0, 120.0)
    assert isinstance(sep.h_nm, float) and isinstance(sep.lookahead_s, float)
    assert sep.h_m == pytest.approx(3 * 1852.0, rel=1e-15)
    assert sep.v_m == pytest.approx(609.6, rel=1e-15)
    assert s.aircraft[0].controller.avoidance == "mvp"
    for mode in sc.AVOIDANCE:
        text = MINIMAL + f'\n[aircraft.controller]\navoidance = "{mode}"\n'
        assert parse_scenario(text).aircraft[0].controller.avoidance == mode


@pytest.mark.parametrize(
    ("line", "key", "fragment"),
    [
        ("h_nm = -5", "h_nm", "must be > 0, got -5 NM"),
        ("h_nm = 0", "h_nm", "must be > 0, got 0 NM"),
        ("v_ft = -1000", "v_ft", "must be > 0, got -1000 ft"),
        ("v_ft = 0.0", "v_ft", "must be > 0, got 0 ft"),
        ("lookahead_s = 0", "lookahead_s", "must be > 0, got 0 s"),
        ("lookahead_s = -300", "lookahead_s", "must be > 0, got -300 s"),
        ('h_nm = "5"', "h_nm", 'must be a number, got "5"'),
        ("v_ft = true", "v_ft", "must be a number, got true"),
        ("lookahead_s = nan", "lookahead_s", "must be a finite number, got nan s"),
        ("h_nm = inf", "h_nm", "must be a finite number, got inf NM"),
        ("lookahead = 300", "lookahead", "unknown key (did you mean 'lookahead_s'?)"),
        ("h = 5", "h", "unknown key (valid keys: h_nm, v_ft, lookahead_s)"),
    ],
)
def test_bad_separation_values_name_the_file_and_field(line: str, key: str, fragment: str):
    with pytest.raises(ScenarioError) as e:
        parse_scenario(MINIMAL + f"\n[separation]\n{line}\n", "s.toml")
    assert (e.value.file, e.value.key) == ("s.toml", f"separation.{key}")
    assert fragment in e.value.reason
    assert str(e.value).startswith(f"s.toml: separation.{key}: ")


@pytest.mark.parametrize("value", ['"tcas"', '"MPC"', '""', "1", "true"])
def test_unknown_avoidance_names_the_aircraft_and_lists_the_modes(value: str) -> None:
    text = MINIMAL + f"\n[aircraft.controller]\navoidance = {value}\n"
    with pytest.raises(ScenarioError) as e:
        parse_scenario(text, "s.toml")
    assert (e.value.file, e.value.key) == ("s.toml", "aircraft[0].controller.avoidance")
    assert f"unknown value {value} (expected 'none', 'mpc' or 'mvp')" == e.value.reason


def test_avoidance_is_per_aircraft_and_an_error_names_which() -> None:
    second = MINIMAL[MINIMAL.index("[[aircraft]]") :].replace('id = "A"', 'id = "B"')
    text = MINIMAL + '[aircraft.controller]\navoidance = "mpc"\n\n' + second
    s = parse_scenario(text)
    assert [a.controller.avoidance for a in s.aircraft] == ["mpc", "none"]
    with pytest.raises(ScenarioError) as e:
        parse_scenario(text + '[aircraft.controller]\navoidance = "tcas"\n', "two.toml")
    assert str(e.value).startswith("two.toml: aircraft[1].controller.avoidance: unknown value")


# ---------------------------------------------------------------------------------------------
# errors


def _expected_key(path: Path) -> str:
    first = path.read_text(encoding="utf-8").splitlines()[0]
    assert first.startswith("# expect:"), f"{path.name}: first line must be '# expect: <key>'"
    return first.split(":", 1)[1].strip()


def test_malformed_corpus_is_big_enough() -> None:
    assert len(MALFORMED_FILES) >= 18


@pytest.mark.parametrize("path", MALFORMED_FILES, ids=[p.stem for p in MALFORMED_FILES])
def test_malformed(path: Path) -> None:
    key = _expected_key(path)
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    e = info.value
    msg = str(e)
    assert "\n" not in msg and "\r" not in msg
    assert msg.startswith(str(path))
    assert key in msg
    assert e.file == str(path) and e.key == key
    assert msg == f"{e.file}: {e.key}: {e.reason}"
    assert e.reason


def test_wrong_unit_key_suggests_the_right_one() -> None:
    with pytest.raises(ScenarioError) as e:
        load_scenario(MALFORMED / "unit_key_x_m.toml")
    assert str(e.value).endswith("aircraft[0].initial.x_m: unknown key (did you mean 'x_km'?)")


@pytest.mark.parametrize(
    ("file", "fragment"),
    [
        ("type_string_for_number", '"850"'),
        ("type_bool_for_number", "true"),
        ("nan", "nan km"),
        ("inf", "inf s"),
        ("negative_speed", "-850 km/h"),
        ("zero_duration", "0 s"),
        ("altitude_too_high", "40 km"),
        ("tw_times_not_increasing", "100 s after 160 s"),
        ("initial_speed_above_vmax", "[650, 910] km/h"),
        ("unknown_params_preset", "thesis-sim1, thesis-sim2"),
        ("unknown_model", "'simple' or 'complex'"),
        ("toml_syntax", "line 4"),
        ("duplicate_aircraft_id", '"AC1"'),
        ("substeps_below_10", "got 5"),
        ("separation_h_negative", "-5 NM"),
        ("separation_v_zero", "0 ft"),
        ("unknown_avoidance", "'none', 'mpc' or 'mvp'"),
    ],
)
def test_reasons_name_the_offending_value(file: str, fragment: str) -> None:
    with pytest.raises(ScenarioError) as e:
        load_scenario(MALFORMED / f"{file}.toml")
    assert fragment in e.value.reason


def test_missing_file() -> None:
    with pytest.raises(ScenarioError) as e:
        load_scenario("/nonexistent/dir/x.toml")
    assert e.value.key == "(file)" and e.value.file == "/nonexistent/dir/x.toml"
    assert str(e.value).startswith("/nonexistent/dir/x.toml: (file): ")


def test_not_utf8(tmp_path: Path) -> None:
    p = tmp_path / "bad.toml"
    p.write_bytes(b"\xff\xfe[scenario]\n")
    with pytest.raises(ScenarioError) as e:
        load_scenario(p)
    assert e.value.key == "(file)"


def test_resolve_scenario_path(tmp_path: Path) -> None:
    p = tmp_path / "thesis-sim2.toml"
    p.write_text(MINIMAL)
    assert resolve_scenario_path(str(p)) == p  # an existing path wins over a shipped name
    shipped = resolve_scenario_path("thesis-sim2")
    assert shipped.is_file() and shipped.name == "thesis-sim2.toml"
    with pytest.raises(ScenarioError) as e:
        resolve_scenario_path("no-such-scenario")
    assert e.value.key == "(file)" and e.value.file == "no-such-scenario"
    assert "no such file" in e.value.reason and "thesis-sim2" in e.value.reason


def test_error_pickles_and_is_one_line() -> None:
    e = ScenarioError("f.toml", "a.b", "two\nlines")
    assert str(e) == "f.toml: a.b: two lines"
    e2 = pickle.loads(pickle.dumps(e))
    assert (e2.file, e2.key, e2.reason, str(e2)) == (e.file, e.key, e.reason, str(e))


def test_scenarios_must_not_be_bool_or_float() -> None:
    for value in ("true", "59.0"):
        text = MINIMAL + f"\n[aircraft.controller]\nscenarios = {value}\n"
        with pytest.raises(ScenarioError) as e:
            parse_scenario(text, "s.toml")
        assert e.value.key == "aircraft[0].controller.scenarios"
        assert str(e.value).startswith("s.toml: ")


def test_unknown_key_in_tw_and_origin() -> None:
    with pytest.raises(ScenarioError) as e:
        parse_scenario(MINIMAL.replace("t_s = 90 }", "t_s = 90, time_tol = 5 }"))
    assert e.value.key == "aircraft[0].tws[1].time_tol"
    assert "did you mean 'time_tol_s'?" in e.value.reason
    with pytest.raises(ScenarioError) as e:
        parse_scenario(
            MINIMAL.replace("duration_s = 100", "duration_s = 100\norigin = { lat = 1 }")
        )
    assert e.value.key == "scenario.origin.lat"
    assert "did you mean 'lat_deg'?" in e.value.reason


def test_single_aircraft_table_instead_of_array() -> None:
    text = MINIMAL.replace("[[aircraft]]", "[aircraft]")
    with pytest.raises(ScenarioError) as e:
        parse_scenario(text)
    assert e.value.key == "aircraft" and "[[aircraft]]" in e.value.reason
