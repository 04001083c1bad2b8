"""The reference's needed TAS in the forecast wind (fleet/airspeed_check.py)."""

import dataclasses
import json

import numpy as np
from click.testing import CliRunner

from fleet.cli import main
from fleet.scenario import load_scenario, resolve_scenario_path
from fleet.scenario.planning import plan_aircraft
from fleet.world.airspeed import reference_airspeed
from fleet.world.wind.build import agent_forecast

KMH = 1 / 3.6


def sim2(jet_kmh=None):
    sc = load_scenario(resolve_scenario_path("thesis-sim2"))
    jet = None if jet_kmh is None else jet_kmh * KMH
    return dataclasses.replace(sc, wind=dataclasses.replace(sc.wind, jet_speed_ms=jet))


def test_sample_along_is_sample_at_each_points_own_time():
    fc = agent_forecast(sim2())
    rng = np.random.default_rng(0)
    pos = rng.uniform([-60e3, -60e3, 2e3], [80e3, 100e3, 6e3], (40, 3))
    t = rng.uniform(-100.0, 9000.0, 40)  # before the first and after the last field too
    got = fc.sample_along(pos, t)
    want = np.array([fc.sample(pos[i : i + 1], float(t[i]))[0] for i in range(40)])
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)


def test_still_air_needs_the_planned_speed():
    """Table 4.1(c) flies V = 850 km/h on every leg (constant profile): TAS = V in calm air."""
    sc = load_scenario(resolve_scenario_path("table41c"))
    ac = sc.aircraft[0]
    chk = reference_airspeed(plan_aircraft(ac), None, ac.params.v_min_ms, ac.params.v_max_ms)
    assert abs(chk.tas_min_ms - 850 * KMH) < 1e-6 and abs(chk.tas_max_ms - 850 * KMH) < 1e-6
    assert chk.ok


def test_a_strong_jet_makes_the_sim2_reference_unflyable_and_80_kmh_does_not():
    """Seed 7's default jet (core ~190 km/h) needs TAS above Vmax = 910 km/h near t = 470 s,
    where the reference heads north-west into it; the thesis scenarios' 80 km/h core keeps the
    need below Vmax with >= 10 km/h to spare."""
    for jet, ok in ((None, False), (80.0, True)):
        sc = sim2(jet)
        ac = sc.aircraft[0]
        chk = reference_airspeed(
            plan_aircraft(ac), agent_forecast(sc), ac.params.v_min_ms, ac.params.v_max_ms
        )
        assert chk.ok is ok, chk.describe()
        if not ok:
            assert chk.tas_max_ms > 920 * KMH and 400 <= chk.t_max_s <= 550
            assert "above Vmax" in chk.describe()
        else:
            assert chk.tas_max_ms < 900 * KMH and chk.tas_min_ms > 790 * KMH


def test_fleet_plan_reports_the_needed_tas_and_warns(tmp_path):
    text = resolve_scenario_path("thesis-sim2").read_text()
    strong = tmp_path / "strong.toml"
    strong.write_text(text.replace("jet_speed_kmh = 80", "jet_speed_kmh = 190"))
    out = tmp_path / "p.json"
    r = CliRunner().invoke(main, ["plan", str(strong), "--json", str(out)])
    assert r.exit_code == 0, r.output
    assert "warning:" in r.stderr and str(strong) in r.stderr and "AC1" in r.stderr
    tas = json.loads(out.read_text())["aircraft"][0]["forecast_tas_ms"]
    assert tas["within_limits"] is False and tas["max"] > 910 * KMH
    r = CliRunner().invoke(main, ["plan", "thesis-sim2", "--json", str(out)])
    assert r.exit_code == 0 and "warning" not in r.stderr
    assert json.loads(out.read_text())["aircraft"][0]["forecast_tas_ms"]["within_limits"]


def test_fleet_run_records_and_warns_an_unflyable_reference(tmp_path):
    from logs.reader import read_run

    text = resolve_scenario_path("thesis-sim2").read_text()
    strong = tmp_path / "strong.toml"
    strong.write_text(text.replace("jet_speed_kmh = 80", "jet_speed_kmh = 190"))
    r = CliRunner().invoke(main, ["run", str(strong), "--steps", "2", "--out", str(tmp_path)])
    assert r.exit_code == 0, r.output
    assert "cannot be flown in the forecast wind" in r.stderr
    ev = [
        e for e in read_run(tmp_path / "run.mcap").events if e["kind"] == "reference_exceeds_limits"
    ]
    assert [(e["aircraft_id"], e["step"]) for e in ev] == [("AC1", 0)]
    assert "above Vmax" in ev[0]["reason"]
