"""OpenAP aircraft types (agents.openap_types): the derived parameters against openap's own
functions, the scenario key params = "openap:TYPE", `fleet aircraft`, `fleet scenario new
--types`, and a Sim 2-like flight of an OpenAP type within every limit."""

from __future__ import annotations

import json
import math
import tomllib
import warnings

import numpy as np
import openap
import pytest
import tomli_w
from click.testing import CliRunner
from openap import aero

from agents.atmosphere import G0, isa_density
from agents.models import complex_drag_lift
from agents.openap_types import (
    FALLBACK_FIELDS,
    MTOW_SHARE,
    AircraftTypeError,
    available_types,
    type_params,
)
from agents.params import PRESETS, stack
from fleet.analysis.summary import summary
from fleet.cli import main
from fleet.run.session import run, run_single
from fleet.scenario import ScenarioError, parse_scenario, resolve_scenario_path
from fleet.scenario.files import _OVERRIDES, override_values
from fleet.scenario.traffic import TrafficSpec, generate

TYPES = ["A320", "B738", "A333", "E75L"]
SPAN = (6000.0, 10000.0)
KT, FT = aero.kts, aero.ft


def _openap(code: str):  # noqa: ANN202
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return openap.Drag(code), openap.Thrust(code), openap.FuelFlow(code)


def test_the_issue_types_are_available():
    assert {"A320", "B738", "A333"} <= set(available_types())


@pytest.mark.parametrize("code", TYPES)
def test_airframe_and_polar_are_openaps(code):
    p = type_params(code, "simple", *SPAN)
    ac = openap.prop.aircraft(code)
    drag, _, _ = _openap(code)
    assert p.mass_kg == MTOW_SHARE * ac["mtow"]
    assert p.wing_area_m2 == ac["wing"]["area"]
    assert (p.cd0, p.cd2) == (drag.polar["clean"]["cd0"], drag.polar["clean"]["k"])
    for field in FALLBACK_FIELDS:
        if field != "thrust_min_n":
            assert getattr(p, field) == getattr(PRESETS["thesis-sim2"], field), field
    assert p.thrust_min_n == pytest.approx(p.thrust_max_n / 200, rel=1e-12)  # thesis' ratio


@pytest.mark.parametrize("code", TYPES)
def test_both_models_give_openaps_clean_drag_in_level_flight(code):
    """Simple (2.2) and complex (2.3) drag at the lift that holds m g equal openap's
    Drag.clean at the same mass, speed and altitude (to 2e-4: the two ISA densities)."""
    p = type_params(code, "complex", *SPAN)
    drag, _, _ = _openap(code)
    for z, v in [(6000.0, 200.0), (8000.0, 220.0), (10000.0, 240.0)]:
        qs = 0.5 * float(isa_density(z)) * p.wing_area_m2 * v**2
        cl = p.mass_kg * G0 / qs
        simple = qs * (p.cd0 + p.cd2 * cl**2)
        alpha = (cl / p.cl - 1.0) / p.a  # L = q S Cl (1 + a alpha) = m g
        d, lift = complex_drag_lift(np.array(z), np.array(v), np.array(alpha), p)
        assert float(lift) == pytest.approx(p.mass_kg * G0, rel=1e-12)
        assert float(d) == pytest.approx(simple, rel=1e-12)  # the mapping is exact
        ref = float(drag.clean(mass=p.mass_kg, tas=v / KT, alt=z / FT))
        assert simple == pytest.approx(ref, rel=2e-4)


@pytest.mark.parametrize("code", TYPES)
def test_thrust_bound_is_openaps_least_max_thrust_over_the_span(code):
    """Tmax never exceeds openap's Thrust.cruise anywhere in the span x [Vmin, Vmax] (2000
    random points; the grid search is within 1e-3 of the sampled least), and is attained."""
    p = type_params(code, "complex", *SPAN)
    _, thrust, _ = _openap(code)
    rng = np.random.default_rng(4)
    z = rng.uniform(*SPAN, 2000)
    v = rng.uniform(p.v_min_ms, p.v_max_ms, 2000)
    t = thrust.cruise(v / KT, z / FT)
    assert p.thrust_max_n <= t.min() * (1 + 1e-3)
    corners = thrust.cruise(np.array([p.v_min_ms, p.v_max_ms]) / KT, np.full(2, SPAN[1] / FT))
    assert p.thrust_max_n <= corners.min() * (1 + 1e-12)
    assert p.thrust_max_n < 0.95 * float(thrust.cruise(p.v_min_ms / KT, SPAN[0] / FT))  # lapse
    # the bound at the highest altitude: a higher span lowers it, as OpenAP's lapse does
    assert type_params(code, "complex", 6000.0, 11000.0).thrust_max_n < p.thrust_max_n


@pytest.mark.parametrize("code", TYPES)
def test_eta_is_openaps_fuel_flow_over_thrust_at_cruise(code):
    p = type_params(code, "simple", *SPAN)
    ac = openap.prop.aircraft(code)
    drag, _, fuel = _openap(code)
    h = ac["cruise"]["height"]
    tas_kt = aero.mach2tas(ac["cruise"]["mach"], h) / KT
    t = float(drag.clean(mass=p.mass_kg, tas=tas_kt, alt=h / FT))
    assert p.eta_kg_per_ns == pytest.approx(float(fuel.at_thrust(t)) / t, rel=1e-9)
    assert 5e-6 < p.eta_kg_per_ns < 5e-5  # a turbofan's cruise TSFC, 0.18..1.8 lb/(lbf h)


@pytest.mark.parametrize("code", TYPES)
def test_speed_bounds_are_vmo_mmo_and_minimum_drag_speed_over_the_span(code):
    p = type_params(code, "simple", *SPAN)
    ac = openap.prop.aircraft(code)
    drag, _, _ = _openap(code)
    z = np.linspace(*SPAN, 81)
    vmo = aero.cas2tas(ac["vmo"] * KT, z)
    mmo = ac["mmo"] * aero.vsound(z)
    assert p.v_max_ms == pytest.approx(min(vmo.min(), mmo.min()), rel=1e-12)
    # Vmin: where openap's clean drag is least at the top of the span (level flight)
    v = np.linspace(0.8 * p.v_min_ms, 1.2 * p.v_min_ms, 4001)
    d = drag.clean(mass=p.mass_kg, tas=v / KT, alt=SPAN[1] / FT)
    assert p.v_min_ms == pytest.approx(v[np.argmin(d)], rel=1e-3)
    assert p.v_min_ms < p.v_max_ms


def test_heavier_aircraft_have_a_higher_vmin_and_the_mass_is_overridable():
    light = type_params("A320", "simple", *SPAN)
    heavy = type_params("A320", "simple", *SPAN, mass_kg=70e3)
    assert heavy.mass_kg == 70e3
    assert heavy.v_min_ms == pytest.approx(light.v_min_ms * math.sqrt(70e3 / light.mass_kg))
    assert heavy.v_max_ms == light.v_max_ms


def test_bad_types_and_altitudes_are_refused():
    with pytest.raises(AircraftTypeError, match="unknown OpenAP aircraft type 'X999'"):
        type_params("X999", "simple", *SPAN)
    with pytest.raises(AircraftTypeError, match="lacks data"):
        type_params("A19N", "simple", *SPAN)  # OpenAP has no drag polar for it
    with pytest.raises(AircraftTypeError, match="above its OpenAP ceiling 12.5 km"):
        type_params("A320", "simple", 6000.0, 13000.0)
    with pytest.raises(AircraftTypeError, match="no speed range"):
        type_params("A320", "simple", 0.0, 12500.0)  # 757 km/h at the top > VMO at 0 km


def test_mixed_types_stack_per_model():
    ps = [type_params(c, "complex", *SPAN) for c in TYPES]
    s = stack(ps)
    np.testing.assert_array_equal(s.thrust_max_n, [p.thrust_max_n for p in ps])


# --------------------------------------------------------------------------------------------
# scenario files


def _sim2_like(params: str, speed_kmh: float, model: str = "complex") -> str:
    """thesis-sim2 (Sec. 5.5.2) with other aircraft parameters, flown at speed_kmh: the same
    TW positions and altitudes (Table 4.1(c)), the TW times and initial velocity scaled by
    850 / speed_kmh (the thesis' 850 km/h exceeds an A320's VMO below 6 km)."""
    doc = tomllib.loads(resolve_scenario_path("thesis-sim2").read_text(encoding="utf-8"))
    k = 850.0 / speed_kmh
    ac = doc["aircraft"][0]
    ac.update(params=params, speed_kmh=speed_kmh, model=model)
    ac["initial"]["vx_kmh"] /= k
    ac["initial"]["vy_kmh"] /= k
    for w in ac["tws"]:
        w["t_s"] = round(w["t_s"] * k, 1)
    doc["scenario"]["duration_s"] = round(doc["scenario"]["duration_s"] * k)
    return tomli_w.dumps(doc)


def test_scenario_params_openap_uses_the_aircraft_altitude_span_and_overrides():
    sc = parse_scenario(_sim2_like("openap:A320", 620), "sim2-a320.toml")
    a = sc.aircraft[0]
    assert a.params_preset == "openap:A320" and a.params.model == "complex"
    zs = [a.initial.position_m[2], *(w.z_m for w in a.tws)]
    assert a.params == type_params("A320", "complex", min(zs), max(zs))
    text = _sim2_like("openap:a320", 620).replace(
        'params = "openap:a320"', 'params = "openap:a320"\nmass_kg = 60000.0\nv_max_kmh = 700.0'
    )
    b = parse_scenario(text, "x.toml").aircraft[0].params
    assert b.mass_kg == 60e3 and b.v_max_ms == pytest.approx(700 / 3.6)
    assert b == type_params("A320", "complex", min(zs), max(zs), 60e3).replace(v_max_ms=b.v_max_ms)


def test_scenario_with_an_unknown_type_names_file_key_and_type():
    with pytest.raises(ScenarioError) as e:
        parse_scenario(_sim2_like("openap:A999", 620), "mine.toml")
    assert e.value.key == "aircraft[0].params"
    assert str(e.value).startswith("mine.toml: aircraft[0].params: unknown OpenAP aircraft type")
    assert "'A999'" in str(e.value) and "\n" not in str(e.value)


def test_a_sim2_like_flight_of_an_openap_type_keeps_every_limit():
    """Must hold: an OpenAP-typed aircraft flies a Sim 2-like scenario (its TWs, component-wise
    MPC, N = 59, AR(3)-RLS, linearized plant) with every limit ratio <= 1 + 1e-9. Measured
    (A320 at 620 km/h, 150 steps): median |xi| 57 m, max 215 m, no fallback."""
    sc = parse_scenario(_sim2_like("openap:A320", 620), "sim2-a320.toml")
    s = summary(sc, run_single(sc, steps=150))["aircraft"][0]
    assert s["steps"] == 150 and s["n_scenarios"] == 59
    assert max(s["limit_ratio_max"].values()) <= 1 + 1e-9, s["limit_ratio_max"]
    assert s["median_norm_xi_m"] < 200.0


@pytest.mark.slow
def test_the_whole_sim2_like_flight_of_an_a320():
    """All 1234 steps (2468 s at 620 km/h): every limit holds, the first-step bound is violated
    in at most 10 % of the steps. Measured: 6.4 %, median |xi| 0.26 m (Sim 2: 0.26 m), max
    215 m, no fallback."""
    sc = parse_scenario(_sim2_like("openap:A320", 620), "sim2-a320.toml")
    s = summary(sc, run_single(sc))["aircraft"][0]
    assert s["steps"] == 1234
    assert max(s["limit_ratio_max"].values()) <= 1 + 1e-9, s["limit_ratio_max"]
    assert s["bound_violation_rate"] <= 0.10 and s["median_norm_xi_m"] < 100.0
    assert s["fallbacks"] == 0


def test_types_and_models_mix_in_one_world():
    """Two OpenAP types (one on the simple model) and the thesis preset fly together: the
    world stacks them per model kind; every limit holds."""
    one = tomllib.loads(_sim2_like("openap:A320", 620))
    two = tomllib.loads(_sim2_like("openap:B738", 620, model="simple"))["aircraft"][0]
    three = tomllib.loads(_sim2_like("thesis-sim2", 850))["aircraft"][0]
    for i, (ac, dx) in enumerate([(two, 30.0), (three, -30.0)], start=2):
        ac["id"] = f"AC{i}"
        ac["initial"]["x_km"] += dx
        for w in ac["tws"]:
            w["x_km"] += dx
        one["aircraft"].append(ac)
    sc = parse_scenario(tomli_w.dumps(one), "mixed.toml")
    assert [a.params.model for a in sc.aircraft] == ["complex", "simple", "complex"]
    doc = summary(sc, run(sc, steps=40))
    for a in doc["aircraft"]:
        assert max(a["limit_ratio_max"].values()) <= 1 + 1e-9, (a["id"], a["limit_ratio_max"])


# --------------------------------------------------------------------------------------------
# the generator and the CLI


def test_generated_mixed_types_fly_their_types_at_a_speed_each_can_fly():
    spec = TrafficSpec(aircraft=6, seed=1, types=("A320", "b738", "A333"))
    sc = parse_scenario(generate(spec), "typed.toml")
    assert [a.params_preset for a in sc.aircraft] == [
        f"openap:{t}" for t in ("A320", "B738", "A333") * 2
    ]
    jet = sc.wind.jet_speed_ms
    for a in sc.aircraft:
        band = type_params(a.params_preset, "complex", 6000.0, 10000.0)
        assert band.v_min_ms + jet < a.speed_ms < band.v_max_ms - jet  # in any head/tailwind
        assert a.params.v_min_ms <= band.v_min_ms and a.params.v_max_ms >= band.v_max_ms


def test_generator_without_types_keeps_the_thesis_preset():
    text = generate(TrafficSpec(aircraft=4, seed=2))
    sc = parse_scenario(text, "plain.toml")
    assert {a.params_preset for a in sc.aircraft} == {"thesis-sim2"}
    assert [a.speed_ms * 3.6 for a in sc.aircraft] == pytest.approx([780.0] * 4)
    assert "OpenAP" not in text
    assert "1 merge(s) (60 s in trail)" in text  # the default merge gap at 780 km/h


def _new(tmp_path, *args):  # noqa: ANN001, ANN202
    out = tmp_path / "n.toml"
    r = CliRunner().invoke(main, ["scenario", "new", "--seed", "1", "--out", str(out), *args])
    return r, out


@pytest.mark.parametrize(
    ("types", "alt_km", "speed_kmh", "gap_s"),
    [("A320,B738", "3,11", 700.1, 66.9), ("B738,A333", "2,5", 573.2, 81.7),
     ("E75L", "3,11", 655.5, 71.4)],
)  # fmt: skip
def test_cli_scenario_new_types_default_merge_gap_scales_with_the_speed(
    tmp_path, types, alt_km, speed_kmh, gap_s
):
    """Without --merge-gap-s the merging pair is 13 km in trail at the types' common speed
    (60 s at 780 km/h would be 11.7 km or less here: refused); the trailing aircraft reaches
    the common route's TWs gap_s after the leader."""
    r, out = _new(tmp_path, "--aircraft", "4", "--types", types, "--alt-km", alt_km)
    assert r.exit_code == 0, r.output
    text = out.read_text(encoding="utf-8")
    assert f"1 merge(s) ({gap_s:g} s in trail)" in text
    sc = parse_scenario(text, str(out))
    assert sc.aircraft[2].speed_ms * 3.6 == pytest.approx(speed_kmh)
    assert gap_s * speed_kmh / 3.6 == pytest.approx(13000.0, abs=speed_kmh / 3.6 * 0.1)
    lead = {tuple(np.round(w.position[:2])): w.t_s for w in sc.aircraft[2].tws}
    common = [
        (w.t_s, lead[k])
        for w in sc.aircraft[3].tws
        if (k := tuple(np.round(w.position[:2]))) in lead
    ]
    assert common
    assert all(abs(t_trail - t_lead - gap_s) <= 0.11 for t_trail, t_lead in common)


def test_cli_scenario_new_keeps_an_explicit_merge_gap_and_its_error(tmp_path):
    r, out = _new(tmp_path, "--aircraft", "4", "--types", "A320,B738", "--alt-km", "3,11",
                  "--merge-gap-s", "60")  # fmt: skip
    assert r.exit_code == 2 and not out.exists()
    assert r.stderr == (
        "error: --merge-gap-s 60: a merging pair 11.7 km in trail comes within 5.5 NM (5 NM and "
        "the generator's margin) as it converges; use >= 61 s\n"
    )


@pytest.mark.parametrize(("types", "entry"), [("A320,,B738", "2 of 3"), ("A320,", "2 of 2"),
                                              (",A320", "1 of 2")])  # fmt: skip
def test_cli_scenario_new_refuses_an_empty_type_entry(tmp_path, types, entry):
    r, out = _new(tmp_path, "--aircraft", "3", "--types", types)
    assert r.exit_code == 2 and not out.exists() and r.stdout == ""
    shown = ",".join(t.strip() for t in types.split(","))
    assert r.stderr == (
        f"error: --types '{shown}': entry {entry} is empty (a comma-separated list of OpenAP "
        "types, e.g. A320,B738)\n"
    )


def test_cli_scenario_new_types(tmp_path):
    out = tmp_path / "t.toml"
    r = CliRunner().invoke(
        main,
        ["scenario", "new", "--aircraft", "3", "--seed", "1", "--types", "A320,A333",
         "--out", str(out)],
    )  # fmt: skip
    assert r.exit_code == 0, r.output
    sc = parse_scenario(out.read_text(encoding="utf-8"), str(out))
    assert [a.params_preset for a in sc.aircraft] == ["openap:A320", "openap:A333", "openap:A320"]
    r = CliRunner().invoke(
        main,
        ["scenario", "new", "--aircraft", "3", "--seed", "1", "--types", "A320,NOPE",
         "--out", str(tmp_path / "u.toml")],
    )  # fmt: skip
    assert r.exit_code == 2
    assert r.stderr.count("\n") == 1 and "unknown OpenAP aircraft type 'NOPE'" in r.stderr


def test_cli_aircraft_list_and_show():
    r = CliRunner().invoke(main, ["aircraft", "list"])
    assert r.exit_code == 0
    assert [line.split()[0] for line in r.output.splitlines()] == list(available_types())
    r = CliRunner().invoke(main, ["aircraft", "show", "A320", "--json"])
    assert r.exit_code == 0, r.output
    doc = json.loads(r.output)
    assert list(doc) == list(_OVERRIDES)  # exactly the scenario's override keys
    cruise = openap.prop.aircraft("A320")["cruise"]["height"]
    p = type_params("A320", "complex", cruise, cruise)
    assert doc == pytest.approx(override_values(p), rel=1e-12)
    assert doc["mass_kg"] == pytest.approx(0.7 * 78000)
    assert doc["thrust_max_kn"] == pytest.approx(p.thrust_max_n / 1e3)
    r = CliRunner().invoke(main, ["aircraft", "show", "b738", "--alt-km", "6,10", "--json"])
    assert json.loads(r.output) == pytest.approx(
        override_values(type_params("B738", "complex", *SPAN)), rel=1e-12
    )
    r = CliRunner().invoke(main, ["aircraft", "show", "A320"])
    assert r.exit_code == 0 and "v_max_kmh" in r.output and "thesis preset" in r.output


def test_cli_aircraft_show_unknown_type_is_one_line_and_status_2():
    r = CliRunner().invoke(main, ["aircraft", "show", "ZZZZ"])
    assert r.exit_code == 2
    assert r.stderr.startswith("error: unknown OpenAP aircraft type 'ZZZZ'")
    assert r.stderr.count("\n") == 1
