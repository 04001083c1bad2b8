"""The local flat-earth ENU frame <-> geodetic coordinates, at the edges (MAVLink, Foxglove).

The simulation is flat-earth: z is altitude above the origin's level, whatever the distance.
So latitude and longitude are those of the ENU point (x, y, 0) of the tangent plane at the
scenario origin (pymap3d, WGS84), and the altitude is the origin's altitude plus z. Mapping
(x, y, z) through the tangent plane would add the earth's drop, d^2 / 2R (567 m at 85 km),
to an aircraft flying level.
"""

from __future__ import annotations

import numpy as np
import pymap3d
from numpy.typing import NDArray

Array = NDArray[np.float64]


def enu_to_geodetic(pos: Array, origin: tuple[float, float, float]) -> tuple[Array, Array, Array]:
    """(n, 3) ENU positions [m] -> latitude [deg], longitude [deg], altitude [m] (WGS84)."""
    lat0, lon0, alt0 = origin
    pos = np.atleast_2d(pos)
    got = _plane_to_geodetic(pos[:, 0], pos[:, 1], origin)
    if got is None:
        got = pymap3d.enu2geodetic(
            pos[:, 0], pos[:, 1], np.zeros(len(pos)), lat0, lon0, alt0, deg=True
        )[:2]
    return np.asarray(got[0]), np.asarray(got[1]), alt0 + pos[:, 2]


_A, _B = 6378137.0, 6356752.31424518  # WGS84's semi-axes, as pymap3d's Ellipsoid has them
_E = np.sqrt(_A**2 - _B**2)  # its linear eccentricity, as ecef2geodetic computes it
_ORIGINS: dict[tuple[float, float, float], tuple] = {}


def _plane_to_geodetic(e: Array, n: Array, origin: tuple[float, float, float]) -> tuple | None:
    """Latitude and longitude [deg] of the tangent-plane points (e, n, 0): pymap3d's
    enu2geodetic (enu2ecef, then ecef2geodetic by You (2000)), the same numpy operations in
    the same order and so the same bits, without its per-call checks (a lone aircraft's world
    step spent ~0.2 ms in them). None where pymap3d takes another branch (a point within
    1e-8 m of the earth's axis or centre): the caller asks pymap3d then."""
    lat0, lon0, alt0 = origin
    c = _ORIGINS.get(origin)
    if c is None:
        x0, y0, z0 = pymap3d.geodetic2ecef(lat0, lon0, alt0, deg=True)
        la, lo = np.radians(lat0), np.radians(lon0)
        c = _ORIGINS[origin] = (x0, y0, z0, np.cos(la), np.sin(la), np.cos(lo), np.sin(lo))
    x0, y0, z0, cla, sla, clo, slo = c
    up = np.zeros(len(e))
    t = cla * up - sla * n  # enu2uvw
    w = sla * up + cla * n
    x = x0 + (clo * t - slo * e)
    y = y0 + (slo * t + clo * e)
    z = z0 + w
    r = np.sqrt(x**2 + y**2 + z**2)  # ecef2geodetic
    u = np.sqrt(0.5 * (r**2 - _E**2) + 0.5 * np.hypot(r**2 - _E**2, 2 * _E * z))
    hxy = np.hypot(x, y)
    if not ((np.abs(u) > 1e-8) & (np.abs(hxy) > 1e-8)).all():  # np.isclose(., 0) there
        return None
    hue = np.hypot(u, _E)
    beta = np.arctan(hue / u * z / hxy)
    beta = beta + ((_B * u - _A * hue + _E**2) * np.sin(beta)) / (
        _A * hue * 1 / np.cos(beta) - _E**2 * np.cos(beta)
    )
    lat = np.arctan(_A / _B * np.tan(beta))
    lim = np.pi / 2 - np.finfo(beta.dtype).eps
    lat = np.where(beta >= lim, np.pi / 2, lat)
    lat = np.where(beta <= -lim, -np.pi / 2, lat)
    return np.degrees(lat), np.degrees(np.arctan2(y, x))


def geodetic_to_enu(
    lat: Array, lon: Array, alt: Array, origin: tuple[float, float, float]
) -> Array:
    """The inverse of ``enu_to_geodetic``: (n, 3) ENU positions [m]."""
    lat0, lon0, alt0 = origin
    lat, lon, alt = np.atleast_1d(lat), np.atleast_1d(lon), np.atleast_1d(alt)
    # the tangent-plane point (e, n, 0) lies at ellipsoid height h(e, n) > alt0: a fixed point,
    # h depends on (e, n) only through d^2 / 2R, so three rounds reach well below a millimetre
    h = np.full(lat.shape, float(alt0))
    for _ in range(3):
        e, n, _ = pymap3d.geodetic2enu(lat, lon, h, lat0, lon0, alt0, deg=True)
        h = np.asarray(
            pymap3d.enu2geodetic(e, n, np.zeros(lat.shape), lat0, lon0, alt0, deg=True)[2]
        )
    e, n, _ = pymap3d.geodetic2enu(lat, lon, h, lat0, lon0, alt0, deg=True)
    return np.column_stack([e, n, alt - alt0])


def heading_from_north_deg(psi: Array) -> Array:
    """Thesis heading (from x = east, counter-clockwise) -> degrees from north, clockwise."""
    return np.degrees((np.pi / 2 - np.asarray(psi)) % (2 * np.pi))


def local_axes(lat_deg: Array, lon_deg: Array, origin: tuple[float, float, float]) -> Array:
    """(n, 2, 2): at each latitude/longitude, the horizontal part in the local east/north/up
    frame (pymap3d, WGS84) of the origin frame's x (east) and y (north) axes, as columns: the
    map of a horizontal ENU vector (x, y) to the local (east, north) of its direction there.
    The origin's north is turned from the local one by the meridian convergence (about
    dlon sin lat: 1.34 deg at 150 km east of 45 deg N)."""
    lat0, lon0, _ = origin
    lat, lon = np.atleast_1d(np.asarray(lat_deg, dtype=float)), np.atleast_1d(lon_deg)
    out = np.empty((len(lat), 2, 2))
    for j, (x, y) in enumerate(((1.0, 0.0), (0.0, 1.0))):
        u, v, w = pymap3d.enu2uvw(x, y, 0.0, lat0, lon0, deg=True)
        e, n, _ = pymap3d.uvw2enu(u, v, w, lat, lon, deg=True)
        out[:, 0, j], out[:, 1, j] = e, n
    return out


def azimuths_deg(axes: Array, direction: Array) -> Array:
    """The true azimuths [deg from the local north, clockwise, in [0, 360)] of horizontal ENU
    directions (n, >= 2) (their z is ignored) at points of ``local_axes`` (n, 2, 2)."""
    d = np.atleast_2d(np.asarray(direction, dtype=float))[:, 0:2]
    en = np.einsum("nij,nj->ni", axes, d)
    return np.degrees(np.arctan2(en[:, 0], en[:, 1])) % 360.0


def directions_of(axes: Array, azimuth_deg: Array) -> Array:
    """The inverse of ``azimuths_deg``: unit horizontal ENU directions (n, 2) whose true
    azimuths at points of ``local_axes`` (n, 2, 2) are ``azimuth_deg`` (n,)."""
    b = np.radians(np.atleast_1d(np.asarray(azimuth_deg, dtype=float)))
    local = np.column_stack([np.sin(b), np.cos(b)])
    d = np.linalg.solve(axes, local[:, :, None])[:, :, 0]
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def true_azimuth_deg(pos: Array, direction: Array, origin: tuple[float, float, float]) -> Array:
    """The true azimuth [deg from the local north, clockwise, in [0, 360)] at each ENU position
    (n, 3) [m] of a horizontal ENU direction (n, >= 2) (e.g. a velocity; its z is ignored).

    ``heading_from_north_deg`` measures from the origin's north; the local north at the
    position's latitude/longitude (``enu_to_geodetic``) is turned from it by the meridian
    convergence. The direction, a vector of the origin's tangent plane, is expressed in the
    local east/north/up frame at the position (``local_axes``): its horizontal part is the
    direction in which the position's latitude/longitude move along it (the azimuth of a
    short step along it)."""
    lat, lon, _ = enu_to_geodetic(np.atleast_2d(pos), origin)
    return azimuths_deg(local_axes(lat, lon, origin), direction)


__all__ = [
    "azimuths_deg",
    "directions_of",
    "enu_to_geodetic",
    "geodetic_to_enu",
    "heading_from_north_deg",
    "local_axes",
    "true_azimuth_deg",
]
