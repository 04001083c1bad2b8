"""Scenario files: loading and validating them (``files``), the traffic generator
(``traffic``), the aircraft's TW plans (``planning``) and the seeded random streams
(``seeding``). The scenario API is re-exported here."""

from fleet.scenario.files import (
    ALT_MAX_M,
    ALT_MIN_M,
    AircraftConfig,
    ControllerConfig,
    InitialState,
    Origin,
    Scenario,
    ScenarioError,
    SeparationConfig,
    TargetWindow,
    TrafficConfig,
    WindConfig,
    WorldConfig,
    load_scenario,
    parse_scenario,
    resolve_scenario_path,
    shipped_scenarios,
)

__all__ = [
    "ALT_MAX_M",
    "ALT_MIN_M",
    "AircraftConfig",
    "ControllerConfig",
    "InitialState",
    "Origin",
    "Scenario",
    "ScenarioError",
    "SeparationConfig",
    "TargetWindow",
    "WindConfig",
    "TrafficConfig",
    "WorldConfig",
    "load_scenario",
    "parse_scenario",
    "resolve_scenario_path",
    "shipped_scenarios",
]
