"""Run every benchmark: `python -m bench` (what `make bench` does)."""

from bench import bench_plan, bench_wind, bench_world

for mod in (bench_wind, bench_world, bench_plan):
    mod.main()
    print()
