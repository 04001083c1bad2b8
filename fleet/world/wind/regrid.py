"""Re-gridding GRIB2 forecast fields onto the project's ENU wind grid (pure computation).

Frames and conventions:

- Horizontal positions: ENU (x east, y north) [m] of the scenario origin, the tangent-plane
  convention of :mod:`comms.geodetic` (a point (x, y) is at the geodetic latitude and longitude
  of ``enu2geodetic(x, y, 0)``). Altitude: z = altitude - origin altitude, the geopotential
  height taken as the altitude (flat earth, as in agents.atmosphere).
- Wind: the GRIB gives (u, v) toward local east and north, or, when ``uvRelativeToGrid`` is set,
  along the grid's axes. On a Lambert conformal grid the grid's y axis is the meridian LoV; at
  longitude lon it is turned from local north by alpha = n (lon - LoV), n the cone constant
  n = ln(cos p1 / cos p2) / ln(tan(pi/4 + p2/2) / tan(pi/4 + p1/2)) (n = sin p1 when the
  standard parallels p1 = Latin1, p2 = Latin2 coincide); earth-relative components are
  east = u cos a + v sin a, north = -u sin a + v cos a.
- Local east/north at a point are turned from the origin's by the meridian convergence gamma
  (the azimuth, in the origin's frame, of the local north): the same rotation by gamma takes
  them into the project's frame. Only the horizontal is turned: the vertical stays the local up
  (the project's flat earth).
- Vertical velocity: Omega [Pa/s] becomes w = -Omega / (rho g), rho = p / (R_dry T) at the
  file's level (agents.atmosphere.vertical_wind_from_omega), T from the file's t if present,
  else the linear-lapse atmosphere behind (2.11).
- Levels: each column's level altitudes are its geopotential heights where the file has gh,
  else (2.11) of the level pressure; values are interpolated linearly in altitude onto the
  project's levels (constant beyond the file's top and bottom level). Horizontally, values are
  interpolated linearly on a Delaunay triangulation of the file's points in the ENU plane
  (scipy's LinearNDInterpolator), which serves any grid given by its points' lat/lon.
- Time: t = valid time - start time [s]; the forecast interpolates linearly between the files'
  valid times (fleet.world.wind.forecast).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pymap3d
from scipy.interpolate import LinearNDInterpolator

from agents.atmosphere import (
    G0,
    altitude_from_pressure,
    density_from_pressure_temperature,
    temperature_at_pressure,
    vertical_wind_from_omega,
)
from comms.geodetic import geodetic_to_enu
from fleet.world.wind.forecast import Forecast
from fleet.world.wind.grib2 import GribFields
from fleet.world.wind.grid import Array, WindGrid

EARTH_RADIUS_M = 6.371e6
NEAR_SIDE = -0.25 * EARTH_RADIUS_M  # points below this ENU up are on the far side of the earth


class CoverageError(ValueError):
    """A file that does not serve the run: ``file``, ``key`` (``wind.grib2[i]``), ``reason``."""

    def __init__(self, file: str, key: str, reason: str) -> None:
        super().__init__(file, key, reason)
        self.file, self.key, self.reason = file, key, reason

    def __str__(self) -> str:
        return f"{self.file}: {self.key}: {self.reason}"


@dataclass(frozen=True)
class Needs:
    """What the run needs from the forecast: the origin (lat [deg], lon [deg], alt [m]), the
    altitudes flown [m] (z_min, z_max), the run's times [s] (t_start, t_end) and the UTC time
    of t = 0 [s since 1970-01-01T00:00:00Z] (None: the first valid time in the files)."""

    origin: tuple[float, float, float]
    altitudes_m: tuple[float, float]
    times_s: tuple[float, float]
    start_s: float | None = None


def lambert_cone_constant(latin1_deg: float, latin2_deg: float) -> float:
    """The cone constant n of a Lambert conformal projection with standard parallels p1, p2."""
    p1, p2 = np.radians(latin1_deg), np.radians(latin2_deg)
    if abs(p1 - p2) < 1e-10:
        return float(np.sin(p1))
    num = np.log(np.cos(p1) / np.cos(p2))
    den = np.log(np.tan(np.pi / 4 + p2 / 2) / np.tan(np.pi / 4 + p1 / 2))
    return float(num / den)


def lambert_rotation_rad(
    lon_deg: Array, lov_deg: float, latin1_deg: float, latin2_deg: float
) -> Array:
    """alpha = n (lon - LoV) [rad], lon - LoV wrapped into [-180, 180) deg."""
    dlon = (np.asarray(lon_deg, dtype=float) - lov_deg + 180.0) % 360.0 - 180.0
    return lambert_cone_constant(latin1_deg, latin2_deg) * np.radians(dlon)


def rotate(u: Array, v: Array, angle_rad: Array) -> tuple[Array, Array]:
    """(u, v) turned clockwise by the angle: (u cos a + v sin a, -u sin a + v cos a). Grid-
    relative to earth-relative winds with alpha; local east/north to the project's frame with
    gamma; the inverse with -angle."""
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    return u * c + v * s, -u * s + v * c


def meridian_convergence_rad(
    lat_deg: Array, lon_deg: Array, origin: tuple[float, float, float]
) -> Array:
    """gamma: the azimuth, in the origin's ENU frame, of local north at (lat, lon) [rad]."""
    lat0, lon0, _ = origin
    lat, lon = np.asarray(lat_deg, dtype=float), np.asarray(lon_deg, dtype=float)
    ones = np.ones_like(lat)
    ecef = pymap3d.enu2uvw(0.0 * ones, ones, 0.0 * ones, lat, lon, deg=True)
    e, n, _ = pymap3d.uvw2enu(*ecef, lat0, lon0, deg=True)
    return np.arctan2(e, n)


def _spacing_m(lat: Array, lon: Array) -> float:
    """The largest distance between neighbouring points of a (ny, nx) grid (spherical)."""
    la, lo = np.radians(lat), np.radians(lon)
    out = 0.0
    for axis in (0, 1):
        if la.shape[axis] < 2:
            continue
        dla = np.diff(la, axis=axis)
        dlo = (np.diff(lo, axis=axis) + np.pi) % (2 * np.pi) - np.pi
        cos = np.cos(0.5 * (la[:-1] + la[1:]) if axis == 0 else 0.5 * (la[:, :-1] + la[:, 1:]))
        out = max(out, float(np.max(np.hypot(dla, cos * dlo))) * EARTH_RADIUS_M)
    return out


def _select(f: GribFields, grid: WindGrid, origin: tuple[float, float, float]) -> Array:
    """Flat indices of the file's points near the grid (its box padded by two cells)."""
    lat0, lon0, _ = origin
    e, n, up = pymap3d.geodetic2enu(f.lat_deg, f.lon_deg, 0.0, lat0, lon0, 0.0, deg=True)
    pad = 2.0 * _spacing_m(f.lat_deg, f.lon_deg)
    x, y = grid.x_m, grid.y_m
    near = (
        (up > NEAR_SIDE)
        & (e >= x[0] - pad)
        & (e <= x[-1] + pad)
        & (n >= y[0] - pad)
        & (n <= y[-1] + pad)
    )
    return np.flatnonzero(near.ravel())


def _points_enu(
    f: GribFields, grid: WindGrid, origin: tuple[float, float, float]
) -> tuple[Array, Array]:
    """Flat indices of the file's points near the grid and their ENU (x, y) (n_sel, 2) [m]."""
    sel = _select(f, grid, origin)
    if len(sel) < 3:
        raise CoverageError(f.path, f.key, _airspace(grid, origin, "has no grid points there"))
    lat, lon = f.lat_deg.ravel()[sel], f.lon_deg.ravel()[sel]
    return sel, geodetic_to_enu(lat, lon, np.full(len(sel), origin[2]), origin)[:, :2]


def _airspace(grid: WindGrid, origin: tuple[float, float, float], what: str) -> str:
    corners = np.array([[grid.x_m[i], grid.y_m[j], 0.0] for i in (0, -1) for j in (0, -1)])
    lat, lon, _ = pymap3d.enu2geodetic(*corners.T, *origin, deg=True)
    return (
        f"does not cover the airspace: the wind grid x {grid.x_m[0] / 1e3:.0f}.."
        f"{grid.x_m[-1] / 1e3:.0f} km, y {grid.y_m[0] / 1e3:.0f}..{grid.y_m[-1] / 1e3:.0f} km "
        f"(lat {lat.min():.2f}..{lat.max():.2f} deg, lon {lon.min():.2f}..{lon.max():.2f} deg) "
        f"{what}"
    )


def _columns(z_src: Array, values: Array, z_to: Array) -> Array:
    """Linear interpolation in altitude of each column: z_src (..., L) increasing, values
    (..., L), onto z_to (Z,): (..., Z); constant beyond the column's ends."""
    n = z_src.shape[-1]
    i = np.sum(z_src[..., None, :] <= z_to[:, None], axis=-1) - 1  # (..., Z)
    i = np.clip(i, 0, n - 2)
    z0 = np.take_along_axis(z_src, i, axis=-1)
    z1 = np.take_along_axis(z_src, i + 1, axis=-1)
    f = np.clip((z_to - z0) / (z1 - z0), 0.0, 1.0)
    v0 = np.take_along_axis(values, i, axis=-1)
    v1 = np.take_along_axis(values, i + 1, axis=-1)
    return (1.0 - f) * v0 + f * v1


def _vertical_wind(f: GribFields) -> Array:
    """w [m/s] on the file's levels (Omega converted by rho g at the level)."""
    if not f.vertical_is_omega:
        return f.vertical
    p = f.p_pa[None, None, :, None, None]
    temp = f.temperature_k if f.temperature_k is not None else temperature_at_pressure(p)
    return vertical_wind_from_omega(f.vertical, p, temp)


def _times(files: list[GribFields], needs: Needs) -> tuple[Array, Array, Array]:
    """The forecast times [s] from t = 0, in order, with each one's file and index in it,
    after the check that they cover the run's times."""
    valid = np.concatenate([f.valid_s for f in files])
    owner = np.concatenate([np.full(len(f.valid_s), i) for i, f in enumerate(files)])
    within = np.concatenate([np.arange(len(f.valid_s)) for f in files])
    order = np.argsort(valid, kind="stable")
    valid, owner, within = valid[order], owner[order], within[order]
    for k in range(1, len(valid)):
        if valid[k] == valid[k - 1]:
            f = files[owner[k]]
            raise CoverageError(
                f.path, f.key, f"valid time {_utc(valid[k])} also in {files[owner[k - 1]].path}"
            )
    start = valid[0] if needs.start_s is None else needs.start_s
    t = valid - start
    t_lo, t_hi = needs.times_s
    tol = 1e-6
    if t[0] > t_lo + tol:
        f = files[owner[0]]
        raise CoverageError(
            f.path,
            f.key,
            f"does not cover the run's times: its first valid time {_utc(valid[0])} is after "
            f"the run's start {_utc(start + t_lo)} (t = {t_lo:g} s)",
        )
    if t[-1] < t_hi - tol:
        f = files[owner[-1]]
        raise CoverageError(
            f.path,
            f.key,
            f"does not cover the run's times: its last valid time {_utc(valid[-1])} is before "
            f"the run's end {_utc(start + t_hi)} (t = {t_hi:g} s)",
        )
    return t, owner, within


def _utc(s: float) -> str:
    return str(np.datetime64(int(round(s)), "s")) + "Z"


def _check_same_grid(files: list[GribFields]) -> None:
    first = files[0]
    for f in files[1:]:
        same = (
            f.lat_deg.shape == first.lat_deg.shape
            and np.allclose(f.lat_deg, first.lat_deg)
            and np.allclose(f.lon_deg, first.lon_deg)
            and np.array_equal(f.p_pa, first.p_pa)
            and f.members == first.members
            and f.uv_relative_to_grid == first.uv_relative_to_grid
            and (f.gh_m is None) == (first.gh_m is None)
            and (f.temperature_k is None) == (first.temperature_k is None)
        )
        if not same:
            raise CoverageError(
                f.path, f.key, f"its grid, levels, members or variables differ from {first.path}'s"
            )
    if first.uv_relative_to_grid and first.grid_type not in ("regular_ll", "regular_gg"):
        if first.grid_type != "lambert" or len(first.projection) < 3:
            raise CoverageError(
                first.path,
                first.key,
                f"grid-relative winds on a {first.grid_type!r} grid: only Lambert conformal "
                "(with LoV, Latin1, Latin2) is supported",
            )


def wind_angle_rad(f: GribFields, sel: Array, origin: tuple[float, float, float]) -> Array:
    """The clockwise angle turning the file's (u, v) at its points ``sel`` into the project's
    frame: the meridian convergence, plus alpha for grid-relative Lambert winds."""
    lat, lon = f.lat_deg.ravel()[sel], f.lon_deg.ravel()[sel]
    angle = meridian_convergence_rad(lat, lon, origin)
    if f.uv_relative_to_grid and f.grid_type == "lambert":
        pr = f.projection
        angle = angle + lambert_rotation_rad(
            lon, pr["LoVInDegrees"], pr["Latin1InDegrees"], pr["Latin2InDegrees"]
        )
    return angle


def regrid(files: list[GribFields], grid: WindGrid, needs: Needs) -> tuple[Forecast, Array]:
    """The files' forecast on ``grid``: the members' mean as a :class:`Forecast`, and the
    members' winds (n_members, nt, n_points, 3) [m/s] in the project's frame."""
    _check_same_grid(files)
    first = files[0]
    times, owner, within = _times(files, needs)
    origin = needs.origin
    sel, enu = _points_enu(first, grid, origin)
    angle = wind_angle_rad(first, sel, origin)

    def series(field: object) -> Array:
        """One field at the selected points, every file's times in order: (nm, nt, nl, n_sel)."""
        parts = []
        for i, j in zip(owner, within, strict=True):
            a = field(files[i])  # type: ignore[operator]
            parts.append(a[:, j].reshape(a.shape[0], a.shape[2], -1)[..., sel])
        return np.stack(parts, axis=1)

    x, y = rotate(series(lambda f: f.u), series(lambda f: f.v), angle)
    parts = [x, y, series(_vertical_wind)]
    if first.gh_m is not None:
        parts.append(series(lambda f: f.gh_m))
    if first.temperature_k is not None:
        parts.append(series(lambda f: f.temperature_k))
    stacked = np.stack(parts, axis=-1)  # (nm, nt, nl, n_sel, c)
    shape = stacked.shape[:3] + stacked.shape[4:]
    values = np.moveaxis(stacked, 3, 0).reshape(len(sel), -1)
    targets = grid.horizontal_points()
    out = LinearNDInterpolator(enu, values)(targets)  # (n_xy, nm * nt * nl * c)
    outside = np.isnan(out).any(axis=1)
    if outside.any():
        bad = targets[outside][0]
        what = f"reaches beyond its grid (at x {bad[0] / 1e3:.0f} km, y {bad[1] / 1e3:.0f} km)"
        raise CoverageError(first.path, first.key, _airspace(grid, origin, what))
    out = np.moveaxis(out.reshape(len(targets), *shape), 0, 3)  # (nm, nt, nl, n_xy, c)
    out = np.moveaxis(out, 2, 3)  # (nm, nt, n_xy, nl, c): a column per horizontal point

    if first.gh_m is not None:
        z_src = out[..., 3] - origin[2]
    else:
        z_src = np.broadcast_to(altitude_from_pressure(first.p_pa) - origin[2], out.shape[:-1])
    if np.any(np.diff(z_src, axis=-1) <= 0):
        raise CoverageError(
            first.path, first.key, "level heights (gh) do not increase as pressure decreases"
        )
    z_span = _check_altitudes(first, z_src, needs)
    nm, nt = out.shape[:2]
    wind = np.stack([_columns(z_src, out[..., k], grid.z_m) for k in range(3)], axis=-1)
    members = wind.reshape(nm, nt, grid.n_points, 3)  # the grid's flat order: level inner
    mean = members.mean(axis=0)
    p = np.tile(grid.p_pa, grid.nx * grid.ny)[None, :]
    if first.temperature_k is not None:
        temp = _columns(z_src, out[..., -1], grid.z_m).mean(axis=0).reshape(nt, grid.n_points)
    else:
        temp = np.broadcast_to(temperature_at_pressure(p), (nt, grid.n_points)).copy()
    omega = -mean[..., 2] * density_from_pressure_temperature(p, temp) * G0  # w = -Omega/(rho g)
    deviations = members - mean[None] if nm > 1 else None
    fc = Forecast(grid, times, mean, omega, temperature_k=temp, members=deviations, z_span_m=z_span)
    return fc, members


def _check_altitudes(f: GribFields, z_src: Array, needs: Needs) -> tuple[float, float]:
    """The altitudes (bottom, top) [m above the origin] the file's levels cover in every
    column, after the check that they hold the altitudes flown."""
    lo, hi = needs.altitudes_m
    bottom, top = float(z_src[..., 0].max()), float(z_src[..., -1].min())
    if bottom > lo + 1e-6 or top < hi - 1e-6:
        raise CoverageError(
            f.path,
            f.key,
            f"does not cover the altitudes: its levels span {bottom:.0f}..{top:.0f} m over the "
            f"airspace, the aircraft fly {lo:.0f}..{hi:.0f} m",
        )
    return bottom, top
