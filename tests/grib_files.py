"""Small GRIB2 files built with ecCodes from analytic wind fields, for the GRIB2 forecast tests.

An analytic field gives the wind toward local east, north and up [m/s] at geodetic points and
times; :func:`write_grib2` samples it at the points ecCodes computes for the grid (a regular
latitude-longitude grid or a Lambert conformal one) and writes u, v, the vertical velocity
(Omega [Pa/s] by rho g, or w [m/s]), the geopotential height and the temperature on isobaric
levels. Grid-relative components (Lambert, ``uvRelativeToGrid``) are made from the grid's own
geometry: the direction of its x axis from ecCodes' latitudes and longitudes of neighbouring
points, independently of the rotation formula the reader uses.
"""

from __future__ import annotations

import datetime
from collections.abc import Callable
from dataclasses import dataclass, field

import eccodes as ec
import numpy as np

from agents.atmosphere import G0, altitude_from_pressure, density_from_pressure_temperature
from comms.geodetic import geodetic_to_enu

Array = np.ndarray
# (lat, lon, alt [m], t [s from the reference time]) -> (east, north, up) [m/s], arrays alike
WindFn = Callable[[Array, Array, Array, float], tuple[Array, Array, Array]]

LEVELS_HPA = (850, 700, 500, 300, 250)
REFERENCE = datetime.datetime(2026, 12, 15, 0, tzinfo=datetime.UTC)


@dataclass(frozen=True)
class LatLonGrid:
    lat0: float  # first (northernmost) latitude [deg]
    lon0: float  # first (westernmost) longitude [deg], in [0, 360)
    nlat: int
    nlon: int
    step: float = 0.25

    def keys(self) -> dict[str, object]:
        return {
            "gridType": "regular_ll",
            "Ni": self.nlon,
            "Nj": self.nlat,
            "latitudeOfFirstGridPointInDegrees": self.lat0,
            "longitudeOfFirstGridPointInDegrees": self.lon0,
            "latitudeOfLastGridPointInDegrees": self.lat0 - self.step * (self.nlat - 1),
            "longitudeOfLastGridPointInDegrees": self.lon0 + self.step * (self.nlon - 1),
            "iDirectionIncrementInDegrees": self.step,
            "jDirectionIncrementInDegrees": self.step,
        }

    @property
    def shape(self) -> tuple[int, int]:
        return self.nlat, self.nlon


@dataclass(frozen=True)
class LambertGrid:
    lat1: float  # first grid point (south-west corner) [deg]
    lon1: float  # [deg], in [0, 360)
    nx: int
    ny: int
    dx_m: float = 13545.0
    lov: float = 265.0  # RAP's
    latin1: float = 25.0
    latin2: float = 25.0

    def keys(self) -> dict[str, object]:
        return {
            "gridDefinitionTemplateNumber": 30,
            "Nx": self.nx,
            "Ny": self.ny,
            "latitudeOfFirstGridPointInDegrees": self.lat1,
            "longitudeOfFirstGridPointInDegrees": self.lon1,
            "LaDInDegrees": self.latin1,
            "LoVInDegrees": self.lov,
            "Latin1InDegrees": self.latin1,
            "Latin2InDegrees": self.latin2,
            "DxInMetres": self.dx_m,
            "DyInMetres": self.dx_m,
        }

    @property
    def shape(self) -> tuple[int, int]:
        return self.ny, self.nx


def lambert_around(lat: float, lon: float, n: int, **kw: float) -> LambertGrid:
    """An n x n Lambert grid whose middle is near (lat, lon) (its corner placed by ENU)."""
    from comms.geodetic import enu_to_geodetic

    half = 0.5 * (n - 1) * kw.get("dx_m", 13545.0)
    la, lo, _ = enu_to_geodetic(np.array([[-half, -half, 0.0]]), (lat, lon, 0.0))
    return LambertGrid(float(la[0]), float(lo[0]) % 360.0, n, n, **kw)


def grid_points(grid: LatLonGrid | LambertGrid) -> tuple[Array, Array]:
    """ecCodes' latitudes and longitudes of the grid's points, (ny, nx) each."""
    h = ec.codes_grib_new_from_samples("GRIB2")
    try:
        for k, v in grid.keys().items():
            ec.codes_set(h, k, v)
        ec.codes_set_values(h, np.zeros(grid.shape[0] * grid.shape[1]))
        lat = ec.codes_get_array(h, "latitudes").reshape(grid.shape)
        lon = ec.codes_get_array(h, "longitudes").reshape(grid.shape)
    finally:
        ec.codes_release(h)
    return lat, lon


def grid_x_axis_angle(lat: Array, lon: Array) -> Array:
    """The clockwise angle from local east to the grid's x axis at each point [rad], from the
    points' own coordinates (centred differences along x)."""
    la = np.radians(lat)
    dlat = np.gradient(la, axis=1)
    dlon = np.gradient(np.unwrap(np.radians(lon), axis=1), axis=1)
    east, north = np.cos(la) * dlon, dlat
    return np.arctan2(-north, east)


@dataclass
class GribSpec:
    grid: LatLonGrid | LambertGrid
    wind: WindFn
    steps_h: tuple[int, ...] = (0, 1)
    levels_hpa: tuple[int, ...] = LEVELS_HPA
    vertical: str = "omega"  # "omega" (shortName w, Pa/s) | "w" (shortName wz, m/s) | "none"
    grid_relative: bool = False  # Lambert only
    gh: Callable[[float, Array], Array] | None = None  # (p [Pa], x_east [m]) -> gh [m]
    temperature: bool = True
    members: tuple[int, ...] = ()  # perturbation numbers; () for a deterministic file
    member_offset_ms: Callable[[int], float] = field(default=lambda m: 0.0)
    skip: tuple[str, ...] = ()  # shortNames not written


def level_heights(spec: GribSpec, p_pa: float, x_m: Array) -> Array:
    if spec.gh is None:
        return np.broadcast_to(altitude_from_pressure(p_pa), x_m.shape).astype(float)
    return spec.gh(p_pa, x_m)


def temperature_k(p_pa: float, x_m: Array) -> Array:
    """An analytic temperature: the (2.11) atmosphere plus 2 K per 100 km east."""
    from agents.atmosphere import temperature_at_pressure

    return temperature_at_pressure(p_pa) + 2.0 * x_m / 100e3


def write_grib2(path: str, spec: GribSpec, origin: tuple[float, float, float]) -> None:
    """Write ``spec`` to ``path`` (x_m, the points' ENU east of ``origin``, feeds gh and T)."""
    lat, lon = grid_points(spec.grid)
    x_m = geodetic_to_enu(lat.ravel(), lon.ravel(), np.zeros(lat.size), origin)[:, 0]
    x_m = x_m.reshape(lat.shape)
    turn = grid_x_axis_angle(lat, lon) if spec.grid_relative else np.zeros(lat.shape)
    members = spec.members or (None,)
    with open(path, "wb") as f:
        for member in members:
            for step in spec.steps_h:
                for lev in spec.levels_hpa:
                    p = lev * 100.0
                    z = level_heights(spec, p, x_m)
                    east, north, up = spec.wind(lat, lon, z, step * 3600.0)
                    east = east + (0.0 if member is None else spec.member_offset_ms(member))
                    # grid axes turned clockwise from east/north by `turn`: project onto them
                    c, s = np.cos(turn), np.sin(turn)
                    u_grid, v_grid = east * c - north * s, east * s + north * c
                    temp = temperature_k(p, x_m)
                    fields = {"u": u_grid, "v": v_grid, "gh": z, "t": temp}
                    if spec.vertical == "omega":
                        rho = density_from_pressure_temperature(
                            p, temp if spec.temperature else _lapse_t(p)
                        )
                        fields["w"] = -up * rho * G0
                    elif spec.vertical == "w":
                        fields["wz"] = up
                    if spec.gh is None:
                        fields.pop("gh")
                    if not spec.temperature:
                        fields.pop("t")
                    for name, values in fields.items():
                        if name in spec.skip:
                            continue
                        _message(f, spec, name, lev, step, member, values)


def write_constant(
    path: str,
    grid: LatLonGrid | LambertGrid,
    values: dict[str, float],
    levels_hpa: tuple[int, ...] = LEVELS_HPA,
    steps_h: tuple[int, ...] = (0, 1),
) -> None:
    """A file of fields constant in space, levels and time: shortName -> value, written as is
    (e.g. ``{"u": 0, "v": 0, "w": -1.0, "t": 253.0}``: Omega -1 Pa/s, 253 K)."""
    spec = GribSpec(grid, lambda *a: (0.0, 0.0, 0.0), steps_h=steps_h, levels_hpa=levels_hpa)
    n = grid.shape[0] * grid.shape[1]
    with open(path, "wb") as f:
        for step in steps_h:
            for lev in levels_hpa:
                for name, value in values.items():
                    _message(f, spec, name, lev, step, None, np.full(n, float(value)))


def _lapse_t(p: float) -> float:
    from agents.atmosphere import temperature_at_pressure

    return float(temperature_at_pressure(p))


def _message(f, spec: GribSpec, name: str, lev: int, step: int, member, values: Array) -> None:
    h = ec.codes_grib_new_from_samples("GRIB2")
    try:
        for k, v in spec.grid.keys().items():
            ec.codes_set(h, k, v)
        if spec.grid_relative:
            ec.codes_set(h, "resolutionAndComponentFlags", 8)  # u, v relative to the grid
        ec.codes_set(h, "dataDate", int(REFERENCE.strftime("%Y%m%d")))
        ec.codes_set(h, "dataTime", 0)
        if member is not None:
            ec.codes_set(h, "productDefinitionTemplateNumber", 1)
            ec.codes_set(h, "typeOfEnsembleForecast", 3)
            ec.codes_set(h, "perturbationNumber", member)
            ec.codes_set(h, "numberOfForecastsInEnsemble", len(spec.members))
        ec.codes_set(h, "stepUnits", 1)
        ec.codes_set(h, "forecastTime", step)
        ec.codes_set(h, "typeOfFirstFixedSurface", 100)
        ec.codes_set(h, "scaleFactorOfFirstFixedSurface", 0)
        ec.codes_set(h, "scaledValueOfFirstFixedSurface", lev * 100)
        ec.codes_set(h, "shortName", name)
        ec.codes_set(h, "bitsPerValue", 24)
        ec.codes_set_values(h, np.ascontiguousarray(values, dtype=float).ravel())
        ec.codes_write(h, f)
    finally:
        ec.codes_release(h)
