"""Scenario files (TOML) -> validated, typed objects in SI units.

A scenario file uses the units named in its keys (``x_km``, ``speed_kmh``, ``t_s``,
``phi_max_deg``, ...); everything returned here is SI (m, s, m/s, rad, kg, N), but for the
separation minima, kept in the file's NM and ft with SI properties (:class:`SeparationConfig`).

Validation runs in two passes and reports exactly one error, the first, as a
:class:`ScenarioError` whose ``str`` is one line ``"<file>: <key path>: <reason>"``:

1. structure and types, by pydantic (unknown keys, missing keys, a string or a boolean where a
   number is expected, NaN/inf);
2. semantics, by :func:`_build` (ranges, thesis limits (2.4)-(2.10), TW ordering, presets).

Wind model units (thesis Sec. 5.5, (2.12)): t in s, distances in m, z in km inside
k(z) = z/3 + 5 and kz(z) = 0.5 (z/3 + 5), wind standard deviation in km/h.
"""

from __future__ import annotations

import datetime
import difflib
import importlib.resources
import math
import os
import pathlib
import re
import tomllib
import typing
from dataclasses import KW_ONLY, dataclass
from importlib.resources.abc import Traversable
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, ValidationError

from agents.params import PRESETS, AircraftParams
from agents.programs import PROGRAM_NAMES
from agents.units import M_PER_FT, M_PER_NM, MS_PER_KMH

__all__ = [
    "ALT_MAX_M",
    "ALT_MIN_M",
    "AircraftConfig",
    "ControllerConfig",
    "InitialState",
    "Origin",
    "Scenario",
    "ScenarioError",
    "SeparationConfig",
    "TargetWindow",
    "WindConfig",
    "TrafficConfig",
    "WorldConfig",
    "load_scenario",
    "parse_scenario",
    "resolve_scenario_path",
    "shipped_scenarios",
]

# The wind grid spans the 37 pressure levels 1000..100 hPa, i.e. about 0.1..15.8 km by (2.11).
ALT_MIN_M = 0.0
ALT_MAX_M = 15_000.0
MIN_SUBSTEPS = 10  # RK4 sub-step at most Ts/10

MODELS = ("simple", "complex")
PROGRAMS = PROGRAM_NAMES  # agents.programs: the table of Chapter 5's programs
SCENARIO_RULES = ("finite-horizon", "receding")  # (5.15); (5.18)/(5.21)
WIND_MODELS = ("ar-rls", "field", "ar1", "none", "ensemble")  # Sec. 5.2.2.1, 5.2.2.3, 5.2.2.2
DREFS = ("timed", "shortest")
HOLDS = ("inputs", "linearized")
WIND_PRESETS = ("thesis", "calm", "forecast-only", "stochastic-only")
AVOIDANCE = ("none", "mpc", "mvp")  # conflict resolution: none, in the MPC, MVP tracked by it


# --------------------------------------------------------------------------------------------
# Errors


class ScenarioError(Exception):
    """A scenario file that cannot be used: ``file``, the ``key`` path and the ``reason``.

    ``key`` is a dotted path with list indices (``aircraft[0].tws[1].t_s``), or one of
    ``(file)`` (cannot be read / found) and ``(toml)`` (TOML syntax error).
    """

    def __init__(self, file: str, key: str, reason: str) -> None:
        file, key, reason = (_one_line(str(s)) for s in (file, key, reason))
        super().__init__(file, key, reason)  # args kept so the error pickles across processes
        self.file = file
        self.key = key
        self.reason = reason

    def __str__(self) -> str:
        return f"{self.file}: {self.key}: {self.reason}"


def _one_line(s: str) -> str:
    return " ".join(s.split())


class _SemanticError(Exception):
    def __init__(self, key: str, reason: str) -> None:
        super().__init__(key, reason)
        self.key = key
        self.reason = reason


# --------------------------------------------------------------------------------------------
# Typed output (SI)


@dataclass(frozen=True)
class Origin:
    """Geodetic origin of the local ENU frame."""

    lat_deg: float
    lon_deg: float
    alt_m: float


@dataclass(frozen=True)
class TargetWindow:
    """A Target Window (Chapter 4): centre (x, y, z) crossed at t_s within the tolerances."""

    x_m: float
    y_m: float
    z_m: float
    t_s: float
    _: KW_ONLY
    half_width_m: float
    half_height_m: float
    time_tol_s: float

    @property
    def position(self) -> np.ndarray:
        return np.array([self.x_m, self.y_m, self.z_m], dtype=float)


@dataclass(frozen=True)
class InitialState:
    """Initial position [m] and velocity [m/s] in ENU (x east, y north, z up). ``frame`` "air":
    the velocity is the air-relative one (TAS vector, the thesis' x4..x6); "ground": it is the
    inertial velocity, and the world starts the aircraft with air velocity = it minus the truth
    wind there (established on a reference that starts with this velocity)."""

    position_m: tuple[float, float, float]
    velocity_ms: tuple[float, float, float]
    frame: Literal["air", "ground"] = "air"

    def __post_init__(self) -> None:
        if self.frame not in ("air", "ground"):
            raise ValueError(
                f"initial velocity frame must be 'air' or 'ground', got {self.frame!r}"
            )

    @property
    def speed_ms(self) -> float:
        return math.sqrt(sum(v * v for v in self.velocity_ms))

    @property
    def heading_rad(self) -> float:
        """psi, from the x axis counter-clockwise, in [0, 2 pi)."""
        vx, vy, _ = self.velocity_ms
        return math.atan2(vy, vx) % (2.0 * math.pi)

    @property
    def path_angle_rad(self) -> float:
        """gamma = asin(vz / V)."""
        v = self.speed_ms
        if v == 0.0:
            return 0.0
        return math.asin(max(-1.0, min(1.0, self.velocity_ms[2] / v)))


@dataclass(frozen=True)
class ControllerConfig:
    """Scenario MPC settings (Chapter 5). ``scenarios``: "finite-horizon" = N by (5.15),
    "receding" = N by (5.18)/(5.21), or an explicit N."""

    ts_s: float
    horizon: int
    program: str
    epsilon: float
    _: KW_ONLY
    beta: float
    scenarios: str | int
    wind_model: str
    ar_order: int
    forgetting: float
    noise_variance: str = "innovations"  # AR-RLS lambda^2: "innovations" | "thesis"
    avoidance: str = "none"  # conflict resolution: "none" | "mpc" | "mvp"


@dataclass(frozen=True)
class AircraftConfig:
    id: str
    model: str
    params_preset: str
    params: AircraftParams
    _: KW_ONLY
    speed_ms: float
    initial: InitialState
    tws: tuple[TargetWindow, ...]
    controller: ControllerConfig
    dref: str
    turn_radius_m: float | None
    vertical_radius_m: float | None
    mass_error_std: float = 0.0  # std of delta_m, Ch. 6: the controller knows m / delta_m


@dataclass(frozen=True)
class WindConfig:
    """Truth wind: forecast + stochastic field (2.12)-(2.13)."""

    preset: str
    step_s: float
    margin_m: float
    forecast_interval_s: float
    _: KW_ONLY
    jet_speed_ms: float | None
    jet_direction_rad: float | None
    stochastic_scale: float
    forecast: str = "synthetic"  # "synthetic" | "grib2"
    grib2: tuple[str, ...] = ()  # GRIB2 paths (relative ones joined to the scenario's folder)
    start_utc: datetime.datetime | None = None  # UTC time of t = 0 (None: first valid time)


@dataclass(frozen=True)
class WorldConfig:
    substeps: int
    hold: str  # "inputs": original inputs held over Ts; "linearized": u held (continuous FL)
    position_noise_m: float
    velocity_noise_ms: float


DEFAULT_TRAFFIC_RANGE_NM = 150.0


@dataclass(frozen=True)
class TrafficConfig:
    """ADS-B reception: an agent's traffic picture holds the aircraft within ``range_m`` (slant
    range in the ENU frame; None = unlimited)."""

    range_m: float | None = DEFAULT_TRAFFIC_RANGE_NM * M_PER_NM


DEFAULT_SEPARATION_H_NM = 5.0
DEFAULT_SEPARATION_V_FT = 1000.0
DEFAULT_SEPARATION_LOOKAHEAD_S = 300.0


@dataclass(frozen=True)
class SeparationConfig:
    """The scenario's separation minima (the protected zone's radius h and half-height v) and
    conflict-detection look-ahead (agents.detection), fleet analyze's and fleet montecarlo's
    defaults. In the file's NM and ft; ``h_m`` and ``v_m`` in SI."""

    h_nm: float = DEFAULT_SEPARATION_H_NM
    v_ft: float = DEFAULT_SEPARATION_V_FT
    lookahead_s: float = DEFAULT_SEPARATION_LOOKAHEAD_S

    @property
    def h_m(self) -> float:
        return self.h_nm * M_PER_NM

    @property
    def v_m(self) -> float:
        return self.v_ft * M_PER_FT

    def override(
        self,
        h_nm: float | None = None,
        v_ft: float | None = None,
        lookahead_s: float | None = None,
    ) -> SeparationConfig:
        """These values, but for those given (not None): a command line's over a scenario's."""
        return SeparationConfig(
            h_nm=self.h_nm if h_nm is None else h_nm,
            v_ft=self.v_ft if v_ft is None else v_ft,
            lookahead_s=self.lookahead_s if lookahead_s is None else lookahead_s,
        )


@dataclass(frozen=True)
class Scenario:
    name: str
    seed: int
    duration_s: float
    origin: Origin
    _: KW_ONLY
    wind: WindConfig
    world: WorldConfig
    aircraft: tuple[AircraftConfig, ...]
    source: str
    text: str  # the file content verbatim (logged as run metadata)
    traffic: TrafficConfig = TrafficConfig()  # noqa: RUF009 (frozen, immutable)
    separation: SeparationConfig = SeparationConfig()  # noqa: RUF009 (frozen, immutable)


# --------------------------------------------------------------------------------------------
# File schema (structure and types only; units as in the file)


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True, allow_inf_nan=False, frozen=True)


class _OriginIn(_Strict):
    lat_deg: float = 0.0
    lon_deg: float = 0.0
    alt_m: float = 0.0


class _ScenarioIn(_Strict):
    name: str
    seed: int
    duration_s: float
    origin: _OriginIn = _OriginIn()


class _WindIn(_Strict):
    preset: Literal["thesis", "calm", "forecast-only", "stochastic-only"] = "thesis"
    step_s: float = 5.0
    margin_km: float = 50.0
    forecast_interval_s: float = 3600.0
    jet_speed_kmh: float | None = None
    jet_direction_deg: float | None = None
    stochastic_scale: float = 1.0
    forecast: Literal["synthetic", "grib2"] = "synthetic"
    grib2: list[str] = []
    start_utc: str | None = None


class _WorldIn(_Strict):
    substeps: int = 10
    hold: Literal["inputs", "linearized"] = "inputs"
    position_noise_m: float = 0.0
    velocity_noise_ms: float = 0.0


class _TrafficIn(_Strict):
    range_nm: float | Literal["unlimited"] = DEFAULT_TRAFFIC_RANGE_NM


class _SeparationIn(_Strict):
    h_nm: float = DEFAULT_SEPARATION_H_NM
    v_ft: float = DEFAULT_SEPARATION_V_FT
    lookahead_s: float = DEFAULT_SEPARATION_LOOKAHEAD_S


class _InitialIn(_Strict):
    x_km: float
    y_km: float
    z_km: float
    vx_kmh: float
    vy_kmh: float
    vz_kmh: float
    velocity_frame: Literal["air", "ground"] = "air"


class _TWIn(_Strict):
    x_km: float
    y_km: float
    z_km: float
    t_s: float
    half_width_m: float = 1000.0
    half_height_m: float = 150.0
    time_tol_s: float = 10.0


class _ControllerIn(_Strict):
    Ts_s: float = 2.0
    horizon: int = 20
    program: Literal[PROGRAM_NAMES] = "componentwise"
    epsilon: float = 0.1
    beta: float = 1e-6
    scenarios: Any = "receding"  # str | int, checked in _build (a union would split the error)
    wind_model: Literal["ar-rls", "field", "ar1", "none", "ensemble"] = "ar-rls"
    ar_order: int = 3
    forgetting: float = 0.992
    noise_variance: Literal["innovations", "thesis"] = "innovations"
    avoidance: Literal["none", "mpc", "mvp"] = "none"


class _AircraftIn(_Strict):
    id: str
    model: Literal["simple", "complex"]
    params: str
    speed_kmh: float
    initial: _InitialIn
    tws: list[_TWIn]
    controller: _ControllerIn = _ControllerIn()
    dref: Literal["timed", "shortest"] = "timed"
    turn_radius_km: float | None = None
    vertical_radius_km: float | None = None
    mass_error_std: float = 0.0
    # AircraftParams overrides (see _OVERRIDES)
    mass_kg: float | None = None
    wing_area_m2: float | None = None
    eta_kg_per_ns: float | None = None
    cd0: float | None = None
    cd2: float | None = None
    cd: float | None = None
    cl: float | None = None
    b1: float | None = None
    b2: float | None = None
    a: float | None = None
    v_min_kmh: float | None = None
    v_max_kmh: float | None = None
    a_l_fts2: float | None = None
    a_n_fts2: float | None = None
    thrust_min_kn: float | None = None
    thrust_max_kn: float | None = None
    phi_max_deg: float | None = None
    gamma_min_deg: float | None = None
    gamma_max_deg: float | None = None


class _FileIn(_Strict):
    scenario: _ScenarioIn
    wind: _WindIn = _WindIn()
    world: _WorldIn = _WorldIn()
    traffic: _TrafficIn = _TrafficIn()
    separation: _SeparationIn = _SeparationIn()
    aircraft: list[_AircraftIn]


# file key -> (AircraftParams field, factor to SI or "deg")
_OVERRIDES: dict[str, tuple[str, float | str]] = {
    "mass_kg": ("mass_kg", 1.0),
    "wing_area_m2": ("wing_area_m2", 1.0),
    "eta_kg_per_ns": ("eta_kg_per_ns", 1.0),
    "cd0": ("cd0", 1.0),
    "cd2": ("cd2", 1.0),
    "cd": ("cd", 1.0),
    "cl": ("cl", 1.0),
    "b1": ("b1", 1.0),
    "b2": ("b2", 1.0),
    "a": ("a", 1.0),
    "v_min_kmh": ("v_min_ms", MS_PER_KMH),
    "v_max_kmh": ("v_max_ms", MS_PER_KMH),
    "a_l_fts2": ("a_l_ms2", M_PER_FT),
    "a_n_fts2": ("a_n_ms2", M_PER_FT),
    "thrust_min_kn": ("thrust_min_n", 1e3),
    "thrust_max_kn": ("thrust_max_n", 1e3),
    "phi_max_deg": ("phi_max_rad", "deg"),
    "gamma_min_deg": ("gamma_min_rad", "deg"),
    "gamma_max_deg": ("gamma_max_rad", "deg"),
}


def override_field(key: str) -> str:
    """The AircraftParams field an aircraft override key of a scenario file sets."""
    return _OVERRIDES[key][0]


def override_values(p: AircraftParams) -> dict[str, float]:
    """The parameters as the aircraft override keys of a scenario file (in their units)."""
    out = {}
    for key, (field, factor) in _OVERRIDES.items():
        value = float(getattr(p, field))
        out[key] = math.degrees(value) if factor == "deg" else value / float(factor)
    return out


# --------------------------------------------------------------------------------------------
# Formatting helpers

_BARE_KEY = re.compile(r"^[A-Za-z0-9_-]+$")

# key suffix -> unit shown in messages
_UNITS = (
    ("_kmh", "km/h"),
    ("_km", "km"),
    ("_ms", "m/s"),
    ("_m2", "m^2"),
    ("_m", "m"),
    ("_s", "s"),
    ("_deg", "deg"),
    ("_kg", "kg"),
    ("_kn", "kN"),
    ("_fts2", "ft/s^2"),
    ("_kg_per_ns", "kg/(N s)"),
    ("_nm", "NM"),
    ("_ft", "ft"),
)


_UNION_MEMBER = re.compile(r"(float|int|str|bool|literal\[.*\])\Z")  # pydantic's union tags


def _key_path(loc: tuple[str | int, ...]) -> str:
    out = ""
    for part in loc:
        if isinstance(part, str) and out and _UNION_MEMBER.match(part):
            continue  # which member of a union failed: not a key of the file
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            name = part if _BARE_KEY.match(part) else '"' + part.replace('"', '\\"') + '"'
            out += ("." if out else "") + name
    return out or "(root)"


def _unit(key: str) -> str:
    for suffix, unit in sorted(_UNITS, key=lambda su: -len(su[0])):
        if key.endswith(suffix):
            return unit
    return ""


def _show(value: object, key: str = "") -> str:
    """A value as the user wrote it in TOML, with the unit of its key when numeric."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int | float):
        if isinstance(value, float) and math.isnan(value):
            text = "nan"
        elif isinstance(value, float) and math.isinf(value):
            text = "inf" if value > 0 else "-inf"
        else:
            text = repr(value)
        unit = _unit(key.rsplit(".", 1)[-1])
        return f"{text} {unit}" if unit else text
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, dict):
        return "a table"
    if isinstance(value, list):
        return "an array"
    return f"{value!s} ({type(value).__name__})"


def _inner_model(annotation: Any) -> type[BaseModel] | None:
    """The BaseModel inside ``annotation`` (unwrapping list[...] and X | None)."""
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return annotation
    for arg in typing.get_args(annotation):
        found = _inner_model(arg)
        if found is not None:
            return found
    return None


def _valid_keys(loc: tuple[str | int, ...]) -> list[str]:
    """Keys valid in the table at ``loc`` (a path of the file schema)."""
    cls: type[BaseModel] | None = _FileIn
    for part in loc:
        if isinstance(part, int):
            continue
        if cls is None or part not in cls.model_fields:
            return []
        cls = _inner_model(cls.model_fields[part].annotation)
    return list(cls.model_fields) if cls is not None else []


def _first_error(errors: list[Any]) -> Any:
    """The error to report: the first, except that a missing key is reported as the unknown key
    beside it when there is one (``x_m`` written for ``x_km``: the wrong unit key)."""
    first = errors[0]
    if first["type"] == "missing":
        table = tuple(first["loc"])[:-1]
        for err in errors:
            if err["type"] == "extra_forbidden" and tuple(err["loc"])[:-1] == table:
                return err
    return first


def _reason(err: Any) -> str:
    kind = err["type"]
    loc = tuple(err["loc"])
    key = _key_path(loc)
    value = err.get("input")
    if kind == "extra_forbidden":
        valid = _valid_keys(loc[:-1])
        close = difflib.get_close_matches(str(loc[-1]), valid, n=1, cutoff=0.5)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        if not close and valid:
            hint = f" (valid keys: {', '.join(valid)})"
        return f"unknown key{hint}"
    if kind == "missing":
        return "missing required key"
    if kind == "finite_number":
        return f"must be a finite number, got {_show(value, key)}"
    if kind == "literal_error":
        expected = err.get("ctx", {}).get("expected", "")
        return f"unknown value {_show(value)} (expected {expected})"
    if kind in ("float_type", "float_parsing"):
        return f"must be a number, got {_show(value)}"
    if kind in ("int_type", "int_parsing", "int_from_float"):
        return f"must be an integer, got {_show(value)}"
    if kind == "string_type":
        return f"must be a string, got {_show(value)}"
    if kind in ("model_type", "dict_type"):
        return f"must be a table, got {_show(value)}"
    if kind == "list_type":
        if isinstance(value, dict) and loc and isinstance(loc[-1], str):
            return f"must be an array of tables (write [[{loc[-1]}]]), got a table"
        return f"must be an array, got {_show(value)}"
    return f"{err.get('msg', kind)}, got {_show(value, key)}"


# --------------------------------------------------------------------------------------------
# Semantic checks and conversion


def _need(ok: bool, key: str, reason: str) -> None:
    if not ok:
        raise _SemanticError(key, reason)


def _openap_params(a: _AircraftIn, at: str) -> AircraftParams:
    """``params = "openap:TYPE"``: the type's parameters (agents.openap_types) for the altitude
    span of the aircraft's initial state and TWs, at its ``mass_kg`` if given."""
    from agents.openap_types import AircraftTypeError, type_params

    _altitude(a.initial.z_km, f"{at}.initial.z_km")
    for j, w in enumerate(a.tws):
        _altitude(w.z_km, f"{at}.tws[{j}].z_km")
    z = [a.initial.z_km * 1e3, *(w.z_km * 1e3 for w in a.tws)]
    try:
        return type_params(a.params, a.model, min(z), max(z), a.mass_kg)
    except AircraftTypeError as e:
        raise _SemanticError(f"{at}.params", str(e)) from None


def _params(a: _AircraftIn, at: str) -> AircraftParams:
    """Preset (Sec. 5.5) or OpenAP type with the per-aircraft overrides applied, then limit
    sanity (2.4)-(2.10)."""
    openap = a.params.startswith("openap:")
    _need(
        openap or a.params in PRESETS,
        f"{at}.params",
        f"unknown params preset {_show(a.params)} (known: {', '.join(PRESETS)}, openap:TYPE)",
    )
    changes: dict[str, object] = {"model": a.model}
    for key, (field, factor) in _OVERRIDES.items():
        value = getattr(a, key)
        if value is None:
            continue
        changes[field] = math.radians(value) if factor == "deg" else value * float(factor)
    p = (_openap_params(a, at) if openap else PRESETS[a.params]).replace(**changes)

    def where(*keys: str) -> str:
        given = [k for k in keys if getattr(a, k) is not None]
        return f"{at}.{given[0]}" if given else f"{at}.params"

    kmh = 1.0 / MS_PER_KMH
    _need(p.mass_kg > 0, where("mass_kg"), f"mass must be > 0, got {p.mass_kg:g} kg")
    _need(
        p.wing_area_m2 > 0,
        where("wing_area_m2"),
        f"wing area must be > 0, got {p.wing_area_m2:g} m^2",
    )
    _need(
        p.eta_kg_per_ns >= 0,
        where("eta_kg_per_ns"),
        f"fuel-flow coefficient must be >= 0, got {p.eta_kg_per_ns:g} kg/(N s)",
    )
    _need(
        0 < p.v_min_ms < p.v_max_ms,
        where("v_min_kmh", "v_max_kmh"),
        f"need 0 < Vmin < Vmax (2.4), got Vmin = {p.v_min_ms * kmh:g} km/h, "
        f"Vmax = {p.v_max_ms * kmh:g} km/h",
    )
    _need(
        p.a_l_ms2 > 0,
        where("a_l_fts2"),
        f"longitudinal acceleration bound aL (2.5) must be > 0, got "
        f"{p.a_l_ms2 / M_PER_FT:g} ft/s^2",
    )
    _need(
        p.a_n_ms2 > 0,
        where("a_n_fts2"),
        f"normal acceleration bound aN (2.9) must be > 0, got {p.a_n_ms2 / M_PER_FT:g} ft/s^2",
    )
    _need(
        0 <= p.thrust_min_n < p.thrust_max_n,
        where("thrust_min_kn", "thrust_max_kn"),
        f"need 0 <= Tmin < Tmax (2.6), got Tmin = {p.thrust_min_n / 1e3:g} kN, "
        f"Tmax = {p.thrust_max_n / 1e3:g} kN",
    )
    phi = math.degrees(p.phi_max_rad)
    _need(
        0 < phi < 90,
        where("phi_max_deg"),
        f"bank bound (2.7) must be in (0, 90) deg, got {phi:g} deg",
    )
    gmin, gmax = math.degrees(p.gamma_min_rad), math.degrees(p.gamma_max_rad)
    _need(
        -90 < gmin < 0 < gmax < 90,
        where("gamma_min_deg", "gamma_max_deg"),
        f"need -90 < gamma_min < 0 < gamma_max < 90 deg (2.8), got gamma_min = {gmin:g} deg, "
        f"gamma_max = {gmax:g} deg",
    )
    return p


def _altitude(z_km: float, key: str) -> None:
    lo, hi = ALT_MIN_M / 1e3, ALT_MAX_M / 1e3
    _need(
        lo <= z_km <= hi,
        key,
        f"altitude must be within [{lo:g}, {hi:g}] km (the wind grid spans the 37 pressure "
        f"levels 1000..100 hPa, about 0.1..15.8 km), got {z_km:g} km",
    )


def _controller(c: _ControllerIn, at: str) -> ControllerConfig:
    _need(c.Ts_s > 0, f"{at}.Ts_s", f"sampling time must be > 0, got {c.Ts_s:g} s")
    _need(c.horizon >= 1, f"{at}.horizon", f"prediction horizon M must be >= 1, got {c.horizon}")
    _need(
        0 < c.epsilon < 1,
        f"{at}.epsilon",
        f"violation level epsilon must be in (0, 1), got {c.epsilon:g}",
    )
    _need(0 < c.beta < 1, f"{at}.beta", f"confidence beta must be in (0, 1), got {c.beta:g}")
    s = c.scenarios
    if isinstance(s, str):
        _need(
            s in SCENARIO_RULES,
            f"{at}.scenarios",
            f"unknown value {_show(s)} (expected 'finite-horizon' (5.15), 'receding' "
            f"(5.18)/(5.21) or a positive integer)",
        )
    elif isinstance(s, int) and not isinstance(s, bool):
        _need(s >= 1, f"{at}.scenarios", f"number of scenarios N must be >= 1, got {s}")
    else:
        raise _SemanticError(
            f"{at}.scenarios",
            f"must be 'finite-horizon', 'receding' or a positive integer, got {_show(s)}",
        )
    _need(c.ar_order >= 1, f"{at}.ar_order", f"AR order must be >= 1, got {c.ar_order}")
    _need(
        0 < c.forgetting <= 1,
        f"{at}.forgetting",
        f"RLS forgetting factor (5.8) must be in (0, 1], got {c.forgetting:g}",
    )
    return ControllerConfig(
        ts_s=c.Ts_s,
        horizon=c.horizon,
        program=c.program,
        epsilon=c.epsilon,
        beta=c.beta,
        scenarios=s,
        wind_model=c.wind_model,
        ar_order=c.ar_order,
        forgetting=c.forgetting,
        noise_variance=c.noise_variance,
        avoidance=c.avoidance,
    )


def _aircraft(a: _AircraftIn, at: str) -> AircraftConfig:
    _need(a.id.strip() != "", f"{at}.id", "aircraft id must be non-empty")
    _need(
        re.fullmatch(r"[A-Za-z0-9_.\-]+", a.id) is not None,
        f"{at}.id",
        f"aircraft id {_show(a.id)} may hold only letters, digits, '_', '.' and '-' "
        "(it names bus keys and log channels)",
    )
    params = _params(a, at)
    kmh = 1.0 / MS_PER_KMH
    _need(a.speed_kmh > 0, f"{at}.speed_kmh", f"must be > 0, got {a.speed_kmh:g} km/h")

    i = a.initial
    _altitude(i.z_km, f"{at}.initial.z_km")
    initial = InitialState(
        position_m=(i.x_km * 1e3, i.y_km * 1e3, i.z_km * 1e3),
        velocity_ms=(i.vx_kmh * MS_PER_KMH, i.vy_kmh * MS_PER_KMH, i.vz_kmh * MS_PER_KMH),
        frame=i.velocity_frame,
    )
    tas_kmh = initial.speed_ms * kmh
    vmin, vmax = params.v_min_ms * kmh, params.v_max_ms * kmh
    _need(
        tas_kmh > 0,
        f"{at}.initial",
        f"initial {'ground' if i.velocity_frame == 'ground' else 'true air'} speed "
        "|(vx, vy, vz)| must be > 0, got 0 km/h",
    )
    _need(
        i.velocity_frame == "ground" or vmin <= tas_kmh <= vmax,  # ground: the world checks
        f"{at}.initial",
        f"initial true air speed |(vx, vy, vz)| = {tas_kmh:.6g} km/h outside "
        f"[Vmin, Vmax] = [{vmin:g}, {vmax:g}] km/h (2.4) of params {_show(a.params)}",
    )

    _need(len(a.tws) >= 2, f"{at}.tws", f"need at least 2 target windows, got {len(a.tws)}")
    tws: list[TargetWindow] = []
    for j, w in enumerate(a.tws):
        wat = f"{at}.tws[{j}]"
        _altitude(w.z_km, f"{wat}.z_km")
        if j > 0:
            prev = a.tws[j - 1].t_s
            _need(
                w.t_s > prev,
                f"{wat}.t_s",
                f"TW times must be strictly increasing, got {w.t_s:g} s after {prev:g} s",
            )
        _need(w.half_width_m > 0, f"{wat}.half_width_m", f"must be > 0, got {w.half_width_m:g} m")
        _need(
            w.half_height_m > 0, f"{wat}.half_height_m", f"must be > 0, got {w.half_height_m:g} m"
        )
        _need(w.time_tol_s >= 0, f"{wat}.time_tol_s", f"must be >= 0, got {w.time_tol_s:g} s")
        tws.append(
            TargetWindow(
                x_m=w.x_km * 1e3,
                y_m=w.y_km * 1e3,
                z_m=w.z_km * 1e3,
                t_s=w.t_s,
                half_width_m=w.half_width_m,
                half_height_m=w.half_height_m,
                time_tol_s=w.time_tol_s,
            )
        )

    controller = _controller(a.controller, f"{at}.controller")
    for key in ("turn_radius_km", "vertical_radius_km"):
        value = getattr(a, key)
        if value is not None:
            _need(value > 0, f"{at}.{key}", f"must be > 0, got {value:g} km")
    _need(
        0 <= a.mass_error_std < 0.3,
        f"{at}.mass_error_std",
        f"must be in [0, 0.3) (a relative std of the mass estimate), got {a.mass_error_std:g}",
    )
    return AircraftConfig(
        id=a.id,
        model=a.model,
        params_preset=a.params,
        params=params,
        speed_ms=a.speed_kmh * MS_PER_KMH,
        initial=initial,
        tws=tuple(tws),
        controller=controller,
        dref=a.dref,
        turn_radius_m=None if a.turn_radius_km is None else a.turn_radius_km * 1e3,
        vertical_radius_m=None if a.vertical_radius_km is None else a.vertical_radius_km * 1e3,
        mass_error_std=a.mass_error_std,
    )


SYNTHETIC_ONLY = ("jet_speed_kmh", "jet_direction_deg", "forecast_interval_s")  # [wind] keys


def _grib2_forecast(w: _WindIn, source: str) -> tuple[tuple[str, ...], datetime.datetime | None]:
    """The GRIB2 forecast's files (absolute: joined to the scenario file's folder) and start
    time."""
    if w.forecast != "grib2":
        _need(not w.grib2, "wind.grib2", 'GRIB2 files need forecast = "grib2"')
        _need(w.start_utc is None, "wind.start_utc", 'a start time needs forecast = "grib2"')
        return (), None
    _need(bool(w.grib2), "wind.grib2", 'forecast = "grib2" needs at least one GRIB2 file')
    for key in SYNTHETIC_ONLY:
        _need(
            key not in w.model_fields_set,
            f"wind.{key}",
            'applies to the synthetic forecast only: with forecast = "grib2" the GRIB2 files '
            "are the forecast (their winds, their valid times); remove it",
        )
    _need(
        w.preset in ("thesis", "forecast-only"),
        "wind.preset",
        f'preset {_show(w.preset)} has no forecast; with forecast = "grib2" use "thesis" or '
        '"forecast-only"',
    )
    folder = pathlib.Path(source).parent
    paths = tuple(os.path.abspath(folder / p) for p in w.grib2)
    if w.start_utc is None:
        return paths, None
    try:
        start = datetime.datetime.fromisoformat(w.start_utc)
    except ValueError:
        start = None
    _need(
        start is not None and start.tzinfo is not None,
        "wind.start_utc",
        f'must be an ISO 8601 time with its zone, e.g. "2026-12-15T00:00:00Z", got '
        f"{_show(w.start_utc)}",
    )
    assert start is not None
    return paths, start.astimezone(datetime.UTC)


def _build(f: _FileIn, source: str, text: str) -> Scenario:
    s = f.scenario
    _need(s.name.strip() != "", "scenario.name", "must be non-empty")
    _need(s.seed >= 0, "scenario.seed", f"seed must be an integer >= 0, got {s.seed}")
    _need(s.duration_s > 0, "scenario.duration_s", f"must be > 0, got {s.duration_s:g} s")
    o = s.origin
    _need(
        -90 <= o.lat_deg <= 90,
        "scenario.origin.lat_deg",
        f"latitude must be within [-90, 90] deg, got {o.lat_deg:g} deg",
    )
    _need(
        -180 <= o.lon_deg <= 180,
        "scenario.origin.lon_deg",
        f"longitude must be within [-180, 180] deg, got {o.lon_deg:g} deg",
    )

    w = f.wind
    _need(w.step_s > 0, "wind.step_s", f"must be > 0, got {w.step_s:g} s")
    _need(w.margin_km >= 0, "wind.margin_km", f"must be >= 0, got {w.margin_km:g} km")
    _need(
        w.forecast_interval_s > 0,
        "wind.forecast_interval_s",
        f"must be > 0, got {w.forecast_interval_s:g} s",
    )
    if w.jet_speed_kmh is not None:
        _need(
            w.jet_speed_kmh >= 0,
            "wind.jet_speed_kmh",
            f"must be >= 0, got {w.jet_speed_kmh:g} km/h",
        )
    _need(
        w.stochastic_scale >= 0,
        "wind.stochastic_scale",
        f"must be >= 0, got {w.stochastic_scale:g}",
    )
    grib2, start_utc = _grib2_forecast(w, source)
    wind = WindConfig(
        preset=w.preset,
        step_s=w.step_s,
        margin_m=w.margin_km * 1e3,
        forecast_interval_s=w.forecast_interval_s,
        jet_speed_ms=None if w.jet_speed_kmh is None else w.jet_speed_kmh * MS_PER_KMH,
        jet_direction_rad=None
        if w.jet_direction_deg is None
        else math.radians(w.jet_direction_deg),
        stochastic_scale=w.stochastic_scale,
        forecast=w.forecast,
        grib2=grib2,
        start_utc=start_utc,
    )

    wo = f.world
    _need(
        wo.substeps >= MIN_SUBSTEPS,
        "world.substeps",
        f"RK4 sub-steps per control step must be >= {MIN_SUBSTEPS} (sub-step at most Ts/10), "
        f"got {wo.substeps}",
    )
    _need(
        wo.position_noise_m >= 0,
        "world.position_noise_m",
        f"must be >= 0, got {wo.position_noise_m:g} m",
    )
    _need(
        wo.velocity_noise_ms >= 0,
        "world.velocity_noise_ms",
        f"must be >= 0, got {wo.velocity_noise_ms:g} m/s",
    )
    world = WorldConfig(
        substeps=wo.substeps,
        hold=wo.hold,
        position_noise_m=wo.position_noise_m,
        velocity_noise_ms=wo.velocity_noise_ms,
    )

    rng = f.traffic.range_nm
    _need(
        rng == "unlimited" or rng > 0,
        "traffic.range_nm",
        f'must be a positive number of NM or "unlimited", got {_show(rng)}',
    )
    traffic = TrafficConfig(range_m=None if rng == "unlimited" else float(rng) * M_PER_NM)

    se = f.separation
    _need(se.h_nm > 0, "separation.h_nm", f"horizontal minimum must be > 0, got {se.h_nm:g} NM")
    _need(se.v_ft > 0, "separation.v_ft", f"vertical minimum must be > 0, got {se.v_ft:g} ft")
    _need(
        se.lookahead_s > 0,
        "separation.lookahead_s",
        f"conflict look-ahead must be > 0, got {se.lookahead_s:g} s",
    )
    separation = SeparationConfig(
        h_nm=float(se.h_nm), v_ft=float(se.v_ft), lookahead_s=float(se.lookahead_s)
    )

    _need(len(f.aircraft) >= 1, "aircraft", "need at least one [[aircraft]]")
    for k, a in enumerate(f.aircraft):
        _need(
            a.controller.wind_model != "ensemble" or w.forecast == "grib2",
            f"aircraft[{k}].controller.wind_model",
            'wind model "ensemble" needs a GRIB2 forecast with members (forecast = "grib2")',
        )
    aircraft: list[AircraftConfig] = []
    seen: dict[str, int] = {}
    for k, a in enumerate(f.aircraft):
        at = f"aircraft[{k}]"
        _need(
            a.id not in seen,
            f"{at}.id",
            f"duplicate aircraft id {_show(a.id)} (also aircraft[{seen.get(a.id)}].id)",
        )
        seen[a.id] = k
        aircraft.append(_aircraft(a, at))

    return Scenario(
        name=s.name,
        seed=s.seed,
        duration_s=s.duration_s,
        origin=Origin(lat_deg=o.lat_deg, lon_deg=o.lon_deg, alt_m=o.alt_m),
        wind=wind,
        world=world,
        aircraft=tuple(aircraft),
        source=source,
        text=text,
        traffic=traffic,
        separation=separation,
    )


# --------------------------------------------------------------------------------------------
# Public API


def parse_scenario(text: str, source: str = "<string>") -> Scenario:
    """Parse and validate scenario ``text``; ``source`` names it in errors and in the result."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ScenarioError(source, "(toml)", f"TOML syntax error: {e}") from None
    try:
        parsed = _FileIn.model_validate(data)
    except ValidationError as e:
        first = _first_error(e.errors(include_url=False))
        raise ScenarioError(source, _key_path(tuple(first["loc"])), _reason(first)) from None
    try:
        return _build(parsed, source, text)
    except _SemanticError as e:
        raise ScenarioError(source, e.key, e.reason) from None


def load_scenario(path: str | os.PathLike[str]) -> Scenario:
    """Read and validate the scenario file at ``path`` (UTF-8 TOML)."""
    source = os.fspath(path)
    try:
        raw = pathlib.Path(source).read_bytes()
    except OSError as e:
        raise ScenarioError(source, "(file)", f"cannot read: {e.strerror or e}") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as e:
        raise ScenarioError(source, "(file)", f"not valid UTF-8 (byte {e.start})") from None
    return parse_scenario(text, source)


def _shipped_dir() -> Traversable:
    return importlib.resources.files("scenarios")


def shipped_scenarios() -> list[str]:
    """Names (without ``.toml``) of the scenarios shipped in the ``scenarios`` package."""
    return sorted(
        p.name[: -len(".toml")]
        for p in _shipped_dir().iterdir()
        if p.name.endswith(".toml") and p.is_file()
    )


def resolve_scenario_path(name_or_path: str) -> pathlib.Path:
    """An existing path as given; else a shipped scenario by bare name (``thesis-sim2`` or
    ``thesis-sim2.toml``); else :class:`ScenarioError` with key ``(file)``."""
    given = pathlib.Path(name_or_path)
    if given.is_file():
        return given
    if given.exists():  # a directory, a device, a FIFO: there, but not a scenario file
        kind = "a directory" if given.is_dir() else "not a regular file"
        raise ScenarioError(name_or_path, "(file)", f"{kind}, not a scenario (.toml) file")
    stem = name_or_path[: -len(".toml")] if name_or_path.endswith(".toml") else name_or_path
    if stem and "/" not in stem and os.sep not in stem:
        candidate = _shipped_dir() / f"{stem}.toml"
        if candidate.is_file():
            return pathlib.Path(str(candidate))
    shipped = ", ".join(shipped_scenarios())
    raise ScenarioError(
        name_or_path,
        "(file)",
        f"no such file, nor a shipped scenario of that name (shipped: {shipped})",
    )
