"""Build a run's truth wind from its scenario: grid extent, forecast and stochastic field."""

from __future__ import annotations

import dataclasses

import numpy as np

from fleet.scenario import Scenario, ScenarioError
from fleet.scenario.seeding import stream
from fleet.world.wind.forecast import Forecast, JetParams, calm_forecast, synthetic_forecast
from fleet.world.wind.grid import WindGrid
from fleet.world.wind.probe import ProbeBounds
from fleet.world.wind.regrid import CoverageError, Needs, regrid
from fleet.world.wind.stochastic import THESIS, StochasticField
from fleet.world.wind.truth import TruthWind

PRESETS = ("thesis", "calm", "forecast-only", "stochastic-only")


def scenario_extent(scenario: Scenario) -> tuple[float, float, float, float]:
    """Box (x_min, x_max, y_min, y_max) [m] around every TW and initial position, plus margin."""
    pts = [ac.initial.position_m[:2] for ac in scenario.aircraft]
    pts += [(tw.x_m, tw.y_m) for ac in scenario.aircraft for tw in ac.tws]
    arr = np.asarray(pts, dtype=float)
    m = scenario.wind.margin_m
    return arr[:, 0].min() - m, arr[:, 0].max() + m, arr[:, 1].min() - m, arr[:, 1].max() + m


def grib2_needs(scenario: Scenario) -> Needs:
    """What the run asks of a GRIB2 forecast: the origin, the altitudes flown and the times."""
    zs = [ac.initial.position_m[2] for ac in scenario.aircraft]
    zs += [tw.z_m for ac in scenario.aircraft for tw in ac.tws]
    o, start = scenario.origin, scenario.wind.start_utc
    return Needs(
        (o.lat_deg, o.lon_deg, o.alt_m),
        (min(zs), max(zs)),
        run_times(scenario),
        None if start is None else start.timestamp(),
    )


def grib2_forecast(scenario: Scenario, grid: WindGrid) -> Forecast:
    """The scenario's GRIB2 forecast on ``grid`` (the members' mean, their deviations in
    ``members``); a file that cannot serve the run is a ScenarioError."""
    from fleet.world.wind.grib2 import read_files

    try:
        fc, _ = regrid(read_files(scenario.wind.grib2), grid, grib2_needs(scenario))
    except CoverageError as e:
        raise ScenarioError(e.file, e.key, e.reason) from None
    users = [ac.id for ac in scenario.aircraft if ac.controller.wind_model == "ensemble"]
    if users and fc.members is None:
        raise ScenarioError(
            scenario.wind.grib2[0],
            "wind.grib2[0]",
            f"holds one forecast, no ensemble members (perturbationNumber): aircraft "
            f'{", ".join(users)} use wind_model = "ensemble"',
        )
    return fc


def build_forecast(scenario: Scenario, grid: WindGrid) -> Forecast:
    cfg = scenario.wind
    if cfg.preset in ("calm", "stochastic-only"):
        return calm_forecast(grid)
    if cfg.forecast == "grib2":
        return grib2_forecast(scenario, grid)
    jet = JetParams.random(
        stream(scenario.seed, "wind", "forecast"), cfg.jet_speed_ms, cfg.jet_direction_rad
    )
    n = int(np.ceil(scenario.duration_s / cfg.forecast_interval_s)) + 1
    t0 = run_times(scenario)[0]  # the run starts there (the lockstep)
    times = t0 + cfg.forecast_interval_s * np.arange(n)
    return synthetic_forecast(grid, times, jet)


def build_truth_wind(scenario: Scenario, grid: WindGrid | None = None) -> TruthWind:
    """The one truth wind of a run, drawn from the scenario seed."""
    cfg = scenario.wind
    if cfg.preset not in PRESETS:
        raise ValueError(f"unknown wind preset {cfg.preset!r}")
    grid = grid if grid is not None else WindGrid.covering(*scenario_extent(scenario))
    forecast = None if cfg.preset == "calm" else build_forecast(scenario, grid)
    field = None
    if cfg.preset in ("thesis", "stochastic-only") and cfg.stochastic_scale > 0:
        params = dataclasses.replace(THESIS, scale=cfg.stochastic_scale)
        field = StochasticField(grid, params, cfg.step_s, stream(scenario.seed, "wind", "field"))
    return TruthWind(grid, forecast, field)


def run_times(scenario: Scenario) -> tuple[float, float]:
    """The run's times [s]: its first TW time (the lockstep's start) and ``duration_s`` on."""
    t0 = min(ac.tws[0].t_s for ac in scenario.aircraft)
    return t0, t0 + scenario.duration_s


def probe_bounds(scenario: Scenario, truth: TruthWind) -> ProbeBounds:
    """Where and when ``truth`` (the scenario's wind) answers probes: the wind grid's box; its
    levels' altitudes (narrowed, for a GRIB2 forecast, to what the files' levels cover over the
    whole grid); and the forecast's times (a GRIB2 forecast's: the files' valid times; the
    synthetic one's: its forecast times, the run's times to whole forecast intervals). Without
    a forecast in time (presets "calm", "stochastic-only") the run's times."""
    g, fc = truth.grid, truth.forecast
    z = (float(g.z_m[0]), float(g.z_m[-1]))
    z_what = "the wind grid's levels"
    if fc is not None and fc.z_span_m is not None:
        z = (max(z[0], fc.z_span_m[0]), min(z[1], fc.z_span_m[1]))
        z_what = "the altitudes the GRIB2 levels cover over the wind grid"
    grib2 = scenario.wind.forecast == "grib2"
    if fc is not None and len(fc.times_s) > 1:
        t = (float(fc.times_s[0]), float(fc.times_s[-1]))
        t_what = "the GRIB2 files' valid times" if grib2 else "the synthetic forecast's times"
    else:
        t, t_what = run_times(scenario), "the run's times"
    return ProbeBounds(
        (float(g.x_m[0]), float(g.x_m[-1])),
        (float(g.y_m[0]), float(g.y_m[-1])),
        z,
        t,
        z_what,
        t_what,
    )


def agent_forecast(scenario: Scenario) -> Forecast | None:
    """The forecast an agent knows (public information, like the RAP): the truth wind's
    forecast rebuilt from the scenario alone, without its stochastic part (same grid, same
    seed stream, so the same values)."""
    if scenario.wind.preset == "calm":
        return None
    return build_forecast(scenario, WindGrid.covering(*scenario_extent(scenario)))
