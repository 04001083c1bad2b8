"""GRIB2 forecast: loading and re-gridding one RAP-sized file (300 x 300 points x 37 levels x
4 variables, Lambert conformal, grid-relative winds) against the run time it serves (one
forecast hour) and against building the synthetic forecast on the same grid."""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np

from agents.atmosphere import altitude_from_pressure
from bench.common import best_of, row
from fleet.world.wind.forecast import JetParams, synthetic_forecast
from fleet.world.wind.grib2 import read_grib2
from fleet.world.wind.grid import WindGrid, rap_pressure_levels
from fleet.world.wind.regrid import Needs, regrid
from tests.grib_files import GribSpec, lambert_around, write_grib2

ORIGIN = (40.0, -100.0, 0.0)
LEVELS = tuple(int(p / 100) for p in rap_pressure_levels())  # 1000..100 hPa, 37 levels
JET = JetParams()
SERVES_S = 3600.0  # one RAP file: one forecast hour


def jet(lat, lon, z, t):
    """A westerly jet varying with latitude and altitude (toward east, north, up) [m/s]."""
    east = 10.0 + 30.0 * np.exp(-(((lat - 40.0) / 4.0) ** 2)) * np.clip(z / 11e3, 0.0, 1.0)
    north = 5.0 * np.sin(np.radians(4.0 * (lon + 100.0)))
    return east, north, 0.02 * np.cos(np.radians(3.0 * lat))


def main() -> None:
    print("GRIB2 forecast (one RAP-sized file: 300 x 300 x 37 levels x u, v, Omega, gh)")
    with tempfile.TemporaryDirectory() as tmp:
        path = str(Path(tmp) / "rap_f00.grib2")
        spec = GribSpec(
            lambert_around(*ORIGIN[:2], 300),
            jet,
            steps_h=(0,),
            levels_hpa=LEVELS,
            grid_relative=True,
            gh=lambda p, x: altitude_from_pressure(p) + 0.0 * x,
            temperature=False,
        )
        t0 = time.perf_counter()
        write_grib2(path, spec, ORIGIN)
        size = Path(path).stat().st_size
        print(f"  (file written in {time.perf_counter() - t0:.1f} s, {size / 2**20:.0f} MiB)")
        t_read = best_of(lambda: read_grib2(path, "wind.grib2[0]"), repeat=3)
        fields = read_grib2(path, "wind.grib2[0]")
        print(row("read (cfgrib + xarray on ecCodes)", t_read))
        for half_km in (200, 600):
            grid = WindGrid.covering(-half_km * 1e3, half_km * 1e3, -half_km * 1e3, half_km * 1e3)
            needs = Needs(ORIGIN, (1000.0, 12000.0), (0.0, 0.0))
            t_regrid = best_of(lambda g=grid, n=needs: regrid([fields], g, n), repeat=3)
            t_syn = best_of(lambda g=grid: synthetic_forecast(g, np.zeros(1), JET), repeat=3)
            total = t_read + t_regrid
            print(
                row(
                    f"re-grid onto {grid.nx} x {grid.ny} x {grid.nz} ({2 * half_km} km square)",
                    t_regrid,
                    note=f"synthetic forecast, same grid, one time: {t_syn * 1e3:.1f} ms "
                    f"(ratio {t_regrid / t_syn:.1f}x)",
                )
            )
            print(
                f"  read + re-grid = {total:.2f} s for the {SERVES_S:.0f} s of run time the file "
                f"serves: {total / SERVES_S:.2%} of it"
            )


if __name__ == "__main__":
    from fleet.run.threads import single_blas_thread

    single_blas_thread()  # as `python -m bench` and `fleet run`
    main()
