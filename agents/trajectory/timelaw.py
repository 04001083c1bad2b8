"""Time laws on a leg: constant speed, or the PWA speed profile (4.66)-(4.70); Algorithm 3.

A profile is a list of pieces (duration, initial speed, acceleration); the distance it covers
is the closed form (4.71), which together with the arc-length parameterization of the
primitives (4.72) gives the exact conversion between time and arc length.
"""

from __future__ import annotations

from dataclasses import KW_ONLY, dataclass

import numpy as np
from scipy.optimize import minimize_scalar

from agents.trajectory.primitives import Array
from agents.units import MS_PER_KMH


class TimeLawInfeasible(ValueError):
    """No admissible speed profile covers the leg in its time."""


@dataclass(frozen=True)
class SpeedProfile:
    kind: str  # "constant" | "pwa"
    durations: tuple[float, ...]
    speeds: tuple[float, ...]  # speed at the start of each piece
    accels: tuple[float, ...]
    _: KW_ONLY
    vc: float  # plateau speed (= V for constant)

    @property
    def duration(self) -> float:
        return float(sum(self.durations))

    @property
    def distance(self) -> float:
        return float(
            sum(
                v * d + 0.5 * a * d * d
                for d, v, a in zip(self.durations, self.speeds, self.accels, strict=True)
            )
        )


def constant_profile(v: float, dt: float) -> SpeedProfile:
    return SpeedProfile("constant", (dt,), (v,), (0.0,), vc=v)


def _pieces(d: float, dt: float, v1: float, v2: float, vc: Array, acc: float) -> Array:
    """t1..t5 of (4.66)-(4.70) for plateau speeds Vc (shape (5,) + Vc's), NaN where there is
    none; rederived (the extraction garbles t1): with t2 = |Vc - V1|/a, t4 = |V2 - Vc|/a and
    t1 = t5 (4.70), (4.68)-(4.69) give
    t1 (V1 + V2 - 2 Vc) = D - (V1 + Vc) t2/2 - (Vc + V2) t4/2 - Vc (dT - t2 - t4)."""
    vc = np.asarray(vc, dtype=float)
    t2 = np.abs(vc - v1) / acc
    t4 = np.abs(v2 - vc) / acc
    den = v1 + v2 - 2.0 * vc
    num = d - 0.5 * (v1 + vc) * t2 - 0.5 * (vc + v2) * t4 - vc * (dt - t2 - t4)
    flat = np.abs(den) < 1e-12  # Vc = (V1 + V2)/2: any t1 if D fits, none otherwise
    with np.errstate(divide="ignore", invalid="ignore"):
        t1 = np.where(flat, np.where(np.abs(num) > 1e-9, np.nan, 0.0), num / den)
    t3 = np.where(flat, dt - t2 - t4, dt - 2.0 * t1 - t2 - t4)
    return np.stack([t1, t2, t3, t4, t1])


def pwa_profile(
    d: float, dt: float, v1: float, v2: float, v_min: float, v_max: float, accel: float
) -> SpeedProfile:
    """The PWA profile (4.66) covering D in dT: Vc minimizing (2 t1 - t3)^2 over its bounds
    (Sec. 4.4.1: [Vmin, (V1+V2)/2] if D_avg > D, else [(V1+V2)/2, Vmax]), every t_i >= 0."""
    if not (v_min <= v1 <= v_max and v_min <= v2 <= v_max):
        raise TimeLawInfeasible(f"boundary speeds {v1:.1f}, {v2:.1f} m/s outside the limits")
    mean = 0.5 * (v1 + v2)
    d_avg = mean * dt
    lo, hi = (v_min, mean) if d_avg > d else (mean, v_max)

    def cost(vc: Array) -> Array:
        """(2 t1 - t3)^2, infinite where a t_i < 0 (or none exists)."""
        t = _pieces(d, dt, v1, v2, vc, accel)
        with np.errstate(invalid="ignore"):
            feasible = np.all(t >= -1e-9, axis=0)
        return np.where(feasible, (2 * t[0] - t[2]) ** 2, np.inf)

    # a uniform grid plus points clustered geometrically at the mean speed, where the feasible
    # window is tiny when D is within centimetres of the average-speed distance
    side = 1.0 if hi > mean else -1.0
    near = mean + side * np.geomspace(1e-9, max(hi - lo, 2e-9), 120)
    grid = np.unique(np.concatenate([np.linspace(lo, hi, 401), np.clip(near, lo, hi)]))
    costs = cost(grid)
    if not np.any(np.isfinite(costs)):
        need = d / dt
        raise TimeLawInfeasible(
            f"covering {d / 1e3:.2f} km in {dt:.0f} s needs a mean speed of "
            f"{need / MS_PER_KMH:.0f} km/h;"
            f" no PWA profile within [{v_min / MS_PER_KMH:.0f}, {v_max / MS_PER_KMH:.0f}] km/h at "
            f"{accel:.2f} m/s^2 does it"
        )
    i = int(np.argmin(costs))
    a, b = grid[max(i - 1, 0)], grid[min(i + 1, len(grid) - 1)]
    res = minimize_scalar(
        lambda v: float(cost(v)), bounds=(a, b), method="bounded", options={"xatol": 1e-10}
    )
    vc = float(res.x) if np.isfinite(res.fun) and res.fun <= costs[i] else float(grid[i])
    t1, t2, t3, t4, t5 = (max(float(x), 0.0) for x in _pieces(d, dt, v1, v2, vc, accel))
    a1 = np.sign(vc - v1) * accel
    a2 = np.sign(v2 - vc) * accel
    return SpeedProfile(
        "pwa", (t1, t2, t3, t4, t5), (v1, v1, vc, vc, v2), (0.0, a1, 0.0, a2, 0.0), vc=vc
    )


def boundary_speeds(
    lengths: list[float],
    durations: list[float],
    v: float,
    v_min: float,
    v_max: list[float],
    tol: float,
) -> list[tuple[float, float, bool]]:
    """Algorithm 3: (V1, V2, constant?) for each leg.

    Reading: a leg flies at constant V exactly when its own path has D = V dT (line 14 of the
    printed algorithm tests V1 = V2 = V, which would also select a constant profile for a leg
    whose neighbours are both constant-speed but whose own D differs from V dT, missing its TW
    time; the check is therefore on the leg itself, the boundary speeds as printed)."""
    out = []
    v1 = v
    n = len(lengths)
    for j in range(n):
        v_act = lengths[j] / durations[j]
        v_next = lengths[j + 1] / durations[j + 1] if j + 1 < n else v
        act_const = abs(v_act - v) * durations[j] <= tol
        next_const = j + 1 >= n or abs(v_next - v) * durations[j + 1] <= tol
        cap = min(v_max[j], v_max[j + 1]) if j + 1 < n else v_max[j]
        v2 = v if (act_const or next_const) else float(np.clip(0.5 * (v_act + v_next), v_min, cap))
        const = act_const and v1 == v and v2 == v
        out.append((v1, v2, const))
        v1 = v2
    return out
