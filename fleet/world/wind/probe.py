"""The wind at geodetic probe points and times: the forecast alone and the truth (forecast plus
the stochastic part (2.12)), as the wind toward local east, north and up [m/s].

The project's frame is the ENU frame of the scenario origin (comms.geodetic); a probe's wind
is sampled there and its horizontal part turned back to the probe's local east/north by the
meridian convergence (fleet.world.wind.regrid), the inverse of what the GRIB2 re-gridding does.

The wind is known only where and when the run's wind is: inside the wind grid's horizontal
extent, within its levels' altitudes (for a GRIB2 forecast, those its files' levels cover over
the whole grid), and within the forecast's times (:class:`ProbeBounds`). Beyond them the
interpolation would hold the edge value (turned for the wrong point): such a probe is refused.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from comms.geodetic import geodetic_to_enu
from fleet.world.wind.grid import Array
from fleet.world.wind.regrid import meridian_convergence_rad, rotate
from fleet.world.wind.truth import TruthWind


def probe_wind(
    truth: TruthWind,
    origin: tuple[float, float, float],
    lat_deg: Array,
    lon_deg: Array,
    alt_m: Array,
    t_s: Array,
    pos: Array | None = None,
) -> tuple[Array, Array]:
    """(forecast, truth) winds (K, 3) [m/s] toward local (east, north, up) at each probe
    (``pos``: their ENU positions (K, 3) [m], if the caller has them).

    The truth wind's stochastic part is generated forward in time, so the probes are sampled
    in time order (each distinct time once); times must be >= 0."""
    lat, lon = np.asarray(lat_deg, float), np.asarray(lon_deg, float)
    t = np.asarray(t_s, dtype=float)
    if np.any(t < 0):
        raise ValueError("probe times must be >= 0 s (the stochastic field starts at t = 0)")
    if pos is None:
        pos = geodetic_to_enu(lat, lon, np.asarray(alt_m, float), origin)
    fc, st = np.empty((len(t), 3)), np.empty((len(t), 3))
    for tk in np.unique(t):
        at = np.flatnonzero(t == tk)
        fc[at], st[at] = truth.sample_parts(pos[at], float(tk))
    gamma = meridian_convergence_rad(lat, lon, origin)
    out = []
    for w in (fc, fc + st):
        e, n = rotate(w[:, 0], w[:, 1], -gamma)  # the project's frame -> local east/north
        out.append(np.column_stack([e, n, w[:, 2]]))
    return out[0], out[1]


TOL_M = 1e-6  # a probe on the edge is inside
TOL_S = 1e-9


@dataclass(frozen=True)
class ProbeBounds:
    """Where and when probes are answered: the wind grid's box (x, y) [m, ENU of the origin],
    the altitudes z [m above the origin] and the times t [s]; ``z_what`` and ``t_what`` say
    what the last two are, for the messages."""

    x_m: tuple[float, float]
    y_m: tuple[float, float]
    z_m: tuple[float, float]
    t_s: tuple[float, float]
    z_what: str
    t_what: str


def first_outside(
    bounds: ProbeBounds, pos: Array, t_s: Array, alt0_m: float = 0.0
) -> tuple[int, str] | None:
    """The first probe (index into ``pos`` (K, 3) [m] and ``t_s`` (K,) [s]) outside
    ``bounds``, with the reason; None when all are inside. ``alt0_m``: the origin's altitude,
    to name altitudes as the probes give them (above sea level)."""
    pos, t = np.atleast_2d(np.asarray(pos, float)), np.asarray(t_s, float)
    (x0, x1), (y0, y1), (z0, z1), (t0, t1) = bounds.x_m, bounds.y_m, bounds.z_m, bounds.t_s
    horizontal = (
        (pos[:, 0] < x0 - TOL_M)
        | (pos[:, 0] > x1 + TOL_M)
        | (pos[:, 1] < y0 - TOL_M)
        | (pos[:, 1] > y1 + TOL_M)
    )
    vertical = (pos[:, 2] < z0 - TOL_M) | (pos[:, 2] > z1 + TOL_M)
    timing = (t < t0 - TOL_S) | (t > t1 + TOL_S)
    bad = np.flatnonzero(horizontal | vertical | timing)
    if not bad.size:
        return None
    i = int(bad[0])
    x, y, z = pos[i]
    if horizontal[i]:
        return i, (
            f"outside the wind grid's horizontal extent: the probe is at x {x / 1e3:.1f} km, "
            f"y {y / 1e3:.1f} km from the scenario origin, the grid spans x {x0 / 1e3:.1f}.."
            f"{x1 / 1e3:.1f} km, y {y0 / 1e3:.1f}..{y1 / 1e3:.1f} km"
        )
    if vertical[i]:
        return i, (
            f"alt_m {z + alt0_m:.1f} m is outside {bounds.z_what}: "
            f"{z0 + alt0_m:.1f}..{z1 + alt0_m:.1f} m"
        )
    return i, f"t_s {t[i]:g} s is outside {bounds.t_what}: {t0:g}..{t1:g} s"
