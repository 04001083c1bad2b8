"""Aircraft parameters of an OpenAP aircraft type (``params = "openap:A320"``).

OpenAP (J. Sun, J. M. Hoekstra, J. Ellerbroek, "OpenAP: An open-source aircraft performance
model for air transportation studies and simulations", Aerospace 7(8):104, 2020) ships, per ICAO
type, the airframe data, a clean drag polar CD = CD0 + k CL^2, a turbofan thrust model and a fuel
flow model. The mapping onto :class:`agents.params.AircraftParams` (all SI; OpenAP's functions
take kt and ft, converted here):

* mass m = MTOW_SHARE x MTOW (unless given);
* wing area S, the clean polar CD0 = cd0, CD2 = k of the simple model (2.2);
* the complex model (2.3) keeps the thesis' lift curve L = q S Cl (1 + a alpha) (OpenAP has no
  lift curve) and takes its drag from the polar at that lift, CD(alpha) = CD0 + k Cl^2
  (1 + a alpha)^2, which (2.3)'s D = q S Cd (1 + b1 alpha + b2 alpha^2) is exactly with
  Cd = CD0 + k Cl^2, b1 = 2 k Cl^2 a / Cd, b2 = k Cl^2 a^2 / Cd (:func:`complex_drag`);
* the model's thrust bound (2.6) is a constant; OpenAP's maximum thrust lapses with altitude
  (and speed). Tmax is the least of OpenAP's level-flight maximum thrust (``Thrust.cruise``,
  the climb rating at zero climb rate, the lowest of its climb ratings) over the aircraft's
  altitude span and [Vmin, Vmax]: the bound holds wherever it flies;
* eta = fuel flow / thrust (m' = -eta T) of OpenAP's ``FuelFlow.enroute`` in level,
  unaccelerated flight at the type's cruise altitude and Mach (its ``cruise`` entry), thrust =
  ``Drag.clean`` there;
* Vmax is the least of VMO (a CAS) and MMO as true air speeds over the span: VMO at the lowest
  altitude (its TAS grows with altitude), MMO at the highest (the speed of sound falls);
* Vmin: OpenAP has no stall speed or CLmax. Vmin is the clean minimum-drag speed (best L/D,
  CL = sqrt(CD0 / CD2); Airbus' "green dot", the lowest speed flown clean) of the type's polar,
  wing area and mass, at the highest altitude of the span (where it is fastest);
* from the thesis preset ``thesis-sim2`` (OpenAP has none of them): the bank bound, the path
  angle bounds, the accelerations aL and aN, the lift curve Cl, a, and Tmin = Tmax / 200 (the
  thesis' ratio).

Only OpenAP's packaged data is read; the results are cached per argument set.
"""

from __future__ import annotations

import functools
import math
import warnings
from dataclasses import dataclass
from typing import Any

import numpy as np

from agents.atmosphere import G0, isa_density
from agents.params import PRESETS, AircraftParams, ModelKind
from agents.units import M_PER_FT

PREFIX = "openap:"
MTOW_SHARE = 0.7  # mass / MTOW; the thesis' A330-200 flies at 150 t of OpenAP's 230 t (0.65)
FALLBACK = PRESETS["thesis-sim2"]
FALLBACK_NAME = "thesis-sim2"
# AircraftParams fields taken from FALLBACK, not from OpenAP
FALLBACK_FIELDS = (
    "cl",
    "a",
    "a_l_ms2",
    "a_n_ms2",
    "phi_max_rad",
    "gamma_min_rad",
    "gamma_max_rad",
    "thrust_min_n",
)
THRUST_GRID_STEP_M = 25.0  # altitude step of the Tmax search
THRUST_GRID_SPEEDS = 41  # speeds of the Tmax search over [Vmin, Vmax]
KT = 0.514444  # m/s per knot (OpenAP's openap.aero.kts)
FT = M_PER_FT  # m per foot
# OpenAP's thrust model switches segments above 10000 ft and above 30000 ft
_THRUST_SEGMENTS_FT = (10000.0, 30000.0)


class AircraftTypeError(ValueError):
    """An OpenAP type that does not exist, lacks data, or cannot fly the asked altitudes."""


@dataclass(frozen=True)
class _Type:
    code: str  # OpenAP's (lower case)
    aircraft: dict[str, Any]
    drag: Any  # openap.Drag
    thrust: Any  # openap.Thrust
    fuel: Any  # openap.FuelFlow


def _openap() -> Any:
    import openap  # deferred: pandas-heavy, needed only for OpenAP types

    return openap


@functools.cache
def _load(code: str) -> _Type:
    """OpenAP's models of ``code`` (lower case), or AircraftTypeError saying what is missing."""
    op = _openap()
    if code not in op.prop.available_aircraft():
        raise AircraftTypeError(f"unknown OpenAP aircraft type {code.upper()!r}")
    ac = op.prop.aircraft(code)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            drag, thrust, fuel = op.Drag(code), op.Thrust(code), op.FuelFlow(code)
        except ValueError as e:  # OpenAP: no drag polar / engine for this type
            why = str(e).split(". ")[0]  # OpenAP's first sentence, without its synonym hint
            raise AircraftTypeError(f"OpenAP type {code.upper()!r} lacks data: {why}") from None
    for key in ("mtow", "vmo", "mmo", "ceiling"):
        if ac.get(key) is None:
            raise AircraftTypeError(f"OpenAP type {code.upper()!r} has no {key!r}")
    return _Type(code, ac, drag, thrust, fuel)


@functools.lru_cache(maxsize=1)
def available_types() -> tuple[str, ...]:
    """The OpenAP types with every value the mapping needs (upper case, sorted)."""
    out = []
    for code in _openap().prop.available_aircraft():
        try:
            _load(code)
        except AircraftTypeError:
            continue
        out.append(code.upper())
    return tuple(sorted(out))


def type_code(text: str) -> str:
    """The upper-case type of ``openap:A320`` or ``A320``; AircraftTypeError if not available."""
    code = text[len(PREFIX) :] if text.startswith(PREFIX) else text
    code = code.strip().upper()
    try:
        _load(code.lower())
    except AircraftTypeError as e:
        known = ", ".join(available_types())
        if code.lower() in _openap().prop.available_aircraft():  # known to OpenAP, data missing
            raise AircraftTypeError(f"{e} (complete: {known})") from None
        raise AircraftTypeError(f"unknown OpenAP aircraft type {code!r} (known: {known})") from None
    return code


def describe(code: str) -> dict[str, Any]:
    """Name, MTOW [kg], ceiling [m], cruise altitude [m] and Mach, engine of a type."""
    t = _load(type_code(code).lower())
    a = t.aircraft
    return {
        "name": a["aircraft"],
        "mtow_kg": float(a["mtow"]),
        "ceiling_m": float(a["ceiling"]),
        "cruise_altitude_m": float(a["cruise"]["height"]),
        "cruise_mach": float(a["cruise"]["mach"]),
        "engine": f"{a['engine']['number']} x {a['engine']['default']}",
    }


def complex_drag(cd0: float, cd2: float, cl: float, a: float) -> tuple[float, float, float]:
    """(Cd, b1, b2) of (2.3) equal to the polar CD0 + CD2 CL^2 at CL = Cl (1 + a alpha)."""
    k_cl2 = cd2 * cl**2
    cd = cd0 + k_cl2
    return cd, 2.0 * k_cl2 * a / cd, k_cl2 * a**2 / cd


def vmax_ms(code: str, z_lo_m: float, z_hi_m: float) -> float:
    """The least TAS of VMO and MMO over [z_lo, z_hi] [m/s] (OpenAP's ISA conversions)."""
    op = _openap()
    a = _load(type_code(code).lower()).aircraft
    vmo = float(op.aero.cas2tas(a["vmo"] * KT, z_lo_m))
    mmo = float(a["mmo"] * op.aero.vsound(z_hi_m))
    return min(vmo, mmo)


def vmin_ms(mass_kg: float, wing_area_m2: float, cd0: float, cd2: float, z_m: float) -> float:
    """Minimum-drag speed of the polar in level flight at z: CL = sqrt(CD0/CD2) holds m g."""
    cl_md = math.sqrt(cd0 / cd2)
    return math.sqrt(2.0 * mass_kg * G0 / (float(isa_density(z_m)) * wing_area_m2 * cl_md))


def thrust_grid(z_lo_m: float, z_hi_m: float, v_lo_ms: float, v_hi_ms: float) -> tuple:
    """The (altitude [m], TAS [m/s]) grid of the Tmax search: THRUST_GRID_STEP_M apart in
    altitude with both ends and the points just above OpenAP's thrust segment switches."""
    n = max(2, int(math.ceil((z_hi_m - z_lo_m) / THRUST_GRID_STEP_M)) + 1)
    z = np.linspace(z_lo_m, z_hi_m, n)
    for s_ft in _THRUST_SEGMENTS_FT:
        above = s_ft * FT * (1 + 1e-9)
        if z_lo_m <= above <= z_hi_m:
            z = np.append(z, above)
    v = np.linspace(v_lo_ms, v_hi_ms, THRUST_GRID_SPEEDS)
    return np.sort(z), v


def max_thrust_n(code: str, z_m: Any, tas_ms: Any) -> np.ndarray:
    """OpenAP's level-flight maximum thrust [N] at altitudes z [m], true air speeds [m/s]."""
    t = _load(type_code(code).lower()).thrust
    return np.asarray(t.cruise(np.asarray(tas_ms) / KT, np.asarray(z_m) / FT), dtype=float)


def cruise_eta(code: str, mass_kg: float) -> float:
    """eta = fuel flow / thrust [kg/(N s)] in level flight at the type's cruise altitude and
    Mach (OpenAP's FuelFlow.enroute and Drag.clean)."""
    op = _openap()
    t = _load(type_code(code).lower())
    h = float(t.aircraft["cruise"]["height"])
    tas_kt = float(op.aero.mach2tas(t.aircraft["cruise"]["mach"], h)) / KT
    thrust = float(t.drag.clean(mass=mass_kg, tas=tas_kt, alt=h / FT))
    fuel = float(t.fuel.enroute(mass=mass_kg, tas=tas_kt, alt=h / FT))
    return fuel / thrust


@functools.lru_cache(maxsize=256)
def type_params(
    code: str,
    model: ModelKind,
    z_lo_m: float,
    z_hi_m: float,
    mass_kg: float | None = None,
) -> AircraftParams:
    """The parameters of OpenAP type ``code`` (``A320`` or ``openap:A320``) for an aircraft
    flying between the altitudes z_lo..z_hi [m] (see the module docstring for the mapping)."""
    code = type_code(code)
    t = _load(code.lower())
    if not 0.0 <= z_lo_m <= z_hi_m:
        raise AircraftTypeError(f"need 0 <= lowest <= highest altitude, got {z_lo_m}, {z_hi_m} m")
    ceiling = float(t.aircraft["ceiling"])
    if z_hi_m > ceiling:
        raise AircraftTypeError(
            f"{code} flies up to {z_hi_m / 1e3:g} km, above its OpenAP ceiling {ceiling / 1e3:g} km"
        )
    m = MTOW_SHARE * float(t.aircraft["mtow"]) if mass_kg is None else float(mass_kg)
    s = float(t.aircraft["wing"]["area"])
    cd0, cd2 = float(t.drag.polar["clean"]["cd0"]), float(t.drag.polar["clean"]["k"])
    v_lo = vmin_ms(m, s, cd0, cd2, z_hi_m)
    v_hi = vmax_ms(code, z_lo_m, z_hi_m)
    if not v_lo < v_hi:
        raise AircraftTypeError(
            f"{code} at {m / 1e3:g} t has no speed range over {z_lo_m / 1e3:g}-{z_hi_m / 1e3:g} "
            f"km: minimum-drag speed {v_lo * 3.6:.0f} km/h at the top >= VMO/MMO "
            f"{v_hi * 3.6:.0f} km/h"
        )
    z, v = thrust_grid(z_lo_m, z_hi_m, v_lo, v_hi)
    tmax = float(max_thrust_n(code, z[:, None], v[None, :]).min())
    f = FALLBACK
    cd, b1, b2 = complex_drag(cd0, cd2, f.cl, f.a)
    return AircraftParams(
        model=model,
        mass_kg=m,
        wing_area_m2=s,
        eta_kg_per_ns=cruise_eta(code, m),
        cd0=cd0,
        cd2=cd2,
        cd=cd,
        cl=f.cl,
        b1=b1,
        b2=b2,
        a=f.a,
        v_min_ms=v_lo,
        v_max_ms=v_hi,
        a_l_ms2=f.a_l_ms2,
        a_n_ms2=f.a_n_ms2,
        thrust_min_n=tmax * (f.thrust_min_n / f.thrust_max_n),
        thrust_max_n=tmax,
        phi_max_rad=f.phi_max_rad,
        gamma_min_rad=f.gamma_min_rad,
        gamma_max_rad=f.gamma_max_rad,
    )


__all__ = [
    "FALLBACK_FIELDS",
    "MTOW_SHARE",
    "PREFIX",
    "AircraftTypeError",
    "available_types",
    "complex_drag",
    "cruise_eta",
    "describe",
    "max_thrust_n",
    "thrust_grid",
    "type_code",
    "type_params",
    "vmax_ms",
    "vmin_ms",
]
