"""``fleet wind SCENARIO --probe PROBES.csv --json OUT.json``: the wind at probe points.

PROBES.csv has a header with the columns ``lat_deg,lon_deg,alt_m,t_s`` (others are ignored);
OUT.json is ``{"probes": [{"lat_deg", "lon_deg", "alt_m", "t_s", "forecast_ms": [e, n, u],
"truth_ms": [e, n, u]}]}``, the wind toward local east, north and up [m/s]: the forecast alone,
and the forecast plus the stochastic part for the scenario's seed. A probe outside the wind
grid, its altitudes or the forecast's times (fleet.world.wind.build.probe_bounds) is refused.
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np

from fleet.scenario import Scenario, ScenarioError

COLUMNS = ("lat_deg", "lon_deg", "alt_m", "t_s")


def read_probes(path: str) -> dict[str, np.ndarray]:
    """The probe columns of PROBES.csv; a ScenarioError names the file, row and column."""
    try:
        with open(path, newline="", encoding="utf-8") as f:
            rows = list(csv.DictReader(f))
            header = rows[0].keys() if rows else []
    except OSError as e:
        raise ScenarioError(path, "(file)", f"cannot read: {e.strerror or e}") from None
    except (UnicodeDecodeError, csv.Error) as e:
        raise ScenarioError(path, "(file)", f"not a CSV file ({e})") from None
    if not rows:
        raise ScenarioError(path, "(file)", f"no probes (need a header {','.join(COLUMNS)})")
    missing = [c for c in COLUMNS if c not in header]
    if missing:
        raise ScenarioError(path, "(header)", f"missing column(s) {', '.join(missing)}")
    out = {c: np.empty(len(rows)) for c in COLUMNS}
    for i, row in enumerate(rows):
        for c in COLUMNS:
            try:
                v = float(row[c])
            except (TypeError, ValueError):
                v = math.nan
            if not math.isfinite(v):
                raise ScenarioError(
                    path, f"row {i + 2}.{c}", f"must be a finite number, got {row[c]!r}"
                )
            out[c][i] = v
    where = [
        ("lat_deg", -90.0, 90.0),
        ("lon_deg", -180.0, 360.0),
        ("t_s", 0.0, math.inf),
    ]
    for c, lo, hi in where:
        bad = np.flatnonzero((out[c] < lo) | (out[c] > hi))
        if bad.size:
            i = int(bad[0])
            raise ScenarioError(
                path, f"row {i + 2}.{c}", f"must be within [{lo:g}, {hi:g}], got {out[c][i]:g}"
            )
    return out


def probe_document(
    sc: Scenario, probes: dict[str, np.ndarray], source: str = "PROBES.csv"
) -> dict[str, object]:
    """The probes' JSON document for scenario ``sc``; a probe outside the wind grid, its
    altitudes or the forecast's times is a ScenarioError naming ``source`` and its row."""
    from comms.geodetic import geodetic_to_enu
    from fleet.world.wind.build import build_truth_wind, probe_bounds
    from fleet.world.wind.probe import first_outside, probe_wind

    o = sc.origin
    truth = build_truth_wind(sc)
    origin = (o.lat_deg, o.lon_deg, o.alt_m)
    pos = geodetic_to_enu(probes["lat_deg"], probes["lon_deg"], probes["alt_m"], origin)
    bad = first_outside(probe_bounds(sc, truth), pos, probes["t_s"], o.alt_m)
    if bad is not None:
        i, reason = bad
        where = f"lat {probes['lat_deg'][i]:g}, lon {probes['lon_deg'][i]:g}"
        raise ScenarioError(source, f"row {i + 2}", f"{where}: {reason}")
    fc, tot = probe_wind(truth, origin, *(probes[c] for c in COLUMNS), pos=pos)
    return {
        "probes": [
            {
                **{c: float(probes[c][i]) for c in COLUMNS},
                "forecast_ms": fc[i].tolist(),
                "truth_ms": tot[i].tolist(),
            }
            for i in range(len(fc))
        ]
    }


def write_probes(sc: Scenario, probes_csv: str, out_json: str) -> int:
    """Read the probes, sample the scenario's wind there, write OUT.json; the probe count."""
    doc = probe_document(sc, read_probes(probes_csv), probes_csv)
    Path(out_json).write_text(json.dumps(doc, indent=1) + "\n", encoding="utf-8")
    return len(doc["probes"])  # type: ignore[arg-type]
