"""The deterministic (forecast) wind of Sec. 2.4 and a synthetic RAP-like forecast generator.

A forecast holds, at each forecast time, the horizontal wind (wx, wy), the pressure vertical
velocity Omega [Pa/s] and the temperature on a :class:`WindGrid`; wz = -Omega / (rho g) with
rho = p / (R_dry T). Values are interpolated tri-linearly in space and linearly in time.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import KW_ONLY, dataclass

import numpy as np
from numpy.typing import NDArray

from agents.atmosphere import temperature_at_pressure, vertical_wind_from_omega
from fleet.world.wind.grid import Array, WindGrid, interpolate


@dataclass(frozen=True)
class Forecast:
    """Gridded forecast: ``times_s`` (nt,), ``wind`` (nt, n_points, 3) [m/s] (wz from Omega)."""

    grid: WindGrid
    times_s: Array
    wind: Array
    omega_pa_s: Array  # (nt, n_points)
    _: KW_ONLY
    temperature_k: Array  # (nt, n_points)
    members: Array | None = None  # ensemble members' deviations from ``wind`` (nm, nt, n_points, 3)
    # the altitudes [m above the origin] its source's levels cover over the whole grid (a GRIB2
    # file's, beyond which the values are held constant); None: the grid's levels
    z_span_m: tuple[float, float] | None = None

    @classmethod
    def from_fields(
        cls, grid: WindGrid, times_s: Array, wx: Array, wy: Array, omega: Array, temp: Array
    ) -> Forecast:
        """Build from gridded wx, wy [m/s], Omega [Pa/s] and T [K], each (nt, n_points)."""
        p = np.tile(grid.p_pa, grid.nx * grid.ny)[None, :]
        wz = vertical_wind_from_omega(omega, p, temp)
        wind = np.stack([wx, wy, wz], axis=-1)
        return cls(
            grid,
            np.asarray(times_s, float),
            wind,
            np.asarray(omega),
            temperature_k=np.asarray(temp),
        )

    def _time_weights(self, t: float) -> tuple[int, int, float]:
        ts = self.times_s
        if len(ts) == 1 or t <= ts[0]:
            return 0, 0, 0.0
        if t >= ts[-1]:
            n = len(ts) - 1
            return n, n, 0.0
        i = int(np.searchsorted(ts, t, side="right") - 1)
        return i, i + 1, float((t - ts[i]) / (ts[i + 1] - ts[i]))

    def sample_weighted(self, idx: NDArray[np.intp], w: Array, t: float) -> Array:
        i0, i1, f = self._time_weights(t)
        out = interpolate(self.wind[i0], idx, w)
        if f > 0.0:
            out = (1.0 - f) * out + f * interpolate(self.wind[i1], idx, w)
        return out

    def sample(self, pos: Array, t: float) -> Array:
        """Forecast wind (K, 3) [m/s] at positions (K, 3) [m] and time t [s]."""
        idx, w = self.grid.weights(pos)
        return self.sample_weighted(idx, w, t)

    def sample_along(self, pos: Array, times: Array) -> Array:
        """Forecast wind (K, 3) [m/s] at each position (K, 3) [m] at its own time (K,) [s], as
        ``sample`` per point: a path's points at their times, one interpolation per field."""
        return self._along([self.wind], pos, times)[0]

    def member_deviations(self, pos: Array, times: Array) -> Array:
        """The ensemble members' deviations from the forecast (their mean), (n_members, K, 3)
        [m/s], at each position (K, 3) at its own time (K,), as ``sample_along``."""
        if self.members is None:
            raise ValueError("this forecast has no ensemble members")
        return self._along(self.members, pos, times)

    def _along(self, winds: Sequence[Array] | Array, pos: Array, times: Array) -> Array:
        """Each of ``winds`` (fields like ``wind``) at the positions at their own times,
        (len(winds), K, 3): the interpolation weights and time brackets found once for all."""
        idx, w = self.grid.weights(pos)
        ts = self.times_s
        t = np.clip(np.asarray(times, dtype=float), ts[0], ts[-1])
        if len(ts) == 1:
            return np.stack([interpolate(wind[0], idx, w) for wind in winds])
        i0 = np.clip(np.searchsorted(ts, t, side="right") - 1, 0, len(ts) - 2)
        f = ((t - ts[i0]) / (ts[i0 + 1] - ts[i0]))[:, None]
        out = np.empty((len(winds), len(t), 3))
        for i in np.unique(i0):
            m = i0 == i
            im, wm, fm = idx[m], w[m], f[m]
            for n, wind in enumerate(winds):
                a = interpolate(wind[i], im, wm)
                b = interpolate(wind[i + 1], im, wm)
                out[n, m] = (1.0 - fm) * a + fm * b
        return out

    def sample_times(self, pos: Array, times: Array) -> Array:
        """Forecast wind (T, K, 3) at positions (K, 3) and each of the times (T,): the same
        values as ``sample`` per time, with the spatial weights and each forecast field's
        interpolation computed once."""
        idx, w = self.grid.weights(pos)
        cache: dict[int, Array] = {}

        def field(i: int) -> Array:
            if i not in cache:
                cache[i] = interpolate(self.wind[i], idx, w)
            return cache[i]

        out = np.empty((len(times), len(pos), 3))
        for j, t in enumerate(np.asarray(times, dtype=float)):
            i0, i1, f = self._time_weights(float(t))
            out[j] = field(i0) if f <= 0.0 else (1.0 - f) * field(i0) + f * field(i1)
        return out

    def mean_times(self, pos: Array, times: Array) -> Array:
        """The forecast averaged over the points ``pos`` (K, 3) at each of the times (T,):
        (T, 3), equal to ``sample_times(pos, times).mean(axis=1)``: :meth:`box_means` of one
        point set."""
        return self.box_means(np.asarray(pos, dtype=float)[None], times)[0]

    def box_means(self, pos: Array, times: Array) -> Array:
        """:meth:`mean_times` of each of A point sets ``pos`` (A, K, 3) at the same times
        (T,): (A, T, 3). Interpolation in time and the mean over the points are both linear:
        each forecast field's mean over a set is computed once (one (1, 8K) x (8K, 3) product
        per set) and the times interpolate between those means. A set's row is the same bits
        alone or among others (a process averages all its agents' boxes in one call)."""
        a, k = pos.shape[0], pos.shape[1]
        idx, w = self.grid.weights(pos.reshape(-1, 3))
        w = (w / k).reshape(a, 1, 8 * k)
        idx = idx.reshape(a, 8 * k)
        ts = self.times_s
        t = np.minimum(np.maximum(np.asarray(times, dtype=float), ts[0]), ts[-1])
        if len(ts) == 1:
            return np.broadcast_to(w @ self.wind[0][idx], (a, len(t), 3))
        i0 = np.minimum(np.maximum(np.searchsorted(ts, t, side="right") - 1, 0), len(ts) - 2)
        f = ((t - ts[i0]) / (ts[i0 + 1] - ts[i0]))[:, None]
        first, last = int(i0.min()), int(i0.max()) + 1
        means = np.concatenate([w @ self.wind[i][idx] for i in range(first, last + 1)], axis=1)
        return (1.0 - f) * means[:, i0 - first] + f * means[:, i0 - first + 1]


@dataclass(frozen=True)
class JetParams:
    """A meandering jet that strengthens with altitude and drifts slowly.

    Speeds in m/s, lengths in m, angles in rad (direction the jet blows toward, from the x axis
    counter-clockwise), rates per s.
    """

    direction_rad: float = 0.0
    core_speed_ms: float = 45.0  # on the axis at the top of the ramp
    surface_speed_ms: float = 5.0
    ramp_top_m: float = 11000.0
    _: KW_ONLY
    background_ms: tuple[float, float] = (2.0, 0.0)
    width_m: float = 150e3
    meander_amplitude_m: float = 60e3
    meander_wavelength_m: float = 600e3
    meander_phase_rad: float = 0.0
    meander_rate_rad_s: float = 2 * np.pi / (12 * 3600.0)
    core_offset_m: float = 0.0
    drift_ms: float = 0.5  # cross-axis drift of the jet core
    omega_amplitude_pa_s: float = 0.3  # synoptic-scale vertical motion

    @classmethod
    def random(
        cls,
        rng: np.random.Generator,
        speed_ms: float | None = None,
        direction_rad: float | None = None,
    ) -> JetParams:
        """Seedable draw: westerly-ish direction, random phase, offset and strength."""
        return cls(
            direction_rad=float(rng.normal(0.0, 0.35)) if direction_rad is None else direction_rad,
            core_speed_ms=float(45.0 * rng.uniform(0.8, 1.2)) if speed_ms is None else speed_ms,
            meander_phase_rad=float(rng.uniform(0.0, 2 * np.pi)),
            core_offset_m=float(rng.normal(0.0, 50e3)),
            drift_ms=float(rng.uniform(-1.0, 1.0)),
        )


def jet_fields(grid: WindGrid, t: float, jet: JetParams) -> tuple[Array, Array, Array, Array]:
    """wx, wy [m/s], Omega [Pa/s], T [K] of the synthetic jet at time t, flat (n_points,)."""
    pts = grid.points()
    c, s = np.cos(jet.direction_rad), np.sin(jet.direction_rad)
    along = c * pts[:, 0] + s * pts[:, 1]
    across = -s * pts[:, 0] + c * pts[:, 1]
    k = 2 * np.pi / jet.meander_wavelength_m
    phase = k * along + jet.meander_rate_rad_s * t + jet.meander_phase_rad
    core = jet.core_offset_m + jet.drift_ms * t + jet.meander_amplitude_m * np.sin(phase)
    slope = jet.meander_amplitude_m * k * np.cos(phase)
    profile = np.exp(-0.5 * ((across - core) / jet.width_m) ** 2)
    ramp = np.clip(pts[:, 2] / jet.ramp_top_m, 0.0, 1.0)
    speed = (jet.surface_speed_ms + (jet.core_speed_ms - jet.surface_speed_ms) * ramp) * profile
    norm = np.sqrt(1.0 + slope**2)
    u_along, u_across = speed / norm, speed * slope / norm  # tangent to the meandering core
    wx = c * u_along - s * u_across + jet.background_ms[0]
    wy = s * u_along + c * u_across + jet.background_ms[1]
    p = np.tile(grid.p_pa, grid.nx * grid.ny)
    vertical_shape = np.sin(np.pi * (grid.p_pa[0] - p) / (grid.p_pa[0] - grid.p_pa[-1] + 1.0))
    omega = -jet.omega_amplitude_pa_s * profile * np.cos(phase) * vertical_shape
    temp = temperature_at_pressure(p)  # the linear-lapse atmosphere behind (2.11)
    return wx, wy, omega, temp


def synthetic_forecast(grid: WindGrid, times_s: Array, jet: JetParams) -> Forecast:
    """A RAP-like forecast of the synthetic jet at the given forecast times."""
    fields = [jet_fields(grid, float(t), jet) for t in times_s]
    wx, wy, om, tk = (np.stack([f[i] for f in fields]) for i in range(4))
    return Forecast.from_fields(grid, np.asarray(times_s, float), wx, wy, om, tk)


def calm_forecast(grid: WindGrid) -> Forecast:
    """Zero forecast wind (still air at ISA temperature)."""
    _, _, _, temp = jet_fields(grid, 0.0, JetParams())
    zero = np.zeros((1, grid.n_points))
    return Forecast.from_fields(grid, np.zeros(1), zero, zero, zero, temp[None, :])
