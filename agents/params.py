"""Aircraft parameters and the presets of thesis Sec. 5.5.

Every field is SI (kg, m^2, m/s, m/s^2, N, rad). A field may also hold a numpy array of shape (K,)
(see :func:`stack`) so that the model functions evaluate K aircraft at once.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import KW_ONLY, dataclass
from typing import Literal

import numpy as np

from agents.units import M_PER_FT, MS_PER_KMH

ModelKind = Literal["simple", "complex"]


@dataclass(frozen=True)
class AircraftParams:
    """Physical parameters and limit bounds (2.4)-(2.10) of one aircraft (or K stacked)."""

    model: ModelKind
    mass_kg: float  # initial mass m
    wing_area_m2: float  # S
    eta_kg_per_ns: float  # fuel-flow coefficient eta in m' = -eta T [kg/(N s)]
    # simple model (2.2): CD = CD0 + CD2 CL^2
    _: KW_ONLY
    cd0: float
    cd2: float
    # complex model (2.3): D = q S Cd (1 + b1 alpha + b2 alpha^2), L = q S Cl (1 + a alpha)
    cd: float
    cl: float
    b1: float
    b2: float
    a: float
    # limits (2.4)-(2.10)
    v_min_ms: float
    v_max_ms: float
    a_l_ms2: float  # longitudinal acceleration bound aL (2.5)
    a_n_ms2: float  # normal acceleration bound aN (2.9)
    thrust_min_n: float
    thrust_max_n: float
    phi_max_rad: float
    gamma_min_rad: float
    gamma_max_rad: float

    @functools.cached_property
    def a_z_ms2(self) -> float:
        """Vertical acceleration bound aZ = aN - aL sin(gamma_max), Sec. 2.3 below (2.10).

        The guarantee behind it needs the largest |sin(gamma)|, so with |gamma_min| > gamma_max
        the bound uses gamma_min (the thesis' values, -3/+5 deg, give its printed formula).
        Computed once per instance (the fields are frozen; the control step reads it often)."""
        g = np.maximum(np.sin(self.gamma_max_rad), -np.sin(self.gamma_min_rad))
        return self.a_n_ms2 - self.a_l_ms2 * g

    def replace(self, **changes: object) -> AircraftParams:
        return dataclasses.replace(self, **changes)


# Values the thesis leaves out -------------------------------------------------------------
# CD0, CD2 of the simple model: OpenAP drag polar of the Airbus A330-200 (wide-body twin),
#   openap/data/dragpolar/a332.yml, clean configuration: cd0 = 0.022, k = 0.041
#   (J. Sun, J. M. Hoekstra, J. Ellerbroek, "OpenAP: An open-source aircraft performance model
#   for air transportation studies and simulations", Aerospace 7(8):104, 2020).
# eta: cruise thrust-specific fuel consumption of the CF6-80E1 (A330 engine), 0.567 lb/(lbf h)
#   = 0.567 * 0.45359237 / (4.4482216 * 3600) = 1.606e-5 kg/(N s)
#   (ICAO/Jane's Aero-Engines cruise SFC; the OpenAP/ICAO EEDB take-off value 2.767 kg/s at
#   287.04 kN, i.e. 9.6e-6 kg/(N s), is the sea-level bound below it).
OPENAP_A332_CD0 = 0.022
OPENAP_A332_CD2 = 0.041
ETA_CF6_80E1_CRUISE = 0.567 * 0.45359237 / (4.4482216 * 3600.0)

_COMMON = dict(
    mass_kg=150e3,
    wing_area_m2=0.28e3,
    eta_kg_per_ns=ETA_CF6_80E1_CRUISE,
    a_l_ms2=2 * M_PER_FT,
    a_n_ms2=5 * M_PER_FT,
    thrust_max_n=2 * 276e3,
    thrust_min_n=2 * 276e3 / 200,
    phi_max_rad=math.radians(40.0),
    gamma_min_rad=math.radians(-3.0),
    gamma_max_rad=math.radians(5.0),
    cd0=OPENAP_A332_CD0,
    cd2=OPENAP_A332_CD2,
    cd=0.026,
    cl=0.24,
    b1=12.6,
    b2=377.0,
    a=59.0,
)

PRESETS: dict[str, AircraftParams] = {
    # Sec. 5.5.1, Simulation 1: simple model (2.2)
    "thesis-sim1": AircraftParams(
        model="simple", v_min_ms=600 * MS_PER_KMH, v_max_ms=900 * MS_PER_KMH, **_COMMON
    ),
    # Sec. 5.5.2, Simulation 2 (and 3): complex model (2.3)
    "thesis-sim2": AircraftParams(
        model="complex", v_min_ms=650 * MS_PER_KMH, v_max_ms=910 * MS_PER_KMH, **_COMMON
    ),
}


def preset(name: str) -> AircraftParams:
    try:
        return PRESETS[name]
    except KeyError:
        raise KeyError(f"unknown aircraft preset {name!r} (known: {', '.join(PRESETS)})") from None


_NUMERIC = [f.name for f in dataclasses.fields(AircraftParams) if f.name != "model"]


def stack(params: list[AircraftParams]) -> AircraftParams:
    """Stack K parameter sets into one whose numeric fields are arrays of shape (K,).

    All must share the same model kind; the world groups aircraft by kind.
    """
    kinds = {p.model for p in params}
    if len(kinds) != 1:
        raise ValueError(f"cannot stack parameters of different models {sorted(kinds)}")
    cols = {n: np.array([getattr(p, n) for p in params], dtype=float) for n in _NUMERIC}
    return AircraftParams(model=params[0].model, **cols)
