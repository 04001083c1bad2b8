"""Telemetry: recording overhead on the Sim 2 run, and replaying a 100-aircraft x 900-step log
into an .rrd."""

from __future__ import annotations

import os
import tempfile
import time
from pathlib import Path

from fleet.run.session import recording_for, run
from fleet.scenario import load_scenario, resolve_scenario_path
from logs.reader import read_run
from logs.replay import replay
from logs.synthetic import write_synthetic_log

SIM2_STEPS = int(os.environ.get("BENCH_SIM2_STEPS", "300"))
ROUNDS = int(os.environ.get("BENCH_ROUNDS", "4"))


def _sim2(to_file: bool, tmp: Path) -> float:
    """CPU time of the run (less sensitive than wall time to the machine's other load); the
    records are kept in memory either way (the summary is computed from them)."""
    sc = load_scenario(resolve_scenario_path("thesis-sim2"))
    t0 = time.process_time()
    with recording_for(sc, "bench", path=tmp / "sim2.mcap" if to_file else None) as rec:
        run(sc, steps=SIM2_STEPS, recording=rec)
    return time.process_time() - t0


def main() -> None:
    print(
        f"telemetry: Sim 2 ({SIM2_STEPS} steps) recorded to run.mcap and to memory only "
        f"(CPU time, best of {ROUNDS} alternating rounds)"
    )
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        plain, recorded = [], []
        for _ in range(ROUNDS):  # alternate, best of each: the machine's drift hits both
            plain.append(_sim2(False, tmp))
            recorded.append(_sim2(True, tmp))
        p, r = min(plain), min(recorded)
        size = (tmp / "sim2.mcap").stat().st_size / 1e6
        print(f"  {'recorded to memory only':<48} {p:10.2f} s")
        print(
            f"  {'recorded to run.mcap (' + f'{size:.1f} MB)':<48} {r:10.2f} s"
            f"  ratio {r / p:.3f} (goal <= 1.10: {'ok' if r / p <= 1.10 else 'MISSED'})"
        )
        print("replay: a synthetic 100-aircraft x 900-step log (logs/synthetic.py) into an .rrd")
        t0 = time.perf_counter()
        path = write_synthetic_log(tmp / "fleet.mcap", 100, 900)
        t_write = time.perf_counter() - t0
        t0 = time.perf_counter()
        log = read_run(path)
        t_read = time.perf_counter() - t0
        t0 = time.perf_counter()
        replay(log, rrd=str(tmp / "fleet.rrd"))
        t_rrd = time.perf_counter() - t0
        n = log.contents.count
        print(
            f"  {'write (Recording: Publisher + recorder)':<48} {t_write:10.2f} s"
            f"  {n / t_write:,.0f} msg/s"
        )
        print(f"  {'read_run (decode to arrays)':<48} {t_read:10.2f} s  {n / t_read:,.0f} msg/s")
        print(f"  {'Rerun recording to .rrd (send_columns)':<48} {t_rrd:10.2f} s")
        total = t_read + t_rrd
        print(
            f"  {'MCAP -> .rrd in all':<48} {total:10.2f} s  "
            f"(goal <= 30 s: {'ok' if total <= 30 else 'MISSED'}; "
            f"{path.stat().st_size / 1e6:.0f} MB MCAP, "
            f"{(tmp / 'fleet.rrd').stat().st_size / 1e6:.0f} MB .rrd)"
        )


if __name__ == "__main__":
    main()
