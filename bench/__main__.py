"""Run every benchmark: `python -m bench` (what `make bench` does), on one BLAS thread per
process like `fleet run` (fleet/threads.py)."""

from fleet.run.threads import single_blas_thread

single_blas_thread()

from bench import (  # noqa: E402
    bench_analysis,
    bench_avoidance,
    bench_fleet,
    bench_grib2,
    bench_logs,
    bench_mpc,
    bench_plan,
    bench_telemetry,
    bench_tracks,
    bench_wind,
    bench_world,
)

for mod in (
    bench_wind,
    bench_grib2,
    bench_world,
    bench_plan,
    bench_mpc,
    bench_telemetry,
    bench_fleet,
    bench_analysis,
    bench_logs,
    bench_avoidance,
    bench_tracks,
):
    mod.main()
    print()
