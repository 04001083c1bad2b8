"""ADS-B track tables (CSV or Parquet) -> one checked table, at the edge (`fleet scenario
from-tracks`).

The columns are those of the traffic library and the OpenSky Network's state vectors:
``timestamp`` (ISO 8601, or Unix seconds; ISO times without a zone are UTC), ``icao24``,
``callsign``, ``latitude``, ``longitude`` [deg, WGS84], ``altitude`` [ft], ``groundspeed``
[kt], ``track`` [deg from true north, clockwise], ``vertical_rate`` [ft/min], optionally
``typecode`` (or the column named by ``types_from``). Other columns are ignored.

A file that cannot be used raises :class:`ScenarioError` naming the file, the column (or
``(file)``) and the reason, with the 1-based data row of the first bad value. Empty cells of
the numeric columns are not errors: such a row is no point of its flight (dropped by
fleet.scenario.tracks).
"""

from __future__ import annotations

import os
import pathlib

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from fleet.scenario.files import ScenarioError

REQUIRED = (
    "timestamp",
    "icao24",
    "callsign",
    "latitude",
    "longitude",
    "altitude",
    "groundspeed",
    "track",
    "vertical_rate",
)
NUMERIC = ("latitude", "longitude", "altitude", "groundspeed", "track", "vertical_rate")
RANGES = {"latitude": (-90.0, 90.0), "longitude": (-180.0, 180.0)}
PARQUET_SUFFIXES = (".parquet", ".pq")
CSV_SUFFIXES = (".csv",)


def _read_frame(path: pathlib.Path, source: str) -> pd.DataFrame:
    suffix = path.suffix.lower()
    if suffix not in PARQUET_SUFFIXES + CSV_SUFFIXES:
        raise ScenarioError(
            source,
            "(file)",
            f"unknown table format {suffix or '(no suffix)'!r}: expected .csv, .parquet or .pq",
        )
    try:
        if suffix in PARQUET_SUFFIXES:
            return pq.read_table(path).to_pandas()
        # strings kept as written (icao24 "004b12" must not become a number)
        return pd.read_csv(path, dtype={"icao24": str, "callsign": str})
    except OSError as e:
        if isinstance(e, FileNotFoundError | IsADirectoryError | PermissionError):
            raise ScenarioError(source, "(file)", f"cannot read: {e.strerror or e}") from None
        raise ScenarioError(source, "(file)", f"not a Parquet file: {e}") from None
    except pa.ArrowException as e:
        raise ScenarioError(source, "(file)", f"not a Parquet file: {e}") from None
    except pd.errors.EmptyDataError:
        raise ScenarioError(source, "(file)", "empty: no header, no rows") from None
    except (pd.errors.ParserError, UnicodeDecodeError, ValueError) as e:
        raise ScenarioError(source, "(file)", f"not a valid CSV table: {e}") from None


def _first_bad(mask: np.ndarray) -> int:
    return int(np.flatnonzero(mask)[0])


def _timestamps(col: pd.Series, source: str) -> np.ndarray:
    """Unix seconds (float) of a timestamp column: datetimes, numbers, or ISO 8601 text."""
    if pd.api.types.is_datetime64_any_dtype(col):
        ts = col.dt.tz_localize("UTC") if col.dt.tz is None else col.dt.tz_convert("UTC")
        out = (ts - pd.Timestamp(0, tz="UTC")).dt.total_seconds().to_numpy(dtype=float)
        bad = np.isnan(out)
    else:
        num = pd.to_numeric(col, errors="coerce")
        if num.notna().all():
            out = num.to_numpy(dtype=float)
            bad = ~np.isfinite(out)
        else:
            text = col.astype("string")
            iso = pd.to_datetime(text, utc=True, format="ISO8601", errors="coerce")
            out = np.where(
                num.notna(),
                num.to_numpy(dtype=float, na_value=np.nan),
                (iso - pd.Timestamp(0, tz="UTC"))
                .dt.total_seconds()
                .to_numpy(dtype=float, na_value=np.nan),
            )
            bad = np.isnan(out)
    if bad.any():
        i = _first_bad(bad)
        raise ScenarioError(
            source,
            "timestamp",
            f"row {i + 1}: {_shown(col.iloc[i])} is neither an ISO 8601 time nor Unix seconds",
        )
    return out


def _shown(v: object) -> str:
    if v is None or (isinstance(v, float) and np.isnan(v)) or v is pd.NA or v is pd.NaT:
        return "an empty cell"
    return repr(str(v))


def _text(col: pd.Series, name: str, source: str, required: bool) -> np.ndarray:
    """Stripped strings; "" for an empty cell (an error where ``required``)."""
    empty = col.isna().to_numpy()
    out = col.astype("string").str.strip().fillna("").to_numpy(dtype=object)
    if required:
        bad = empty | (out == "")
        if bad.any():
            raise ScenarioError(
                source,
                name,
                f"row {_first_bad(bad) + 1}: empty (every row needs its aircraft's {name})",
            )
    return out


def read_tracks(path: str | os.PathLike[str], types_from: str | None = None) -> pd.DataFrame:
    """The track table at ``path``: the required columns (``timestamp`` as float Unix seconds,
    the numeric ones as float, NaN for an empty cell; ``icao24``/``callsign`` stripped text)
    and ``types_from`` as ``type`` (stripped text, "" for an empty cell) if given."""
    source = os.fspath(path)
    p = pathlib.Path(source)
    if not p.exists():
        raise ScenarioError(source, "(file)", "no such file")
    if not p.is_file():
        raise ScenarioError(source, "(file)", "not a regular file")
    df = _read_frame(p, source)
    wanted = REQUIRED + ((types_from,) if types_from is not None else ())
    missing = [c for c in wanted if c not in df.columns]
    if missing:
        raise ScenarioError(
            source,
            missing[0],
            f"missing column (the table has {', '.join(map(str, df.columns)) or 'none'}; needs "
            f"{', '.join(wanted)})",
        )
    if len(df) == 0:
        raise ScenarioError(source, "(file)", "no rows")
    out = pd.DataFrame({"timestamp": _timestamps(df["timestamp"], source)})
    out["icao24"] = _text(df["icao24"], "icao24", source, required=True)
    out["callsign"] = _text(df["callsign"], "callsign", source, required=False)
    for name in NUMERIC:
        col = df[name]
        num = pd.to_numeric(col, errors="coerce")
        bad = (num.isna() & col.notna()).to_numpy() | np.isinf(num.to_numpy(dtype=float))
        if bad.any():
            i = _first_bad(bad)
            raise ScenarioError(source, name, f"row {i + 1}: {_shown(col.iloc[i])} is not a number")
        values = num.to_numpy(dtype=float)
        if name in RANGES:
            lo, hi = RANGES[name]
            out_of = ~np.isnan(values) & ((values < lo) | (values > hi))
            if out_of.any():
                i = _first_bad(out_of)
                raise ScenarioError(
                    source, name, f"row {i + 1}: {values[i]:g} deg outside [{lo:g}, {hi:g}] deg"
                )
        out[name] = values
    if types_from is not None:
        out["type"] = _text(df[types_from], types_from, source, required=False)
    return out


__all__ = ["NUMERIC", "REQUIRED", "read_tracks"]
