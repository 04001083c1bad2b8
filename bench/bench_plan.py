"""TW trajectory generator: planning time per Table 4.1 set and random 12-window sets;
sampling the reference at 10^4 times."""

from __future__ import annotations

import time

import numpy as np

from agents.params import preset
from agents.trajectory import design_limits, plan
from agents.trajectory.random_tws import random_tws
from bench.common import best_of, row
from fleet.planning import plan_aircraft
from fleet.scenario import load_scenario, resolve_scenario_path


def main() -> None:
    print("trajectory generator (thesis Chapter 4)")
    for name in ("table41a", "table41b", "table41c", "table41c-shortest"):
        ac = load_scenario(resolve_scenario_path(name)).aircraft[0]
        t = best_of(lambda ac=ac: plan_aircraft(ac), repeat=3)
        goal = 0.5 if len(ac.tws) <= 12 else None
        print(row(f"plan {name} ({len(ac.tws)} TWs)", t, goal_s=goal))
    lim = design_limits(preset("thesis-sim2"), 850 / 3.6)
    times = []
    for seed in range(200):
        tws, psi0 = random_tws(np.random.default_rng(seed), 850 / 3.6, n=(12, 12))
        t0 = time.perf_counter()
        plan(tws, lim, psi0)
        times.append(time.perf_counter() - t0)
        if len(times) == 20:
            break
    times_a = np.array(times)
    print(row("plan random 12-TW set, median of 20", float(np.median(times_a)), goal_s=0.5))
    print(row("plan random 12-TW set, worst of 20", float(times_a.max()), goal_s=0.5))
    traj = plan_aircraft(load_scenario(resolve_scenario_path("table41c")).aircraft[0])
    ts = np.random.default_rng(0).uniform(traj.t_start, traj.t_end, 10_000)
    t_ref = best_of(lambda: traj.reference(ts), repeat=9)
    t_loop = best_of(lambda: [traj.reference(ts[i : i + 1]) for i in range(200)], repeat=3) * 50
    print(
        row(
            "reference(t) at 10^4 times",
            t_ref,
            goal_s=0.010,
            note=f"10^4 one-time calls (extrapolated from 200): {t_loop:.2f} s, "
            f"ratio {t_loop / t_ref:.0f}x",
        )
    )


if __name__ == "__main__":
    main()
