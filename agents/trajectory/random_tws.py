"""Random feasible TW sequences for testing the generator (and for traffic scenarios)."""

from __future__ import annotations

import numpy as np

from agents.trajectory.planner import TW


def random_tws(
    rng: np.random.Generator,
    speed_ms: float,
    n: tuple[int, int] = (5, 12),
    spacing_m: tuple[float, float] = (30e3, 120e3),
    max_turn_rad: float = np.radians(70.0),
    max_climb_m: float = 1000.0,
    speed_fraction: tuple[float, float] = (0.85, 0.96),
    z0_m: tuple[float, float] = (4000.0, 9000.0),
) -> tuple[list[TW], float]:
    """A TW sequence and the initial heading (toward TW 2).

    Consecutive centres are ``spacing_m`` apart horizontally, the course turns by at most
    ``max_turn_rad`` at each TW, the altitude steps by at most ``max_climb_m``, and each time
    interval is the straight-line distance flown at ``speed_fraction`` of the nominal speed
    (so a constant-speed path must be a few percent longer than the straight line).
    """
    k = int(rng.integers(n[0], n[1] + 1))
    course = float(rng.uniform(-np.pi, np.pi))
    p = np.array([0.0, 0.0, float(rng.uniform(*z0_m))])
    t = 0.0
    tws = [TW(p.copy(), t)]
    for i in range(1, k):
        if i > 1:
            course += float(rng.uniform(-max_turn_rad, max_turn_rad))
        d = float(rng.uniform(*spacing_m))
        step = np.array(
            [d * np.cos(course), d * np.sin(course), float(rng.uniform(-max_climb_m, max_climb_m))]
        )
        p = p + step
        t += float(np.linalg.norm(step)) / (speed_ms * float(rng.uniform(*speed_fraction)))
        tws.append(TW(p.copy(), t))
    first = tws[1].position - tws[0].position
    return tws, float(np.arctan2(first[1], first[0]))
