"""GRIB2 forecast: loading and re-gridding one RAP-sized file (300 x 300 points x 37 levels x
4 variables, Lambert conformal, grid-relative winds) against the run time it serves (one
forecast hour) and against building the synthetic forecast on the same grid; and a
`fleet run`-like flight on that forecast (the f00 file and its f01 successor: the hour they
span), timing the load (the run's truth wind: reading and re-gridding both files) against
the wall time of flying the hour (a fixed number of steps flown, scaled to the hour)."""

from __future__ import annotations

import dataclasses
import tempfile
import time
from pathlib import Path

import numpy as np

from agents.atmosphere import altitude_from_pressure
from bench.common import best_of, row
from fleet.run.inprocess import InProcessHost
from fleet.run.prepare import prepare
from fleet.run.session import fly
from fleet.scenario import load_scenario
from fleet.world.wind.forecast import JetParams, synthetic_forecast
from fleet.world.wind.grib2 import read_grib2
from fleet.world.wind.grid import WindGrid, rap_pressure_levels
from fleet.world.wind.regrid import Needs, regrid
from tests.grib_files import GribSpec, lambert_around, write_grib2

ORIGIN = (40.0, -100.0, 0.0)
LEVELS = tuple(int(p / 100) for p in rap_pressure_levels())  # 1000..100 hPa, 37 levels
JET = JetParams()
SERVES_S = 3600.0  # one RAP file: one forecast hour
N_AIRCRAFT = 3
FLIGHT_STEPS = 60  # flown, then scaled to the hour
SPEED_KMH = 850.0


def jet(lat, lon, z, t):
    """A westerly jet varying with latitude and altitude (toward east, north, up) [m/s]."""
    east = 10.0 + 30.0 * np.exp(-(((lat - 40.0) / 4.0) ** 2)) * np.clip(z / 11e3, 0.0, 1.0)
    north = 5.0 * np.sin(np.radians(4.0 * (lon + 100.0)))
    return east, north, 0.02 * np.cos(np.radians(3.0 * lat))


def flight_scenario(folder: Path) -> str:
    """A scenario of N_AIRCRAFT westerly flights at 6-10 km, 20 km apart, for the hour the
    files rap_f00 and rap_f01 in ``folder`` span; its path."""
    half_km = 0.5 * SPEED_KMH * SERVES_S / 3600.0
    text = [
        "[scenario]",
        'name = "grib2-bench"',
        "seed = 1",
        f"duration_s = {SERVES_S:g}",
        f"origin = {{ lat_deg = {ORIGIN[0]}, lon_deg = {ORIGIN[1]}, alt_m = 0.0 }}",
        "[wind]",
        'preset = "thesis"',
        'forecast = "grib2"',
        'grib2 = ["rap_f00.grib2", "rap_f01.grib2"]',
    ]
    for i in range(N_AIRCRAFT):
        y, z = 20.0 * (i - (N_AIRCRAFT - 1) / 2), 6.0 + 2.0 * i
        tws = ", ".join(
            f"{{ x_km = {-half_km + 2 * half_km * f:.3f}, y_km = {y:g}, z_km = {z:g}, "
            f"t_s = {SERVES_S * f:g} }}"
            for f in np.linspace(0.0, 1.0, 7)
        )
        text += [
            "[[aircraft]]",
            f'id = "AC{i + 1}"',
            'model = "complex"',
            'params = "thesis-sim2"',
            f"speed_kmh = {SPEED_KMH:g}",
            f"initial = {{ x_km = {-half_km:g}, y_km = {y:g}, z_km = {z:g}, "
            f"vx_kmh = {SPEED_KMH:g}, vy_kmh = 0, vz_kmh = 0 }}",
            f"tws = [{tws}]",
        ]
    path = folder / "flight.toml"
    path.write_text("\n".join(text) + "\n")
    return str(path)


def flight(folder: Path) -> None:
    """The load (prepare's truth wind: both files read and re-gridded, plus the stochastic
    field as in any run) against flying the hour they serve."""
    sc = load_scenario(flight_scenario(folder))
    prep = prepare(sc, steps=FLIGHT_STEPS)
    load_s = prep.timing["wind_s"]
    with prep.recording("bench") as rec:
        t0 = time.perf_counter()
        fly(prep, InProcessHost(), rec)
        flown_s = time.perf_counter() - t0
    ts = sc.aircraft[0].controller.ts_s
    hour_steps = round(SERVES_S / ts)
    run_s = flown_s / FLIGHT_STEPS * hour_steps
    g = prep.wind.grid
    print(
        row(
            f"load: 2 files read + re-grid onto {g.nx} x {g.ny} x {g.nz}",
            load_s,
            note="the run's truth wind (with its stochastic field)",
        )
    )
    print(
        row(
            f"fly {N_AIRCRAFT} aircraft, {FLIGHT_STEPS} steps of {ts:g} s",
            flown_s,
            note=f"scaled to the {SERVES_S:.0f} s served ({hour_steps} steps): {run_s:.1f} s",
        )
    )
    print(
        f"  load / run wall time = {load_s:.2f} s / {run_s:.1f} s = {load_s / run_s:.1%} "
        f"(planning {prep.timing['planning_s']:.2f} s aside)"
    )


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
        print("  a `fleet run`-like flight on the forecast (rap_f00 + rap_f01: the hour served)")
        write_grib2(str(Path(tmp) / "rap_f01.grib2"), dataclasses.replace(spec, steps_h=(1,)),
                    ORIGIN)  # fmt: skip
        flight(Path(tmp))


if __name__ == "__main__":
    from fleet.run.threads import single_blas_thread

    single_blas_thread()  # as `python -m bench` and `fleet run`
    main()
