"""Run every benchmark: `python -m bench` (what `make bench` does)."""

from bench import bench_wind, bench_world

for mod in (bench_wind, bench_world):
    mod.main()
    print()
