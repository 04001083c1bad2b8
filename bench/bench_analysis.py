"""Separation analysis on synthetic traffic of 100 and 1000 aircraft (KD-tree against the dense
N x N check, measured in the same run), `fleet analyze` on a 100-aircraft MCAP, and the Monte
Carlo validation's wall time at the Sim 2 settings."""

from __future__ import annotations

import os
import tempfile
import time
from pathlib import Path

import numpy as np

from agents.detection import los_events, segment_los, state_based
from agents.units import M_PER_FT as FT
from agents.units import M_PER_NM as NM
from fleet.analysis.separation import min_separation

STEPS = int(os.environ.get("BENCH_ANALYSIS_STEPS", "1800"))
MC_RUNS = int(os.environ.get("BENCH_MC_RUNS", "20"))
MC_STEPS = int(os.environ.get("BENCH_MC_STEPS", "500"))
LOG_STEPS_1000 = int(os.environ.get("BENCH_LOG_STEPS_1000", "90"))  # the 1000-aircraft MCAP


def traffic(n: int, steps: int, seed: int = 0, ts: float = 2.0) -> tuple[np.ndarray, np.ndarray]:
    """n aircraft at 220-250 m/s on 8 flight levels, gently turning, in a square whose side
    grows as sqrt(n) (300 km for 100 aircraft): a constant traffic density."""
    rng = np.random.default_rng(seed)
    side = 300e3 * np.sqrt(n / 100)
    t = ts * np.arange(steps + 1)
    p = np.column_stack(
        [rng.uniform(-side / 2, side / 2, (n, 2)), 7000 + 300 * rng.integers(0, 8, n)]
    )
    h = rng.uniform(0, 2 * np.pi, n)
    sp = rng.uniform(220, 250, n)
    turn = rng.normal(0, 0.002, n)
    pos = np.empty((len(t), n, 3))
    vel = np.empty_like(pos)
    for k in range(len(t)):
        vel[k] = np.column_stack([sp * np.cos(h), sp * np.sin(h), np.zeros(n)])
        pos[k] = p
        p = p + ts * vel[k]
        h = h + turn * ts
    return t, pos, vel


def dense_los(t: np.ndarray, pos: np.ndarray, h: float, v: float) -> int:
    """The dense check: every pair on every segment (the baseline)."""
    n = pos.shape[1]
    ii, jj = np.triu_indices(n, 1)
    hits = 0
    for k in range(len(t) - 1):
        lo, _ = segment_los(pos[k, jj] - pos[k, ii], pos[k + 1, jj] - pos[k + 1, ii], h, v)
        hits += int(np.isfinite(lo).sum())
    return hits


def main() -> None:
    h, v, look = 5 * NM, 1000 * FT, 300.0
    print(
        f"separation analysis, synthetic traffic, {STEPS} steps of 2 s (goal: 1000 aircraft "
        f"<= 10 s)"
    )
    for n in (100, 1000):
        t, pos, vel = traffic(n, STEPS)
        t0 = time.perf_counter()
        los = los_events(t, pos, h, v)
        t_los = time.perf_counter() - t0
        t0 = time.perf_counter()
        for k in range(len(t)):
            state_based(pos[k], vel[k], h, v, look)
        t_cd = time.perf_counter() - t0
        t0 = time.perf_counter()
        min_separation(t, pos, 50 * NM)
        t_min = time.perf_counter() - t0
        sub = max(2, min(len(t), 20 if n >= 1000 else 200))  # the dense check on a sub-range
        t0 = time.perf_counter()
        dense_los(t[:sub], pos[:sub], h, v)
        t_dense = (time.perf_counter() - t0) * (len(t) - 1) / (sub - 1)
        total = t_los + t_cd + t_min
        print(
            f"  {n:>4} aircraft: LoS {t_los:6.2f} s ({len(los)} events), state-based CD "
            f"{t_cd:6.2f} s, min separation {t_min:6.2f} s; total {total:6.2f} s"
            + (f" (goal <= 10 s: {'ok' if total <= 10 else 'MISSED'})" if n == 1000 else "")
        )
        print(
            f"        dense N x N LoS ({sub - 1} segments timed, scaled to {len(t) - 1}): "
            f"{t_dense:8.1f} s -> KD-tree speedup {t_dense / t_los:6.1f} x"
        )
    from fleet.analysis.analyze import analyze_log
    from logs.reader import read_run
    from logs.synthetic import write_synthetic_log

    for n, k in ((100, 900), (1000, LOG_STEPS_1000)):
        with tempfile.TemporaryDirectory() as d:
            path = write_synthetic_log(Path(d) / "fleet.mcap", n, k, wind_samples=1)
            t0 = time.perf_counter()
            log = read_run(path)
            t_read = time.perf_counter() - t0
            t0 = time.perf_counter()
            doc = analyze_log(log)
            t_an = time.perf_counter() - t0
        print(
            f"  fleet analyze, {n} aircraft x {k} steps MCAP: read {t_read:.1f} s, analysis "
            f"{t_an:.1f} s (intent-based included), {len(doc['los_events'])} LoS events"
        )
    print(f"Monte Carlo at the Sim 2 settings: {MC_RUNS} runs x {MC_STEPS} steps, 2 jobs")
    from fleet.analysis.montecarlo import run_montecarlo
    from fleet.scenario import load_scenario, resolve_scenario_path

    sc = load_scenario(resolve_scenario_path("thesis-sim2"))
    with tempfile.TemporaryDirectory() as d:
        t0 = time.perf_counter()
        doc = run_montecarlo(sc, MC_RUNS, Path(d), steps=MC_STEPS, jobs=2)
        wall = time.perf_counter() - t0
    full = wall * 270 / MC_RUNS
    print(
        f"  {wall:.1f} s ({wall / MC_RUNS:.1f} s per run); Np = 270 runs: "
        + (f"{wall:.0f} s" if MC_RUNS == 270 else f"~{full:.0f} s scaled from {MC_RUNS} runs")
        + f" (goal <= 300 s: {'ok' if full <= 300 else 'MISSED'}); hp = {doc['hp_m']:.0f} m"
    )


if __name__ == "__main__":
    main()
