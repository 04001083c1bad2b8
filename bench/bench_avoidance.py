"""Conflict detection and resolution, avoidance "none" against "mpc" and "mvp" in the same run.

1. The cost per agent step on generated traffic (10 aircraft x 100 steps, 100 aircraft x 20
   steps, in-process on one core): the flight's wall time per aircraft-step in each mode, the
   difference to "none" and the ratio, and the parts of the agent step: the separation
   assurance (agents.avoidance.SeparationAssurance.step, timed by a wrapper patched in here
   only: detection alone with "none", detection and resolution otherwise) and the MPC solve.
2. The README's side-by-side table (Markdown): every designed encounter and generated traffic
   (20 aircraft, 4 crossings, 2 merges, seeds 1..5) flown with each mode, two flights at a
   time; per mode the losses of separation, the minimum separation (horizontal, at a LoS or
   a closest approach within the vertical minimum), the extra path and fuel against the
   plans, the largest |TW time error| (TWs not crossed: missed; the last TW lies at the
   run's end, so one reached a moment late counts too) and the re-plans.

`python -m bench` runs both, the table on BENCH_AVOIDANCE_SEEDS ("1"; "none" leaves it out);
`python -m bench.bench_avoidance --table [--seeds 1-5 | --quick]` prints only the table.
Sizes: BENCH_AVOIDANCE_STEPS_10 (100), BENCH_AVOIDANCE_STEPS_100 (20)."""

from __future__ import annotations

import argparse
import os
import re
import time
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import TypedDict

import numpy as np

from agents import agent as agent_mod
from agents import avoidance as avoidance_mod
from fleet.run.inprocess import InProcessHost
from fleet.run.session import fly, prepare
from fleet.run.threads import single_blas_thread
from fleet.scenario import Scenario, parse_scenario
from fleet.scenario.encounters import ENCOUNTERS, encounter
from fleet.scenario.traffic import TrafficSpec, generate

MODES = ("none", "mpc", "mvp")
STEPS_10 = int(os.environ.get("BENCH_AVOIDANCE_STEPS_10", "100"))
STEPS_100 = int(os.environ.get("BENCH_AVOIDANCE_STEPS_100", "20"))
# (aircraft, crossings, merges, steps) of part 1; 10 aircraft hold at most 5 designed pairs
COST_SIZES = ((10, 3, 2, STEPS_10), (100, 10, 5, STEPS_100))
TABLE_TRAFFIC = (20, 4, 2)  # the table's generated traffic: aircraft, crossings, merges
TABLE_SEEDS = (1, 2, 3, 4, 5)
WORKERS = 2  # the table's flights at a time (the machine's cores)
BEYOND_LAST_TW_S = 30.0  # the table's flights go on past the last TW, so that it is crossed


def with_avoidance(text: str, mode: str) -> str:
    """The scenario text with ``avoidance = "<mode>"`` in every aircraft's controller table."""
    out, n = re.subn(r"(\[aircraft\.controller\]\n)", rf'\1avoidance = "{mode}"\n', text)
    if n == 0:
        raise ValueError("no [aircraft.controller] table to set the avoidance in")
    return out


def traffic_text(k: int, seed: int, crossings: int, merges: int) -> str:
    """Generated traffic (fleet.scenario.traffic), avoidance left to the caller."""
    return generate(TrafficSpec(k, seed, crossings=crossings, merges=merges))


# --- part 1: the cost per agent step -----------------------------------------------------------


@dataclass
class StepTimes:
    """What the patched wrappers saw over one flight."""

    agent_s: list[float] = field(default_factory=list)  # every Agent.step
    assurance_s: list[float] = field(default_factory=list)  # every SeparationAssurance.step
    solve_ms: list[float] = field(default_factory=list)  # every step's MPC solve
    resolving: int = 0  # agent steps with an active resolution
    with_rows: int = 0  # agent steps whose MPC had separation rows (avoidance "mpc")


@contextmanager
def timed_steps() -> Iterator[StepTimes]:
    """Time every Agent.step and SeparationAssurance.step while inside (patched classes,
    restored on exit)."""
    times = StepTimes()
    plain_agent = agent_mod.Agent.step
    plain_assure = avoidance_mod.SeparationAssurance.step

    def agent_step(self, *a, **k):  # noqa: ANN001, ANN002, ANN003, ANN202
        t0 = time.perf_counter()
        out = plain_agent(self, *a, **k)
        times.agent_s.append(time.perf_counter() - t0)
        times.solve_ms.append(float(out.mpc.solve_ms))
        av = out.avoidance
        if av is not None:
            times.resolving += bool(av.active)
            times.with_rows += bool(len(av.rows.steps))
        return out

    def assure_step(self, *a, **k):  # noqa: ANN001, ANN002, ANN003, ANN202
        t0 = time.perf_counter()
        out = plain_assure(self, *a, **k)
        times.assurance_s.append(time.perf_counter() - t0)
        return out

    agent_mod.Agent.step = agent_step
    avoidance_mod.SeparationAssurance.step = assure_step
    try:
        yield times
    finally:
        agent_mod.Agent.step = plain_agent
        avoidance_mod.SeparationAssurance.step = plain_assure


@dataclass
class Cost:
    """One mode's flight: wall [s], agent steps and the wrappers' times."""

    mode: str
    wall_s: float
    steps: int
    times: StepTimes

    def per_step_ms(self) -> float:
        """Flight wall time per aircraft-step [ms]."""
        return 1e3 * self.wall_s / self.steps

    def mean_ms(self, values: list[float], scale: float = 1e3) -> float:
        """Mean of ``values`` per agent step [ms]."""
        return scale * sum(values) / max(1, self.steps)


def flight_cost(sc: Scenario, steps: int, mode: str) -> Cost:
    """Fly ``steps`` in-process (planning apart) and time it; the denominator is the agent
    steps the wrappers counted."""
    prep = prepare(sc, steps)
    with timed_steps() as times, prep.recording("bench-avoidance") as rec:
        t0 = time.perf_counter()
        fly(prep, InProcessHost(), rec)
        wall = time.perf_counter() - t0
    return Cost(mode, wall, len(times.agent_s), times)


def _warm_up() -> None:
    """A few steps of a designed crossing in each mode: first calls (imports, caches, the
    resolution paths) out of the timed flights."""
    for mode in MODES:
        sc = parse_scenario(encounter("crossing-90", mode), "<warm-up>")
        flight_cost(sc, 5, mode)


def cost_lines(costs: Sequence[Cost]) -> list[str]:
    """The printed lines of one fleet size, every mode against the first ("none")."""
    base = costs[0]
    b_step, b_assure = base.per_step_ms(), base.mean_ms(base.times.assurance_s)
    out = []
    for c in costs:
        step, assure = c.per_step_ms(), c.mean_ms(c.times.assurance_s)
        vs = "" if c is base else f" ({step - b_step:+.3f} ms, {step / b_step:.2f} x none)"
        vs_a = "" if c is base else f" ({assure - b_assure:+.3f} ms, {assure / b_assure:.2f} x)"
        out.append(
            f"    {c.mode:<4} {step:7.3f} ms per aircraft-step{vs:<26} agent step "
            f"{c.mean_ms(c.times.agent_s):6.3f} ms: assurance {assure:6.3f} ms{vs_a:<24} "
            f"MPC solve {c.mean_ms(c.times.solve_ms, 1.0):6.3f} ms; resolving in "
            f"{c.times.resolving} of {c.steps} agent steps ({c.times.with_rows} with rows); "
            f"flight {c.wall_s:.1f} s"
        )
    return out


def print_costs() -> None:
    """Part 1: print the cost of each mode per agent step, at each fleet size."""
    print(
        'avoidance cost per agent step, generated traffic, in-process (one core): "none" '
        "detects only; the rest is resolution (measured against it in this run)"
    )
    _warm_up()
    for k, crossings, merges, steps in COST_SIZES:
        t0 = time.perf_counter()
        text = traffic_text(k, 1, crossings, merges)
        t_gen = time.perf_counter() - t0
        print(
            f"  {k} aircraft x {steps} steps ({crossings} crossings, {merges} merges; "
            f"generated in {t_gen:.1f} s)"
        )
        runs = [
            flight_cost(parse_scenario(with_avoidance(text, m), f"<traffic {k} {m}>"), steps, m)
            for m in MODES
        ]
        for line in cost_lines(runs):
            print(line)


# --- part 2: the side-by-side table ------------------------------------------------------------


class Numbers(TypedDict):
    """One flight's row cells (what a table worker returns)."""

    scenario: str
    mode: str
    los: int  # losses of separation (LoS events)
    min_h_nm: float | None  # the smallest horizontal distance, vertically unseparated (LoS, CPA)
    min_v_ft: float | None  # the vertical distance then
    extra_path_km: float  # summed over aircraft
    extra_fuel_kg: float | None  # summed; None when any aircraft's plan fuel is unknown
    max_tw_error_s: float | None  # the largest |time error| of the TWs crossed
    tw_missed: int  # TWs not crossed
    replans: int


def numbers_of(doc: dict, sc: Scenario, scenario: str, mode: str) -> Numbers:
    """A flight's numbers from its analysis document (fleet.analysis.analyze.analyze_log).
    The minimum separation is the smallest horizontal distance at a LoS or at a pair's closest
    approach that is within the vertical minimum then: a pair passing over another on the
    next flight level is separated, however close horizontally."""
    near = [(e["min_h_nm"], e["min_v_ft"]) for e in doc["los_events"]]
    near += [(m["min_h_nm"], m["min_v_ft"]) for m in doc["min_separation"]
             if m["min_v_ft"] < doc["v_ft"]]  # fmt: skip
    min_h, min_v = min(near) if near else (None, None)
    plan = doc["against_plan"].values()
    fuel = [p["extra_fuel_kg"] for p in plan]
    errors: list[float] = []
    missed = 0
    for ac in sc.aircraft:
        crossed = [c for c in doc["tw_compliance"].get(ac.id, []) if c["time_error_s"] is not None]
        errors += [abs(c["time_error_s"]) for c in crossed]
        missed += len(ac.tws) - len(crossed)
    return Numbers(
        scenario=scenario,
        mode=mode,
        los=len(doc["los_events"]),
        min_h_nm=min_h,
        min_v_ft=min_v,
        extra_path_km=sum(p["extra_path_m"] for p in plan) / 1e3,
        extra_fuel_kg=None if None in fuel else float(sum(fuel)),
        max_tw_error_s=max(errors) if errors else None,
        tw_missed=missed,
        replans=sum(p["replans"] for p in plan),
    )


def fly_numbers(scenario: str, mode: str, text: str) -> Numbers:
    """Fly one scenario text in-process (a table worker) and return its numbers."""
    from fleet.analysis.analyze import analyze_log
    from fleet.run.session import recording_for, run

    sc = parse_scenario(text, f"<{scenario} {mode}>")
    run_id = re.sub(r"[^A-Za-z0-9_.-]+", "-", f"{scenario}-{mode}")
    last = max(ac.tws[-1].t_s for ac in sc.aircraft)
    ts = min(ac.controller.ts_s for ac in sc.aircraft)
    steps = int(np.ceil((last + BEYOND_LAST_TW_S) / ts))  # so that the last TWs are crossed
    with recording_for(sc, run_id) as rec:
        run(sc, steps=steps, recording=rec)
    return numbers_of(analyze_log(rec.log()), sc, scenario, mode)


def table_flights(seeds: Sequence[int]) -> list[tuple[str, str, str]]:
    """(row label, mode, scenario text) of every flight of the table, in the table's order."""
    k, crossings, merges = TABLE_TRAFFIC
    out = [(kind, m, encounter(kind, m)) for kind in ENCOUNTERS for m in MODES]
    for s in seeds:
        base = traffic_text(k, s, crossings, merges)
        out += [(f"traffic-{k} seed {s}", m, with_avoidance(base, m)) for m in MODES]
    return out


def fly_table(seeds: Sequence[int], workers: int = WORKERS) -> list[Numbers]:
    """Every flight of the table, ``workers`` at a time (the longest first), in the table's
    order; with more than one seed, the traffic's seeds summed in a last row per mode."""
    flights = table_flights(seeds)
    order = sorted(range(len(flights)), key=lambda i: not flights[i][0].startswith("traffic"))
    with ProcessPoolExecutor(max_workers=workers, initializer=single_blas_thread) as ex:
        futures = {i: ex.submit(fly_numbers, *flights[i]) for i in order}
        try:
            out = [futures[i].result() for i in range(len(flights))]
        except BaseException:  # a failed flight: the ones not started yet are not flown
            ex.shutdown(cancel_futures=True)
            raise
    if len(seeds) > 1:
        k = TABLE_TRAFFIC[0]
        label = f"traffic-{k} seeds {','.join(map(str, seeds))}"
        for m in MODES:
            out.append(combined([n for n in out if n["mode"] == m and
                                 n["scenario"].startswith("traffic")], label))  # fmt: skip
    return out


def combined(runs: Sequence[Numbers], scenario: str) -> Numbers:
    """Several flights of one mode as one row: sums, the smallest separation, the largest
    TW error."""
    near = min((n for n in runs if n["min_h_nm"] is not None),
               key=lambda n: n["min_h_nm"], default=None)  # fmt: skip
    fuel = [n["extra_fuel_kg"] for n in runs]
    errors = [n["max_tw_error_s"] for n in runs if n["max_tw_error_s"] is not None]
    return Numbers(
        scenario=scenario,
        mode=runs[0]["mode"],
        los=sum(n["los"] for n in runs),
        min_h_nm=None if near is None else near["min_h_nm"],
        min_v_ft=None if near is None else near["min_v_ft"],
        extra_path_km=sum(n["extra_path_km"] for n in runs),
        extra_fuel_kg=None if None in fuel else float(sum(f for f in fuel if f is not None)),
        max_tw_error_s=max(errors) if errors else None,
        tw_missed=sum(n["tw_missed"] for n in runs),
        replans=sum(n["replans"] for n in runs),
    )


COLUMNS = ("LoS", "min sep [NM / ft]", "extra path [km]", "extra fuel [kg]",
           "max \\|TW error\\| [s]", "re-plans")  # fmt: skip


def _num(x: float | None, digits: int) -> str:
    if x is None:
        return "-"
    r = round(x, digits)
    return f"{r if r != 0 else 0.0:.{digits}f}"  # no "-0.00"


def cells(n: Numbers) -> list[str]:
    """One mode's cells of a row, in COLUMNS' order."""
    sep = "-" if n["min_h_nm"] is None else f"{_num(n['min_h_nm'], 2)} / {n['min_v_ft']:.0f}"
    tw = _num(n["max_tw_error_s"], 1) + (f" ({n['tw_missed']} missed)" if n["tw_missed"] else "")
    return [str(n["los"]), sep, _num(n["extra_path_km"], 2), _num(n["extra_fuel_kg"], 1), tw,
            str(n["replans"])]  # fmt: skip


def table(runs: Sequence[Numbers], modes: Sequence[str] = MODES) -> str:
    """The Markdown table: a row per scenario (in the order first seen), per mode the
    COLUMNS; a flight missing from ``runs`` leaves its cells empty."""
    by = {(n["scenario"], n["mode"]): n for n in runs}
    rows = list(dict.fromkeys(n["scenario"] for n in runs))
    head = ["scenario"] + [f"{m} {c}" for m in modes for c in COLUMNS]
    lines = ["| " + " | ".join(head) + " |", "|" + "|".join(["---"] + ["--:"] * (len(head) - 1))
             + "|"]  # fmt: skip
    for r in rows:
        body = [r]
        for m in modes:
            n = by.get((r, m))
            body += cells(n) if n is not None else [""] * len(COLUMNS)
        lines.append("| " + " | ".join(body) + " |")
    return "\n".join(lines)


def parse_seeds(text: str) -> list[int]:
    """Seeds as "1-5", "1..5" or "1,3,5" (and mixes: "1-3,7")."""
    out: list[int] = []
    for part in text.split(","):
        a, sep, b = re.sub(r"\.\.", "-", part.strip()).partition("-")
        out += list(range(int(a), int(b) + 1)) if sep else [int(a)]
    if not out:
        raise ValueError(f"no seeds in {text!r}")
    return out


def print_table(seeds: Sequence[int], note: Callable[[str], None] | None = print) -> None:
    """Fly and print the table; ``note`` gets the wall time (None: the table alone)."""
    t0 = time.perf_counter()
    text = table(fly_table(seeds))
    print(text)
    if note is not None:
        note(f"  ({len(ENCOUNTERS) + len(seeds)} rows x {len(MODES)} modes flown in "
             f"{time.perf_counter() - t0:.0f} s, {WORKERS} at a time)")  # fmt: skip


def main(seeds: Sequence[int] | None = None) -> None:
    """`python -m bench`: the costs, then the table on ``seeds`` (None: BENCH_AVOIDANCE_SEEDS,
    "1" by default; "none" leaves the table out)."""
    t0 = time.perf_counter()
    print_costs()
    print(f"  (part 1 in {time.perf_counter() - t0:.0f} s)")
    if seeds is None:
        env = os.environ.get("BENCH_AVOIDANCE_SEEDS", "1")
        seeds = [] if env.strip().lower() == "none" else parse_seeds(env)
    if seeds:
        print(f"avoidance side by side (Markdown), traffic seeds {','.join(map(str, seeds))}")
        print_table(seeds)


def cli(argv: Sequence[str] | None = None) -> None:
    """`python -m bench.bench_avoidance [--table] [--seeds S | --quick]`."""
    ap = argparse.ArgumentParser(prog="python -m bench.bench_avoidance", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)  # fmt: skip
    ap.add_argument("--table", action="store_true", help="print only the Markdown table")
    ap.add_argument("--seeds", help="the traffic's seeds, e.g. 1-5 or 1,3 (default: 1-5 with "
                    "--table, else BENCH_AVOIDANCE_SEEDS)")  # fmt: skip
    ap.add_argument("--quick", action="store_true", help="traffic seed 1 only")
    args = ap.parse_args(argv)
    if args.quick and args.seeds:
        ap.error("--quick is --seeds 1: give one of them")
    seeds = [1] if args.quick else parse_seeds(args.seeds) if args.seeds else None
    single_blas_thread()
    if args.table:
        print_table(list(TABLE_SEEDS) if seeds is None else seeds, note=None)
    else:
        main(seeds)


if __name__ == "__main__":
    cli()
