"""`fleet scenario from-tracks` on 1000 recorded flights (BENCH_TRACKS_FLIGHTS), against reading
the table alone in the same run.

The flights: the planned references of generated traffic (20 aircraft, `fleet scenario new`,
seed 7, 900 s), each flown by 50 aircraft moved by random offsets of up to 100 km (a translated
plan is the plan of the translated TWs), sampled every 5 s (OpenSky's state-vector rate) as
ADS-B rows: 181 rows a flight, written as CSV (ISO 8601 times) and Parquet (Unix seconds).
from-tracks' share beyond reading: the ENU conversion, the TWs every 300 s, and one Chapter 4
plan per flight (its feasibility check), which dominates.
"""

from __future__ import annotations

import os
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd

from agents.units import M_PER_FT, MS_PER_FTMIN, MS_PER_KT
from bench.common import best_of, row
from comms.geodetic import enu_to_geodetic, heading_from_north_deg
from fleet.scenario import parse_scenario
from fleet.scenario.planning import plan_aircraft
from fleet.scenario.track_files import read_tracks
from fleet.scenario.tracks import TracksSpec, scenario_from_tracks
from fleet.scenario.traffic import TrafficSpec, generate

N_FLIGHTS = int(os.environ.get("BENCH_TRACKS_FLIGHTS", "1000"))
STEP_S = 5.0
EPOCH = 1_700_000_000.0


def synthetic_tracks(n: int, seed: int = 0) -> pd.DataFrame:
    """ADS-B rows of n flights (see the module docstring)."""
    sc = parse_scenario(generate(TrafficSpec(20, seed=7)), "<bench>")
    origin = (sc.origin.lat_deg, sc.origin.lon_deg, sc.origin.alt_m)
    refs = []
    for ac in sc.aircraft:
        tr = plan_aircraft(ac)
        refs.append(tr.reference(np.arange(tr.t_start, tr.t_end + 1e-9, STEP_S)))
    rng = np.random.default_rng(seed)
    rows = []
    for i in range(n):
        ref = refs[i % len(refs)]
        p = ref["position"] + np.array([*rng.uniform(-100e3, 100e3, 2), 0.0])
        v = ref["velocity"]
        lat, lon, alt = enu_to_geodetic(p, origin)
        rows.append(
            pd.DataFrame(
                {
                    "timestamp": EPOCH + STEP_S * np.arange(len(p)),
                    "icao24": f"{i:06x}",
                    "callsign": f"BCH{i}",
                    "latitude": lat,
                    "longitude": lon,
                    "altitude": alt / M_PER_FT,
                    "groundspeed": np.hypot(v[:, 0], v[:, 1]) / MS_PER_KT,
                    "track": heading_from_north_deg(ref["psi"]),
                    "vertical_rate": v[:, 2] / MS_PER_FTMIN,
                }
            )
        )
    return pd.concat(rows, ignore_index=True)


def main() -> None:
    print(f"fleet scenario from-tracks ({N_FLIGHTS} flights)")
    table = synthetic_tracks(N_FLIGHTS)
    with tempfile.TemporaryDirectory() as tmp:
        csv, parquet = Path(tmp) / "tracks.csv", Path(tmp) / "tracks.parquet"
        iso = pd.to_datetime(table["timestamp"], unit="s", utc=True)
        table.assign(timestamp=iso.dt.strftime("%Y-%m-%dT%H:%M:%SZ")).to_csv(csv, index=False)
        table.to_parquet(parquet, index=False)
        t_csv = best_of(lambda: read_tracks(csv), repeat=3)
        t_pq = best_of(lambda: read_tracks(parquet), repeat=3)
        read = read_tracks(parquet)
    spec = TracksSpec(source="tracks.parquet")
    t0 = time.perf_counter()
    result = scenario_from_tracks(read, spec)
    t_conv = time.perf_counter() - t0
    n_rows = len(table)
    print(row(f"read the CSV table ({n_rows} rows, ISO times)", t_csv))
    print(row("read the Parquet table (Unix seconds)", t_pq, note=f"{t_csv / t_pq:.1f}x faster"))
    print(
        row(
            "from-tracks conversion (ENU, TWs, a plan per flight)",
            t_conv,
            note=f"{t_conv / N_FLIGHTS * 1e3:.1f} ms per flight; ratio to reading the CSV "
            f"{t_conv / t_csv:.0f}x, the Parquet {t_conv / t_pq:.0f}x; "
            f"{len(result.written)} written, {len(result.rejected)} left out",
        )
    )


if __name__ == "__main__":
    main()
