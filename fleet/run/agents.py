"""Setting up one aircraft's Agent from its scenario entry: N, the random streams, the mass
error of Ch. 6, and the Plan message it announces."""

from __future__ import annotations

import numpy as np

from agents.agent import Agent, EnsembleFn, ForecastFn
from agents.avoidance import Minima
from agents.programs import program
from agents.scenario_count import n_finite_horizon, n_receding
from agents.trajectory import Trajectory
from fleet.scenario import AircraftConfig, Scenario
from fleet.scenario.seeding import stream
from fleet.world.tracking import tw_planes
from fleet.world.wind.forecast import Forecast


def scenario_count_rest(ac: AircraftConfig) -> int:
    """N' of the multi-chance programs (5.20)/(5.27): the scenarios for steps 2..M, by (5.15)
    with d the variables of those steps (zeta (M - 1)) and epsilon' = epsilon; 0 otherwise."""
    c = ac.controller
    prog = program(c.program)
    if not prog.multi_chance:
        return 0
    return n_finite_horizon(c.epsilon, c.beta, prog.zeta * (c.horizon - 1))


def scenario_count(ac: AircraftConfig) -> int:
    """N of the controller: an integer, (5.15) ('finite-horizon') or (5.21) ('receding'); for
    the multi-chance programs the N of the first step."""
    c = ac.controller
    if isinstance(c.scenarios, int):
        return c.scenarios
    if c.scenarios == "finite-horizon":
        return n_finite_horizon(c.epsilon, c.beta, program(c.program).zeta * c.horizon)
    return n_receding(c.epsilon, program(c.program).zeta)


def scenarios_used(ac: AircraftConfig, forecast: Forecast | None) -> int:
    """The wind scenarios the aircraft's MPC solves with at each step (once its wind model has
    the data), the count its Plan message and summary.json record: one per ensemble member
    with wind_model "ensemble" (the members serve every step, also the multi-chance ones), one
    (the forecast) with wind_model "none" or a program that ignores the wind, else N (+ N' for
    the multi-chance programs)."""
    c = ac.controller
    if not program(c.program).uses_wind or c.wind_model == "none":
        return 1
    if c.wind_model == "ensemble" and forecast is not None and forecast.members is not None:
        return len(forecast.members)
    return scenario_count(ac) + scenario_count_rest(ac)


def plan_message(ac: AircraftConfig, plan: Trajectory, n: int, delta_m: float) -> object:
    """The Plan message of one aircraft (logs/proto/twfleet/plan.proto)."""
    from agents.trajectory.export import sample_times
    from logs import schema as S

    msg = S.Plan(
        t_s=float(ac.tws[0].t_s),
        aircraft_id=ac.id,
        model=ac.model,
        program=ac.controller.program,
        ts_s=ac.controller.ts_s,
        horizon=ac.controller.horizon,
        n_scenarios=n,
        mass_error=delta_m,
    )
    for tw, pl in zip(ac.tws, tw_planes(plan), strict=True):
        msg.tws.add(
            index=pl.index,
            t_s=pl.t_s,
            position_m=pl.position.tolist(),
            normal=pl.normal.tolist(),
            half_width_m=tw.half_width_m,
            half_height_m=tw.half_height_m,
            time_tol_s=tw.time_tol_s,
        )
    t = sample_times(plan)
    ref = plan.reference(t)
    msg.ref_t_s.extend(t.tolist())
    msg.ref_position_m.extend(ref["position"].ravel().tolist())
    msg.ref_velocity_ms.extend(ref["velocity"].ravel().tolist())
    msg.segment_kinds.extend(p.kind_name for p in plan.primitives)
    msg.segment_lengths_m.extend(float(p.length) for p in plan.primitives)
    return msg


def mass_error(scenario: Scenario, ac: AircraftConfig) -> float:
    """delta_m = m / m_hat of Ch. 6, drawn from the aircraft's own stream (1 without error)."""
    if ac.mass_error_std <= 0:
        return 1.0
    g = stream(scenario.seed, "aircraft", ac.id, "mass")  # delta_m ~ N(1, std^2), clipped
    return float(np.clip(1.0 + ac.mass_error_std * g.standard_normal(), 0.5, 1.5))


def ensemble_of(fc: Forecast | None) -> EnsembleFn | None:
    """The members' deviations of a forecast with ensemble members (wind_model "ensemble")."""
    return fc.member_deviations if fc is not None and fc.members is not None else None


def make_agent(
    scenario: Scenario,
    ac: AircraftConfig,
    plan: Trajectory,
    forecast: ForecastFn | None,
    ensemble: EnsembleFn | None = None,
) -> Agent:
    """The Agent of one aircraft, with its own random streams drawn from the scenario seed."""
    n = scenario_count(ac)
    delta_m = mass_error(scenario, ac)
    sep = scenario.separation
    return Agent(
        ac.params,
        plan,
        ac.controller.ts_s,
        ac.controller.horizon,
        n_scenarios=n,
        rng=stream(scenario.seed, "aircraft", ac.id, "mpc"),
        forecast=forecast,
        program=ac.controller.program,
        wind_model=ac.controller.wind_model,
        ar_order=ac.controller.ar_order,
        forgetting=ac.controller.forgetting,
        noise_variance=ac.controller.noise_variance,
        mass_error=delta_m,
        n_rest=scenario_count_rest(ac),
        hold=scenario.world.hold,
        avoidance=ac.controller.avoidance,
        minima=Minima(sep.h_m, sep.v_m, sep.lookahead_s),
        key=ac.id,
        ensemble=ensemble,
    )


__all__ = [
    "make_agent",
    "mass_error",
    "plan_message",
    "scenario_count",
    "scenario_count_rest",
    "scenarios_used",
]
