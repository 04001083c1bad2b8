"""(2.11), ISA density and the Omega -> wz conversion of Sec. 2.4."""

import numpy as np
import pytest

from agents.atmosphere import (
    LAPSE_THESIS_PRINTED,
    altitude_from_pressure,
    isa_density,
    pressure_from_altitude,
    vertical_wind_from_omega,
)
from fleet.world.wind.grid import WindGrid, rap_pressure_levels


def test_rap_levels_are_37_from_1000_to_100_hpa():
    p = rap_pressure_levels()
    assert len(p) == 37
    assert p[0] == 100000.0 and p[-1] == 10000.0
    assert np.all(np.diff(p) == -2500.0)


def test_levels_map_to_the_altitudes_of_fig_2_1():
    # Fig. 2.1 labels its panels z = 4.5301 ... 7.1856 km: the 575 ... 400 hPa levels by (2.11)
    # with the ISA lapse rate 0.0065 K/m (the 0.006 printed under (2.11) does not give them).
    p = 57500.0 - 2500.0 * np.arange(8)
    fig21 = np.array([4.5301, 4.8653, 5.2131, 5.5746, 5.951, 6.3438, 6.7547, 7.1856])
    z = altitude_from_pressure(p) / 1e3
    np.testing.assert_allclose(z, fig21, atol=1.5e-4)
    z_printed = altitude_from_pressure(p, lapse=LAPSE_THESIS_PRINTED) / 1e3
    assert np.max(np.abs(z_printed - fig21)) > 0.01


def test_2_11_closed_form_values_and_inverse():
    # z(p) = T0/L (1 - (p/p0)^(R L / (g M))) evaluated by hand for p = 50000 Pa:
    expo = 8.31447 * 0.0065 / (9.80665 * 0.0289644)
    expected = 288.15 / 0.0065 * (1 - (50000 / 101325) ** expo)
    assert altitude_from_pressure(50000.0) == pytest.approx(expected, rel=1e-14)
    assert expected == pytest.approx(5574.5, abs=0.5)
    p = rap_pressure_levels()
    np.testing.assert_allclose(pressure_from_altitude(altitude_from_pressure(p)), p, rtol=1e-12)


def test_grid_levels_are_the_formula_altitudes():
    g = WindGrid.covering(0, 50e3, 0, 50e3)
    np.testing.assert_array_equal(g.z_m, altitude_from_pressure(rap_pressure_levels()))
    assert np.all(np.diff(g.z_m) > 0)
    assert g.z_m[0] == pytest.approx(110.9, abs=0.5)  # 1000 hPa
    assert g.spacing_m == 13e3


def test_isa_density_known_values():
    # ICAO standard atmosphere at geopotential altitude (flat earth: z is geopotential):
    # rho(0) = 1.2250, rho(5 km) = 0.73612, rho(11 km) = 0.36392, rho(15 km) = 0.19367 kg/m^3
    assert isa_density(0.0) == pytest.approx(1.2250, rel=1e-4)
    assert isa_density(5000.0) == pytest.approx(0.73612, rel=1e-4)
    assert isa_density(11000.0) == pytest.approx(0.36392, rel=1e-4)
    assert isa_density(15000.0) == pytest.approx(0.19367, rel=1e-4)


def test_omega_to_wz_known_values():
    # rho = p / (R_dry T) = 50000 / (287.05 * 252.0) = 0.691207 kg/m^3
    # wz = -Omega / (rho g): Omega = -1 Pa/s (rising air) -> +0.147527 m/s
    wz = vertical_wind_from_omega(-1.0, 50000.0, 252.0)
    assert wz == pytest.approx(1.0 / (50000.0 / (287.05 * 252.0) * 9.80665), rel=1e-12)
    assert wz == pytest.approx(0.147527, rel=1e-5)
    # sea level, 288.15 K, Omega = +2 Pa/s (sinking): rho = 1.225012 -> wz = -0.166483 m/s
    assert vertical_wind_from_omega(2.0, 101325.0, 288.15) == pytest.approx(-0.166483, rel=1e-5)
    # linear in Omega, vectorized
    np.testing.assert_allclose(
        vertical_wind_from_omega(np.array([-1.0, 0.0, 3.0]), 50000.0, 252.0),
        np.array([1.0, 0.0, -3.0]) * 0.147527,
        rtol=1e-5,
    )


def test_scalar_density_equals_the_array_one():
    from agents.atmosphere import isa_density, isa_density_at

    z = np.linspace(-100.0, 20000.0, 2021)
    np.testing.assert_allclose([isa_density_at(float(a)) for a in z], isa_density(z), rtol=1e-14)
