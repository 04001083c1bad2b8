"""Re-planning from the current state through the remaining TWs, with the Chapter 4
generator (Algorithms 1-3), when a conflict resolution has left the aircraft too far from its
plan to meet its TWs as planned (issue: separation assurance)."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from agents.trajectory.planner import TW, PlanError, Trajectory, plan
from agents.trajectory.primitives import Array


def replan(
    tws: Sequence[TW],
    current: Trajectory,
    t: float,
    position: Array,
    velocity: Array,
    min_lead_s: float,
) -> tuple[Trajectory, list[int]]:
    """A plan from ``position`` at time t, flying ``velocity`` (ground, ENU [m/s]: its heading
    psi from the x axis counter-clockwise and its path angle, clipped to the plan's limits),
    through the TWs of ``tws`` whose times are at least ``min_lead_s`` after t, with
    ``current``'s limits (nominal speed, radii); a TW that cannot be reached in time from
    where the aircraft is now is left out, and the next ones planned (it is missed either
    way). Returns it and the 1-based indices in ``tws`` of the TWs it goes through.
    PlanError (its TW numbers those of ``tws``; 0 for the current point) when no TW is left
    or the generator cannot plan the rest."""
    keep = [i for i, tw in enumerate(tws) if tw.t_s >= t + min_lead_s]
    if not keep:
        n = len(tws)
        raise PlanError(n, n, f"no TW left at least {min_lead_s:.0f} s after t = {t:.0f} s")
    lim = current.limits
    v = np.asarray(velocity, dtype=float)
    psi = math.atan2(v[1], v[0]) % (2.0 * math.pi)
    speed = float(np.linalg.norm(v))
    gamma = math.asin(max(-1.0, min(1.0, v[2] / speed))) if speed > 0 else 0.0
    gamma = min(max(gamma, lim.path.gamma_min_rad), lim.path.gamma_max_rad)
    start = TW(np.asarray(position, dtype=float).copy(), float(t))
    while True:
        index = [0] + [i + 1 for i in keep]
        try:
            return plan([start] + [tws[i] for i in keep], lim, psi, gamma), index[1:]
        except PlanError as exc:  # its TW numbers are of the new list: 1 is the current point
            err = PlanError(index[exc.from_tw - 1], index[exc.to_tw - 1], exc.reason)
            if exc.from_tw != 1 or len(keep) == 1:  # not the first leg, or nothing after it
                raise err from None
            keep = keep[1:]  # the first TW cannot be reached from here in time: the next


__all__ = ["replan"]
