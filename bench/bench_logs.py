"""Logs at fleet scale: `fleet summary`, `fleet analyze` and `fleet replay --rrd` end to end
(each in its own process, as a user runs them) on a synthetic log (logs/synthetic.py) of
TWFLEET_BENCH_AIRCRAFT x TWFLEET_BENCH_STEPS (default 1000 x 900, the goals' size; e.g. 100
and 90 for a quick run). Baseline, in the same run: reading the same log with the mcap
package's StreamReader (what the reader did before), scaled from a part of the file when the
log is big; and the intent-based search step by step (what fleet analyze did before) on
INTENT_BASELINE_STEPS steps, scaled to the run, against the search over the whole run. Goals
(issue 14, at 1000 x 900): summary <= 30 s, analyze <= 90 s, replay <= 120 s; the ratios to
them are printed at that size (a small log's times are mostly the commands' start-up).

TWFLEET_BENCH_LOG=PATH reuses (or keeps) the log there instead of a temporary one."""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

AIRCRAFT = int(os.environ.get("TWFLEET_BENCH_AIRCRAFT", "1000"))
STEPS = int(os.environ.get("TWFLEET_BENCH_STEPS", "900"))
GOALS_S = {"summary": 30.0, "analyze": 90.0, "replay --rrd": 120.0}  # at 1000 x 900
BASELINE_MB = 300  # the StreamReader baseline reads at most this much of the file
INTENT_BASELINE_STEPS = 20  # steps of the step-by-step intent-based search, from the middle


def _scenario_text() -> str:
    from fleet.scenario import resolve_scenario_path

    return Path(resolve_scenario_path("thesis-sim2")).read_text()


def _fleet(*args: str) -> float:
    t0 = time.perf_counter()
    r = subprocess.run(
        [sys.executable, "-m", "fleet", *args], capture_output=True, text=True, check=False
    )
    wall = time.perf_counter() - t0
    if r.returncode != 0:
        raise RuntimeError(f"fleet {' '.join(args)}: exit {r.returncode}: {r.stderr[-2000:]}")
    return wall


def _stream_reader_s(path: Path) -> tuple[float, float]:
    """Wall time of the mcap package's StreamReader over the first BASELINE_MB of the file
    (every record, CRCs checked, as logs.reader did), and the share of the file read."""
    from mcap.exceptions import EndOfFile
    from mcap.stream_reader import StreamReader

    size = path.stat().st_size
    part = min(size, BASELINE_MB * 1_000_000)
    with open(path, "rb") as fh:
        data = fh.read(part)
    import io

    t0 = time.perf_counter()
    try:
        for _ in StreamReader(io.BytesIO(data), validate_crcs=True).records:
            pass
    except (EndOfFile, EOFError, Exception):  # the part ends inside a record
        pass
    return time.perf_counter() - t0, part / size


def _intent(log: object) -> None:
    """The intent-based search over the whole run against step by step (a sample of steps
    from the middle of the run, where the traffic is densest, scaled)."""
    import numpy as np

    from agents.detection import intent_based
    from agents.units import M_PER_FT, M_PER_NM
    from fleet.analysis.analyze import Intent, intent_detections

    acs = list(log.aircraft.values())
    t = acs[0].t
    pos = np.stack([a.state[:, 0:3] for a in acs], axis=1)
    h, v, look = 5 * M_PER_NM, 1000 * M_PER_FT, 300.0
    ts = float(t[1] - t[0])
    tau = ts * np.arange(int(np.floor(look / ts + 1e-9)) + 1)
    intents = [Intent(a) for a in acs]
    t0 = time.perf_counter()
    intent_detections(intents, t, tau, pos, h, v, look)
    t_run = time.perf_counter() - t0
    k0 = max(0, len(t) // 2 - INTENT_BASELINE_STEPS // 2)
    ks = range(k0, min(len(t), k0 + INTENT_BASELINE_STEPS))
    t0 = time.perf_counter()
    for k in ks:
        intent_based(np.stack([it.at(k, tau) for it in intents]), tau, h, v, look)
    t_step = (time.perf_counter() - t0) * len(t) / len(ks)
    print(
        f"  {'intent-based search, whole run':<40} {t_run:8.1f} s; step by step "
        f"{t_step:.1f} s (scaled from {len(ks)} steps): {t_step / t_run:.1f} x faster"
    )


def main() -> None:
    from logs.synthetic import write_synthetic_log

    scale = AIRCRAFT * STEPS / (1000 * 900)
    print(
        f"logs at fleet scale: a synthetic {AIRCRAFT}-aircraft x {STEPS}-step log "
        f"(TWFLEET_BENCH_AIRCRAFT / _STEPS); goals at 1000 x 900"
    )
    with tempfile.TemporaryDirectory() as d:
        keep = os.environ.get("TWFLEET_BENCH_LOG")
        path = Path(keep) if keep else Path(d) / "fleet.mcap"
        if not path.exists():
            t0 = time.perf_counter()
            write_synthetic_log(path, AIRCRAFT, STEPS, scenario_text=_scenario_text())
            print(f"  {'write the log (Recording)':<40} {time.perf_counter() - t0:8.1f} s")
        print(f"  {'log size':<40} {path.stat().st_size / 1e6:8.0f} MB")
        base, share = _stream_reader_s(path)
        base_full = base / share
        print(
            f"  {'baseline: StreamReader, records only':<40} {base_full:8.1f} s"
            + (f" (scaled from {share:.0%} of the file)" if share < 1 else "")
        )
        from logs.reader import RESULT_CHANNELS, read_run

        t0 = time.perf_counter()
        log = read_run(path, channels=RESULT_CHANNELS)
        t_read = time.perf_counter() - t0
        n = log.contents.count
        print(
            f"  {'read_run (the commands channels)':<40} {t_read:8.1f} s  {n / t_read:,.0f} "
            f"msg/s; {base_full / t_read:.1f} x faster than the baseline's records alone"
        )
        _intent(log)
        del log
        rrd = Path(d) / "fleet.rrd"
        for name, args in (
            ("summary", ("summary", str(path))),
            ("analyze", ("analyze", str(path))),
            ("replay --rrd", ("replay", str(path), "--rrd", str(rrd))),
        ):
            wall = _fleet(*args)
            goal = GOALS_S[name]
            ok = "ok" if wall <= goal else "MISSED"
            verdict = (
                f"goal <= {goal:g} s: ratio {wall / goal:.2f} ({ok})"
                if scale == 1
                else f"(goal <= {goal:g} s at 1000 x 900)"
            )
            print(f"  {'fleet ' + name:<40} {wall:8.1f} s  {verdict}")


if __name__ == "__main__":
    main()
