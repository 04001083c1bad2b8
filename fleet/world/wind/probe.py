"""The wind at geodetic probe points and times: the forecast alone and the truth (forecast plus
the stochastic part (2.12)), as the wind toward local east, north and up [m/s].

The project's frame is the ENU frame of the scenario origin (comms.geodetic); a probe's wind
is sampled there and its horizontal part turned back to the probe's local east/north by the
meridian convergence (fleet.world.wind.regrid), the inverse of what the GRIB2 re-gridding does.
"""

from __future__ import annotations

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
) -> tuple[Array, Array]:
    """(forecast, truth) winds (K, 3) [m/s] toward local (east, north, up) at each probe.

    The truth wind's stochastic part is generated forward in time, so the probes are sampled
    in time order (each distinct time once); times must be >= 0."""
    lat, lon = np.asarray(lat_deg, float), np.asarray(lon_deg, float)
    t = np.asarray(t_s, dtype=float)
    if np.any(t < 0):
        raise ValueError("probe times must be >= 0 s (the stochastic field starts at t = 0)")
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
