"""ENU <-> geodetic at the edges: flat-earth altitude, round trip, headings."""

import numpy as np
import pymap3d

from comms.geodetic import enu_to_geodetic, geodetic_to_enu, heading_from_north_deg

MILAN = (45.46, 9.19, 120.0)


def test_round_trip_within_a_tenth_of_a_millimetre_over_400_km() -> None:
    rng = np.random.default_rng(3)
    p = np.column_stack(
        [rng.uniform(-3e5, 3e5, 500), rng.uniform(-3e5, 3e5, 500), rng.uniform(0, 13e3, 500)]
    )
    lat, lon, alt = enu_to_geodetic(p, MILAN)
    assert np.abs(geodetic_to_enu(lat, lon, alt, MILAN) - p).max() < 1e-4


def test_altitude_is_the_origin_altitude_plus_z_and_lat_lon_are_the_tangent_plane() -> None:
    p = np.array([[85e3 / np.sqrt(2), 85e3 / np.sqrt(2), 6000.0]])
    lat, lon, alt = enu_to_geodetic(p, MILAN)
    assert alt[0] == 6120.0
    la, lo, h = pymap3d.enu2geodetic(p[0, 0], p[0, 1], 0.0, *MILAN, deg=True)
    assert (lat[0], lon[0]) == (la, lo)
    assert 560 < h - MILAN[2] < 575  # the drop the flat-earth altitude leaves out: d^2 / 2R


def test_lat_lon_are_pymap3d_s_to_the_bit_anywhere() -> None:
    """enu_to_geodetic's own copy of pymap3d's enu2geodetic gives the same bits, at five
    origins (the equator, 89 N, below sea level) from 1 km to 2000 km out, and falls back to
    pymap3d at the earth's axis (the origin at a pole: hxy = 0)."""
    from pymap3d.ellipsoid import Ellipsoid

    from comms.geodetic import _A, _B

    wgs84 = Ellipsoid.from_name("wgs84")
    assert (wgs84.semimajor_axis, wgs84.semiminor_axis) == (_A, _B)
    rng = np.random.default_rng(11)
    for origin in [MILAN, (0.0, 0.0, 0.0), (-33.9, 151.2, 10.0), (89.0, -120.0, 0.0),
                   (52.3, 4.76, -3.0)]:  # fmt: skip
        for scale in (1e3, 1e5, 2e6):
            p = rng.normal(0.0, scale, (300, 3))
            lat, lon, _ = enu_to_geodetic(p, origin)
            la, lo, _ = pymap3d.enu2geodetic(p[:, 0], p[:, 1], 0.0 * p[:, 0], *origin, deg=True)
            assert np.array_equal(lat, la) and np.array_equal(lon, lo)
    pole = (90.0, 0.0, 0.0)
    e, zero = np.array([0.0, 1e3]), np.zeros(2)
    lat, lon, _ = enu_to_geodetic(np.column_stack([e, zero, zero]), pole)
    la, lo, _ = pymap3d.enu2geodetic(e, zero, zero, *pole, deg=True)
    assert np.array_equal(lat, la) and np.array_equal(lon, lo) and lat[0] == 90.0


def test_heading_from_north_clockwise() -> None:
    psi = np.array([0.0, np.pi / 2, np.pi, -np.pi / 2, np.pi / 4])  # east, north, west, south
    assert np.allclose(heading_from_north_deg(psi), [90.0, 0.0, 270.0, 180.0, 45.0])
