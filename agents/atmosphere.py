"""Standard atmosphere and the pressure-level <-> altitude map (2.11).

All quantities SI: z in m (geometric = geopotential, flat earth), p in Pa, T in K, rho in kg/m^3.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

G0 = 9.80665  # standard gravity [m/s^2]
P0 = 101325.0  # sea-level standard pressure [Pa]
T0 = 288.15  # sea-level standard temperature [K]
LAPSE_ISA = 0.0065  # ISA troposphere lapse rate [K/m]
LAPSE_THESIS_PRINTED = 0.006  # the value printed in the thesis under (2.11)
M_AIR = 0.0289644  # molar mass of dry air [kg/mol]
R_UNIVERSAL = 8.31447  # perfect gas constant [J/(mol K)]
R_DRY = 287.05  # specific gas constant of dry air used with Omega, Sec. 2.4 [J/(kg K)]
Z_TROPOPAUSE = 11000.0  # [m]


def altitude_from_pressure(p: ArrayLike, lapse: float = LAPSE_ISA) -> NDArray[np.float64]:
    """Altitude of a pressure level by (2.11): z = T0/L (1 - (p/p0)^(R L / (g M))).

    The thesis prints L = 0.006 K/m, but the altitudes it labels in Fig. 2.1 (4.5301, 4.8653,
    5.2131 km, ...) are those of the 575, 550, 525 hPa levels with the ISA value 0.0065; the
    default is therefore ISA (pinned in tests/test_atmosphere.py).
    """
    p = np.asarray(p, dtype=float)
    return T0 / lapse * (1.0 - (p / P0) ** (R_UNIVERSAL * lapse / (G0 * M_AIR)))


def pressure_from_altitude(z: ArrayLike, lapse: float = LAPSE_ISA) -> NDArray[np.float64]:
    """Inverse of (2.11)."""
    z = np.asarray(z, dtype=float)
    return P0 * (1.0 - lapse * z / T0) ** (G0 * M_AIR / (R_UNIVERSAL * lapse))


def temperature_at_pressure(p: ArrayLike, lapse: float = LAPSE_ISA) -> NDArray[np.float64]:
    """T = T0 (p/p0)^(R L/(g M)): the linear-lapse temperature behind (2.11) at pressure p."""
    p = np.asarray(p, dtype=float)
    return T0 * (p / P0) ** (R_UNIVERSAL * lapse / (G0 * M_AIR))


def isa_temperature(z: ArrayLike) -> NDArray[np.float64]:
    """ISA temperature: troposphere lapse, isothermal lower stratosphere above 11 km."""
    z = np.asarray(z, dtype=float)
    return T0 - LAPSE_ISA * np.minimum(z, Z_TROPOPAUSE)


def isa_pressure(z: ArrayLike) -> NDArray[np.float64]:
    """ISA pressure, troposphere plus isothermal layer (equals (2.11) inverse below 11 km)."""
    z = np.asarray(z, dtype=float)
    zt = np.minimum(z, Z_TROPOPAUSE)
    p = pressure_from_altitude(zt)
    t_trop = T0 - LAPSE_ISA * Z_TROPOPAUSE
    above = np.maximum(z - Z_TROPOPAUSE, 0.0)
    return p * np.exp(-G0 * M_AIR * above / (R_UNIVERSAL * t_trop))


def isa_density(z: ArrayLike) -> NDArray[np.float64]:
    """Air density rho(z) [kg/m^3] of the ISA (SPEC: 'ISA troposphere')."""
    return isa_pressure(z) * M_AIR / (R_UNIVERSAL * isa_temperature(z))


_P_EXP = G0 * M_AIR / (R_UNIVERSAL * LAPSE_ISA)
_T_TROP = T0 - LAPSE_ISA * Z_TROPOPAUSE


def isa_density_at(z: float) -> float:
    """:func:`isa_density` at one altitude, in scalar arithmetic (the hot path of one
    aircraft's control step): rho = p M / (R T), p = p0 (T/T0)^(g M / (R L)) below 11 km and
    decaying as exp(-g M (z - 11 km) / (R T_11)) above."""
    zt = min(z, Z_TROPOPAUSE)
    t = T0 - LAPSE_ISA * zt
    p = P0 * (t / T0) ** _P_EXP
    if z > Z_TROPOPAUSE:
        p *= math.exp(-G0 * M_AIR * (z - Z_TROPOPAUSE) / (R_UNIVERSAL * _T_TROP))
    return p * M_AIR / (R_UNIVERSAL * t)


def density_from_pressure_temperature(p: ArrayLike, temp: ArrayLike) -> NDArray[np.float64]:
    """rho = p / (R_dry T), Sec. 2.4 (used with the forecast temperature)."""
    return np.asarray(p, dtype=float) / (R_DRY * np.asarray(temp, dtype=float))


def vertical_wind_from_omega(
    omega: ArrayLike, p: ArrayLike, temp: ArrayLike, g: float = G0
) -> NDArray[np.float64]:
    """Vertical wind wz = -Omega / (rho g), Omega in Pa/s (Sec. 2.4)."""
    rho = density_from_pressure_temperature(p, temp)
    return -np.asarray(omega, dtype=float) / (rho * g)
