"""TW trajectory generator (thesis Chapter 4): planning time per generated aircraft (4-8 TWs, as
`fleet scenario new` makes them) and per Table 4.1 set; the Algorithm 1 search against its
whole-grid reference in the same run; sampling the reference at 10^4 times.

Before the fast search (issue 12), on the 2-core machine of these notes: a generated aircraft
took 0.51 s median and 0.84 s p95 to plan (0.55 s in the issue: 9 minutes for 1000 aircraft),
Table 4.1 (a) 173 ms, (b) 301 ms, (c) 204 ms, (c) with Dref = 0 361 ms. The whole-grid row
below still has the lean root finders and the closed-form gamma2, so its ratio is the pruning's
share of the gain only.
"""

from __future__ import annotations

import time

import numpy as np

from agents.params import preset
from agents.trajectory import design_limits, plan
from agents.trajectory.leg import design_leg
from agents.trajectory.random_tws import random_tws
from bench.common import best_of, row
from fleet.scenario import load_scenario, parse_scenario, resolve_scenario_path
from fleet.scenario.planning import plan_aircraft
from fleet.scenario.traffic import TrafficSpec, generate

N_AIRCRAFT = 60


def main() -> None:
    print("trajectory generator (thesis Chapter 4)")
    t0 = time.perf_counter()
    text = generate(TrafficSpec(N_AIRCRAFT, seed=7))
    t_gen = time.perf_counter() - t0
    aircraft = parse_scenario(text, "<generated>").aircraft
    times = np.array([best_of(lambda ac=ac: plan_aircraft(ac), repeat=3) for ac in aircraft])
    n_tws = sorted({len(ac.tws) for ac in aircraft})
    label = f"{n_tws[0]}-{n_tws[-1]} TWs"
    print(row(f"plan a generated aircraft ({label}), median", float(np.median(times)), 0.050))
    print(row(f"plan a generated aircraft ({label}), p95", float(np.percentile(times, 95)), 0.050))
    print(
        row(
            f"fleet scenario new --aircraft {N_AIRCRAFT}",
            t_gen,
            note=f"{t_gen / N_AIRCRAFT * 1e3:.1f} ms per aircraft, checking feasibility included",
        )
    )
    # Algorithm 1 alone, on every leg of the first 15 aircraft: pruned vs the whole grid
    legs = [
        (leg.ends, traj.limits.path, leg.path.dref_m)
        for traj in (plan_aircraft(ac) for ac in aircraft[:15])
        for leg in traj.legs
    ]
    t_fast = best_of(lambda: [design_leg(*leg) for leg in legs], repeat=3) / len(legs)
    t_full = best_of(lambda: [design_leg(*leg, prune=False) for leg in legs], repeat=1) / len(legs)
    print(
        row(
            f"Algorithm 1 per leg ({len(legs)} generated legs)",
            t_fast,
            note=f"whole grid: {t_full * 1e3:.1f} ms, ratio {t_full / t_fast:.1f}x",
        )
    )
    for name in ("table41a", "table41b", "table41c", "table41c-shortest"):
        ac = load_scenario(resolve_scenario_path(name)).aircraft[0]
        t = best_of(lambda ac=ac: plan_aircraft(ac), repeat=3)
        print(row(f"plan {name} ({len(ac.tws)} TWs)", t, goal_s=0.5))
    lim = design_limits(preset("thesis-sim2"), 850 / 3.6)
    t12 = []
    for seed in range(20):
        tws, psi0 = random_tws(np.random.default_rng(seed), 850 / 3.6, n=(12, 12))
        t12.append(best_of(lambda tws=tws, psi0=psi0: plan(tws, lim, psi0), repeat=1))
    print(row("plan random 12-TW set, median of 20", float(np.median(t12)), goal_s=0.5))
    print(row("plan random 12-TW set, worst of 20", float(np.max(t12)), goal_s=0.5))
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
