"""Horizontal slices of the truth wind at one altitude, and their statistics (Fig. 2.1, 2.2)."""

from __future__ import annotations

from dataclasses import KW_ONLY, dataclass

import numpy as np

from agents.units import MS_PER_KMH
from fleet.world.wind.grid import Array
from fleet.world.wind.truth import TruthWind


@dataclass(frozen=True)
class WindSlice:
    """Forecast and stochastic wind on the grid's horizontal points at altitude ``z_m``."""

    z_m: float
    times_s: Array  # (nt,)
    x_m: Array  # (nx,)
    y_m: Array  # (ny,)
    _: KW_ONLY
    forecast: Array  # (nt, nx, ny, 3) [m/s]
    stochastic: Array  # (nt, nx, ny, 3) [m/s]
    expected_std_ms: tuple[float, float]  # k(z), kz(z) of (2.12) in m/s (0 if no field)


def wind_slice(wind: TruthWind, z_m: float, times_s: Array) -> WindSlice:
    """Sample ``wind`` at every horizontal grid point at altitude z, at increasing times."""
    times = np.asarray(times_s, dtype=float)
    if np.any(np.diff(times) < 0):
        raise ValueError("slice times must be non-decreasing (the field is generated forward)")
    g = wind.grid
    pts = np.column_stack([g.horizontal_points(), np.full(g.nx * g.ny, float(z_m))])
    fc, st = [], []
    for t in times:
        f, s = wind.sample_parts(pts, float(t))
        fc.append(f.reshape(g.nx, g.ny, 3))
        st.append(s.reshape(g.nx, g.ny, 3))
    std = (0.0, 0.0)
    if wind.field is not None:
        p = wind.field.params
        std = (float(p.std_ms(z_m)), float(p.std_z_ms(z_m)))
    return WindSlice(
        float(z_m),
        times,
        g.x_m,
        g.y_m,
        forecast=np.stack(fc),
        stochastic=np.stack(st),
        expected_std_ms=std,
    )


def slice_statistics(s: WindSlice) -> list[dict[str, float]]:
    """Per time: forecast speed mean/max, stochastic mean and std per component, in km/h."""
    rows = []
    for i, t in enumerate(s.times_s):
        f = s.forecast[i].reshape(-1, 3)
        w = s.stochastic[i].reshape(-1, 3)
        hs = np.hypot(f[:, 0], f[:, 1])
        rows.append(
            {
                "t_s": float(t),
                "forecast_speed_mean_kmh": float(hs.mean() / MS_PER_KMH),
                "forecast_speed_max_kmh": float(hs.max() / MS_PER_KMH),
                "forecast_wz_absmax_kmh": float(np.abs(f[:, 2]).max() / MS_PER_KMH),
                "stoch_wx_mean_kmh": float(w[:, 0].mean() / MS_PER_KMH),
                "stoch_wx_std_kmh": float(w[:, 0].std() / MS_PER_KMH),
                "stoch_wy_std_kmh": float(w[:, 1].std() / MS_PER_KMH),
                "stoch_wz_std_kmh": float(w[:, 2].std() / MS_PER_KMH),
                "expected_k_kmh": s.expected_std_ms[0] / MS_PER_KMH,
                "expected_kz_kmh": s.expected_std_ms[1] / MS_PER_KMH,
            }
        )
    return rows
