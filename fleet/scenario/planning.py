"""Plan every aircraft of a scenario with the Chapter 4 generator."""

from __future__ import annotations

from agents.trajectory import TW, Trajectory, design_limits, plan
from fleet.scenario.files import AircraftConfig


def plan_aircraft(ac: AircraftConfig) -> Trajectory:
    """The reference of one aircraft: from TW 1, with the heading and path angle of its initial
    velocity, at its nominal speed; radii from the scenario or derived from its limits."""
    limits = design_limits(ac.params, ac.speed_ms, ac.turn_radius_m, ac.vertical_radius_m)
    tws = [TW(tw.position, tw.t_s) for tw in ac.tws]
    return plan(
        tws,
        limits,
        ac.initial.heading_rad,
        ac.initial.path_angle_rad,
        shortest=ac.dref == "shortest",
    )
