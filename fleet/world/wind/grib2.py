"""Reading GRIB2 forecast files (the edge: file I/O), with cfgrib and xarray on ecCodes.

One file gives, on its isobaric levels and at each of its forecast times, the wind components
u and v (earth-relative, or grid-relative when the file says ``uvRelativeToGrid``), the vertical
velocity (Omega [Pa/s], shortName ``w``, or geometric w [m/s], shortName ``wz``), the
geopotential height gh [gpm] when present and the temperature t [K] when present. Everything
else (re-gridding, rotation, Omega conversion, coverage) is pure, in
:mod:`fleet.world.wind.regrid`.

Errors are :class:`fleet.scenario.ScenarioError` naming the GRIB2 file, the scenario key
(``wind.grib2[i]``) and what is missing, so that the CLI prints one line and exits with 2.
"""

from __future__ import annotations

import os
from dataclasses import KW_ONLY, dataclass
from typing import Any

import numpy as np

from fleet.scenario import ScenarioError
from fleet.world.wind.grid import Array

HORIZONTAL = "u", "v"
VERTICAL = {"w": True, "wz": False}  # shortName -> the vertical velocity is Omega [Pa/s]
OPTIONAL = "gh", "t"
LEAD = ("number", "time", "step")  # members, reference times, lead times
LEVEL = "isobaricInhPa"


@dataclass(frozen=True)
class GribFields:
    """One file's isobaric fields. Horizontal shape (ny, nx); fields (n_members, n_times,
    n_levels, ny, nx), levels by decreasing pressure, times increasing."""

    path: str
    key: str  # the scenario key naming this file, ``wind.grib2[i]``
    lat_deg: Array  # (ny, nx)
    lon_deg: Array  # (ny, nx)
    p_pa: Array  # (nl,)
    valid_s: Array  # (nt,) seconds since 1970-01-01T00:00:00Z
    _: KW_ONLY
    u: Array
    v: Array
    vertical: Array
    vertical_is_omega: bool
    gh_m: Array | None
    temperature_k: Array | None
    grid_type: str
    uv_relative_to_grid: bool
    projection: dict[str, float]  # LoVInDegrees, Latin1InDegrees, Latin2InDegrees (lambert)
    members: tuple[int, ...]  # perturbation numbers (one 0 for a deterministic file)


def _open(path: str, short_names: list[str]) -> Any:
    """The file's isobaric messages of these shortNames as one xarray Dataset."""
    import xarray as xr

    kwargs = {
        "indexpath": "",  # never write an index file beside the data
        "squeeze": False,
        "errors": "raise",  # a corrupt message is an error, not a logged traceback
        "filter_by_keys": {"typeOfLevel": LEVEL, "shortName": short_names},
    }
    return xr.open_dataset(path, engine="cfgrib", backend_kwargs=kwargs)


def _open_variables(path: str, key: str, names: list[str]) -> dict[str, Any]:
    """name -> a Dataset holding it (None if the file has none): one pass over the file, or,
    when the variables do not form one dataset (other level sets), one pass per variable."""
    from cfgrib.dataset import DatasetBuildError

    try:
        try:
            ds = _open(path, names)
            return {n: ds if n in ds.data_vars else None for n in names}
        except DatasetBuildError:
            found = {n: _open(path, [n]) for n in names}
            return {n: ds if n in ds.data_vars else None for n, ds in found.items()}
    except Exception as e:  # cfgrib raises EOFError, ValueError, its own errors, ...
        raise ScenarioError(path, key, f"not a readable GRIB file ({e})") from None


def _check_file(path: str, key: str) -> None:
    try:
        with open(path, "rb") as f:
            head = f.read(4)
    except OSError as e:
        raise ScenarioError(path, key, f"cannot read: {e.strerror or e}") from None
    if head != b"GRIB":
        raise ScenarioError(path, key, "not a GRIB file (it does not start with 'GRIB')")


def _array(ds: Any, name: str, horizontal: tuple[str, ...]) -> tuple[Array, Any]:
    """The variable as (members, times, steps, levels, *horizontal) float64, and the Dataset."""
    da = ds[name]
    for dim in LEAD:
        if dim not in da.dims:
            da = da.expand_dims(dim)
    da = da.transpose(*LEAD, LEVEL, *horizontal)
    return np.asarray(da.values, dtype=np.float64), da


def read_grib2(path: str, key: str) -> GribFields:
    """Read one GRIB2 file's isobaric u, v, vertical velocity, gh and t."""
    _check_file(path, key)
    found = _open_variables(path, key, [*HORIZONTAL, *VERTICAL, *OPTIONAL])
    for name in HORIZONTAL:
        if found[name] is None:
            raise ScenarioError(
                path, key, f"no isobaric {name} wind component (GRIB shortName {name!r})"
            )
    vertical = next((n for n in VERTICAL if found[n] is not None), None)
    if vertical is None:
        raise ScenarioError(
            path,
            key,
            "no isobaric vertical velocity (GRIB shortName 'w', Omega in Pa/s, or 'wz', in m/s)",
        )
    names = [n for n in (*HORIZONTAL, vertical, *OPTIONAL) if found[n] is not None]
    ds_u = found["u"]
    horizontal = tuple(d for d in ds_u["u"].dims if d not in (*LEAD, LEVEL))
    levels = set(ds_u[LEVEL].values.tolist())
    for n in names:
        levels &= set(found[n][LEVEL].values.tolist())
    if len(levels) < 2:
        raise ScenarioError(path, key, "fewer than 2 isobaric levels common to u, v and w")
    hpa = np.array(sorted(levels, reverse=True))
    arrays: dict[str, Array] = {}
    shape = None
    for n in names:
        ds = found[n].sel({LEVEL: hpa})
        arr, da = _array(ds, n, horizontal)
        if shape is None:
            shape, ref = arr.shape, da
        elif arr.shape != shape:
            raise ScenarioError(
                path, key, f"{n!r} has other members or times than 'u' ({arr.shape} vs {shape})"
            )
        arrays[n] = arr
    lat = np.asarray(ds_u["latitude"].values, dtype=np.float64)
    lon = np.asarray(ds_u["longitude"].values, dtype=np.float64)
    if lat.ndim == 1:  # a regular grid: 1-D coordinates
        lat, lon = np.meshgrid(lat, lon, indexing="ij")
    valid = np.asarray(ref["valid_time"].values, dtype="datetime64[ns]").reshape(-1)
    valid_s = valid.astype(np.int64) / 1e9
    order = np.argsort(valid_s, kind="stable")
    valid_s = valid_s[order]
    if np.any(np.diff(valid_s) <= 0):
        raise ScenarioError(path, key, "two forecasts for the same valid time")
    nm, nt, ns = shape[:3]

    def fields(a: Array) -> Array:
        return a.reshape(nm, nt * ns, *a.shape[3:])[:, order]

    attrs = ds_u["u"].attrs
    proj = {
        k: float(attrs[f"GRIB_{k}"])
        for k in ("LoVInDegrees", "Latin1InDegrees", "Latin2InDegrees")
        if f"GRIB_{k}" in attrs
    }
    members = ref["number"].values if "number" in ref.coords else np.zeros(1)
    return GribFields(
        path,
        key,
        lat,
        lon,
        hpa * 100.0,
        valid_s,
        u=fields(arrays["u"]),
        v=fields(arrays["v"]),
        vertical=fields(arrays[vertical]),
        vertical_is_omega=VERTICAL[vertical],
        gh_m=fields(arrays["gh"]) if "gh" in arrays else None,
        temperature_k=fields(arrays["t"]) if "t" in arrays else None,
        grid_type=str(attrs.get("GRIB_gridType", "")),
        uv_relative_to_grid=bool(attrs.get("GRIB_uvRelativeToGrid", 0)),
        projection=proj,
        members=tuple(int(m) for m in np.atleast_1d(members)),
    )


def read_files(paths: tuple[str, ...]) -> list[GribFields]:
    """Read each of the scenario's GRIB2 files (``wind.grib2[i]``)."""
    return [read_grib2(os.fspath(p), f"wind.grib2[{i}]") for i, p in enumerate(paths)]
