"""Fleet throughput in-process (10 and 100 aircraft, Ts = 2 s) as sim-seconds per wall-second,
and the processes mode: the lockstep's transport overhead per step for 10 agents, messages per
second on the Zenoh bus, and message loss at 100 aircraft."""

from __future__ import annotations

import os
import tempfile
import time
from pathlib import Path

import numpy as np

from comms.zenoh_bus import ZenohBus, free_tcp_port
from fleet.run.processes import ProcessesHost
from fleet.run.session import fly, prepare, run
from fleet.scenario import parse_scenario
from fleet.scenario.traffic import TrafficSpec, generate

STEPS_10 = int(os.environ.get("BENCH_FLEET_STEPS", "100"))
STEPS_100 = int(os.environ.get("BENCH_FLEET_STEPS_100", "10"))


def _scenario(k: int, crossings: int, merges: int):  # noqa: ANN202
    t0 = time.perf_counter()
    sc = parse_scenario(
        generate(TrafficSpec(k, 1, crossings=crossings, merges=merges)), f"<traffic {k}>"
    )
    return sc, time.perf_counter() - t0


def _inprocess(sc, steps: int) -> tuple[float, float, float]:  # noqa: ANN001
    """(wall of the steps, setup wall, summed MPC solve time)."""
    marks: list[float] = []
    t0 = time.perf_counter()
    recs = run(sc, steps=steps, progress=lambda k, n: marks.append(time.perf_counter()))
    setup = marks[0] - t0 - (marks[1] - marks[0]) if len(marks) > 1 else 0.0
    wall = marks[-1] - (marks[0] - (marks[1] - marks[0]) if len(marks) > 1 else t0)
    return wall, setup, float(sum(r.solve_ms.sum() for r in recs) / 1e3)


def _processes(sc, steps: int, per_process: int):  # noqa: ANN001, ANN202
    with tempfile.TemporaryDirectory() as d:
        bus = ZenohBus(listen=[f"tcp/127.0.0.1:{free_tcp_port()}"])
        host = ProcessesHost(
            Path(d) / "agents", key=os.urandom(32), timeout_s=60.0,
            agents_per_process=per_process,
        )  # fmt: skip
        timing: list = []
        import fleet.run.lockstep as ls

        orig = ls.LockstepWorld.run

        def run_and_keep(self, *a, **k):  # noqa: ANN001, ANN002, ANN003
            try:
                return orig(self, *a, **k)
            finally:
                timing.extend(self.timing)

        ls.LockstepWorld.run = run_and_keep
        prep = prepare(sc, steps)
        try:
            t0 = time.perf_counter()
            with prep.recording("bench", bus=bus, path=Path(d) / "run.mcap") as rec:
                world = fly(prep, host, rec)
            wall = time.perf_counter() - t0
        finally:
            ls.LockstepWorld.run = orig
            bus.close()
        r = rec.recorder
        moved = r.recorded + r.ignored  # every message on the run's keys the world saw
        return host, world, timing, wall, rec.expected, r.recorded, moved


def main() -> None:
    print("fleet in-process, Ts = 2 s (sim-seconds per wall-second; goal: 100 aircraft >= 10)")
    for k, steps in ((10, STEPS_10), (100, STEPS_100)):
        sc, t_gen = _scenario(k, 1 if k < 100 else 10, 1 if k < 100 else 10)
        wall, setup, solve = _inprocess(sc, steps)
        ratio = steps * 2.0 / wall
        print(
            f"  {k:>3} aircraft, {steps} steps: {wall / steps * 1e3:8.1f} ms/step, "
            f"{ratio:6.2f} x real time; MPC solves {100 * solve / wall:4.1f} % of it "
            f"({solve / steps / k * 1e3:.1f} ms per aircraft and step); setup {setup:.1f} s "
            f"(planning), scenario generated in {t_gen:.1f} s"
            + ("" if k < 100 else f"  goal >= 10 x: {'ok' if ratio >= 10 else 'MISSED'}")
        )
    print(
        "  limits: one core runs every agent in-process; per aircraft and step the MPC "
        "(QP build + piqp) dominates, then the wind models and the MAVLink lockstep"
    )
    print("fleet --mode processes (signed MAVLink over Zenoh on loopback)")
    sc, _ = _scenario(10, 1, 1)
    host, world, timing, wall, expected, recorded, moved = _processes(sc, 50, 1)
    rt = np.array([t for t, _ in timing[1:]])
    agent = np.array([a for _, a in timing[1:]])
    over = (rt - agent) * 1e3
    print(
        f"  10 agents, 10 processes, 50 steps: round trip {np.median(rt) * 1e3:.1f} ms median, "
        f"slowest agent {np.median(agent) * 1e3:.1f} ms; lockstep overhead "
        f"{np.median(over):.2f} ms median, {np.percentile(over, 95):.2f} ms p95 per step"
    )
    print(
        f"  bus: {moved / wall:,.0f} messages/s seen by the world over the run "
        f"({moved} messages, {wall:.1f} s incl. {host.startup_s:.1f} s start-up); "
        f"recorded {recorded} of {expected} expected"
    )
    sc100, _ = _scenario(100, 10, 10)
    host, world, timing, wall, expected, recorded, moved = _processes(sc100, STEPS_100, 10)
    lost = len(world.lost)
    print(
        f"  100 aircraft, 10 processes of 10 agents, {STEPS_100} steps: {recorded} of "
        f"{expected} telemetry messages recorded, {lost} agents lost "
        f"({'zero loss' if recorded == expected and lost == 0 else 'LOSS'}); "
        f"{moved / wall:,.0f} messages/s"
    )


if __name__ == "__main__":
    main()
