"""Fleet throughput (Ts = 2 s) as sim-seconds per wall-second: 10 and 100 aircraft in-process;
100 generated aircraft, 150 steps end to end with the workers (planning, wind, flight and
recording apart) against one worker in the same run; 1000 aircraft per step; the processes
mode (the lockstep's transport overhead, messages per second, loss at 100 aircraft); the
distributed mode through Zenoh's router (overhead and loss at 10 and 100 aircraft).

Sizes: BENCH_FLEET_STEPS (10 aircraft), BENCH_FLEET_STEPS_100, BENCH_FLEET_E2E_STEPS (150),
BENCH_FLEET_1000_STEPS (10; 0 skips the 1000-aircraft run), BENCH_FLEET_DIST_STEPS (20)."""

from __future__ import annotations

import dataclasses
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
STEPS_E2E = int(os.environ.get("BENCH_FLEET_E2E_STEPS", "150"))
STEPS_1000 = int(os.environ.get("BENCH_FLEET_1000_STEPS", "10"))
STEPS_DIST = int(os.environ.get("BENCH_FLEET_DIST_STEPS", "20"))


def _scenario(k: int, crossings: int, merges: int, box_km: float | None = None):  # noqa: ANN202
    """A generated scenario of k aircraft (the generator's airspace unless ``box_km``) and the
    time its generation took."""
    t0 = time.perf_counter()
    spec = TrafficSpec(k, 1, crossings=crossings, merges=merges)
    if box_km is not None:
        spec = dataclasses.replace(spec, box_km=float(box_km))
    sc = parse_scenario(generate(spec), f"<traffic {k}, {spec.box_km:.0f} km>")
    return sc, time.perf_counter() - t0


def _inprocess(sc, steps: int) -> tuple[float, float, float]:  # noqa: ANN001
    """(wall of the steps, setup wall, summed MPC solve time)."""
    marks: list[float] = []
    t0 = time.perf_counter()
    recs = run(sc, steps=steps, progress=lambda k, n: marks.append(time.perf_counter()))
    setup = marks[0] - t0 - (marks[1] - marks[0]) if len(marks) > 1 else 0.0
    wall = marks[-1] - (marks[0] - (marks[1] - marks[0]) if len(marks) > 1 else t0)
    return wall, setup, float(sum(r.solve_ms.sum() for r in recs) / 1e3)


def _timed_lockstep():  # noqa: ANN202
    """Patch LockstepWorld.run to keep each world's per-step timing; (timing, restore)."""
    import fleet.run.lockstep as ls

    timing: list = []
    orig = ls.LockstepWorld.run

    def run_and_keep(self, *a, **k):  # noqa: ANN001, ANN002, ANN003
        try:
            return orig(self, *a, **k)
        finally:
            timing.extend(self.timing)

    ls.LockstepWorld.run = run_and_keep
    return timing, lambda: setattr(ls.LockstepWorld, "run", orig)


def _processes(sc, steps: int, per_process: int):  # noqa: ANN001, ANN202
    with tempfile.TemporaryDirectory() as d:
        bus = ZenohBus(listen=[f"tcp/127.0.0.1:{free_tcp_port()}"])
        host = ProcessesHost(
            Path(d) / "agents", key=os.urandom(32), timeout_s=60.0,
            agents_per_process=per_process,
        )  # fmt: skip
        timing, restore = _timed_lockstep()
        prep = prepare(sc, steps)
        try:
            t0 = time.perf_counter()
            with prep.recording("bench", bus=bus, path=Path(d) / "run.mcap") as rec:
                world = fly(prep, host, rec)
            wall = time.perf_counter() - t0
        finally:
            restore()
            bus.close()
        r = rec.recorder
        moved = r.recorded + r.ignored  # every message on the run's keys the world saw
        return host, world, timing, wall, rec.expected, r.recorded, moved


def _workers_flight(sc, steps: int, workers: int, path: Path | None):  # noqa: ANN001, ANN202
    """(prep, wall of the flight, ms per step after the first, recorder busy s, close s);
    ``workers`` 1 flies in-process, as `fleet run --workers 1` does."""
    from fleet.run.inprocess import InProcessHost
    from fleet.run.workers import WorkersHost

    prep = prepare(sc, steps, workers=workers)
    host = WorkersHost(workers=workers) if workers > 1 else InProcessHost()
    marks: list[float] = []
    t0 = time.perf_counter()
    rec = prep.recording("bench", path=path)
    with rec:
        fly(prep, host, rec, lambda k, n: marks.append(time.perf_counter()))
        t_fly = time.perf_counter()
    t_end = time.perf_counter()
    per = (marks[-1] - marks[0]) / max(1, len(marks) - 1)
    return prep, t_fly - t0, per, rec.recorder.busy_s, t_end - t_fly


def _end_to_end() -> None:
    from fleet.run.workers import cores

    n = cores()
    print(
        f"100 generated aircraft, {STEPS_E2E} steps ({2 * STEPS_E2E} s), end to end with "
        f"--workers {n} (goal: >= 10 x real time, <= {STEPS_E2E * 0.2:g} s)"
    )
    t0 = time.perf_counter()
    sc, t_gen = _scenario(100, 1, 1)
    with tempfile.TemporaryDirectory() as d:
        prep, fly_s, per, rec_s, close_s = _workers_flight(sc, STEPS_E2E, n, Path(d) / "r.mcap")
    total = time.perf_counter() - t0 - t_gen
    tm = prep.timing
    print(
        f"  total {total:.1f} s = {2 * STEPS_E2E / total:.1f} x real time "
        f"({'ok' if total <= STEPS_E2E * 0.2 else 'MISSED'}): wind {tm['wind_s']:.2f} s, "
        f"planning {tm['planning_s']:.2f} s, flight {fly_s:.1f} s ({per * 1e3:.0f} ms/step), "
        f"of which recording {rec_s:.1f} s in the bus callbacks and {close_s:.2f} s to finish"
    )
    base_steps = max(5, STEPS_E2E // 5)
    _, _, per1, _, _ = _workers_flight(sc, base_steps, 1, None)
    print(
        f"  baseline --workers 1 (in-process, {base_steps} steps, memory only): "
        f"{per1 * 1e3:.0f} ms/step: "
        f"{n} workers {per1 / per:.2f} x faster per step"
    )


def _in_range(prep) -> float:  # noqa: ANN001
    """The mean number of aircraft in ADS-B range of each at the start of the run."""
    from fleet.run.lockstep import in_range

    st = prep.world.state
    near = in_range(st[:, 0:3], list(range(len(st))), prep.scenario.traffic.range_m)
    return float(np.mean([len(n) for n in near]))


def _thousand() -> None:
    if STEPS_1000 <= 0:
        return
    from fleet.run.workers import cores

    n = cores()
    # the generator's default airspace (300 km square: ten times the 100-aircraft run's
    # density, nearly every aircraft in range of every other), then one of the 100-aircraft
    # run's density (the side grown by sqrt(10): 949 km)
    for box in (TrafficSpec(1000, 1).box_km, TrafficSpec(100, 1).box_km * np.sqrt(10.0)):
        print(
            f"1000 generated aircraft in a {box:.0f} km square, {STEPS_1000} steps, "
            f"--workers {n} (goal: >= 1 x real time)"
        )
        sc, t_gen = _scenario(1000, 1, 1, box)
        prep, fly_s, per, rec_s, _ = _workers_flight(sc, STEPS_1000, n, None)
        print(
            f"  {per:.2f} s per step = {2.0 / per:.2f} x real time "
            f"({'ok' if per <= 2.0 else 'MISSED'}); {_in_range(prep):.0f} aircraft in range of "
            f"each; generation {t_gen:.0f} s, planning {prep.timing['planning_s']:.1f} s, "
            f"recording {rec_s / max(1, STEPS_1000):.2f} s per step; limits: the agent steps "
            f"(MPC ~2 ms each, the separation assurance over the aircraft in range), their "
            f"telemetry, and the world's step (each worker gets the frames of its agents' "
            f"ranges once, decoded once there)"
        )


def _distributed(k: int, steps: int, hosts: int) -> None:
    import subprocess
    import sys

    from comms.zenoh_bus import ZenohBus
    from fleet.run.distributed import DistributedHost
    from fleet.scenario import load_scenario

    sc0, _ = _scenario(k, 1 if k < 100 else 10, 1 if k < 100 else 10)
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "sc.toml"
        path.write_text(sc0.text)
        key_file = Path(d) / "run.key"
        key = os.urandom(32)
        key_file.write_text(key.hex() + "\n")
        sc = load_scenario(path)
        ep = f"tcp/127.0.0.1:{free_tcp_port()}"
        py = [sys.executable, "-m", "fleet"]
        router = subprocess.Popen(
            [*py, "router", "--listen", ep], stdout=subprocess.PIPE, text=True
        )
        agents = []
        try:
            assert "router listening" in router.stdout.readline()
            ids = [ac.id for ac in sc.aircraft]
            for h in range(hosts):
                mine = ",".join(ids[h::hosts])
                agents.append(
                    subprocess.Popen(
                        [
                            *py,
                            "agent",
                            str(path),
                            "--router",
                            ep,
                            "--run-id",
                            "bench",
                            "--aircraft",
                            mine,
                            "--key-file",
                            str(key_file),
                            "--workers",
                            "1",
                        ],
                        stdout=subprocess.DEVNULL,
                        stderr=subprocess.DEVNULL,
                    )  # fmt: skip
                )
            bus = ZenohBus(router=ep)
            prep = prepare(sc, steps)
            host = DistributedHost(bus, key=key, timeout_s=60.0)
            timing, restore = _timed_lockstep()
            try:
                host.gather(prep, "bench")
                with prep.recording("bench", bus=bus, path=Path(d) / "run.mcap") as rec:
                    world = fly(prep, host, rec)
            finally:
                restore()
                bus.close()
        finally:
            for p in agents:
                p.wait(60)
            router.terminate()
            router.wait(10)
    rt = np.array([t for t, _ in timing[1:]])
    over = (rt - np.array([a for _, a in timing[1:]])) * 1e3
    r = rec.recorder
    lost = rec.expected - r.recorded
    print(
        f"  {k} aircraft, {hosts} agent hosts, {steps} steps: lockstep overhead "
        f"{np.median(over):.1f} ms median, {np.percentile(over, 95):.1f} ms p95 per step "
        f"(round trip {np.median(rt) * 1e3:.0f} ms); messages lost {lost} "
        f"({r.recorded} of {rec.expected} recorded), agents lost {len(world.lost)}"
    )


def main() -> None:
    _end_to_end()
    _thousand()
    print("fleet --mode distributed: world, router and agent hosts on loopback (signed MAVLink)")
    _distributed(10, STEPS_DIST, 2)
    _distributed(100, STEPS_DIST, 2)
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
    from fleet.run.threads import single_blas_thread

    single_blas_thread()  # as `python -m bench` and `fleet run`: the world's BLAS on one thread
    main()
