"""Monte Carlo validation (Sec. 5.5.4): N runs over independent wind realizations, the agents'
streams re-seeded too, in parallel; the validation bound hp of (5.32) and per-pair
probabilities of loss of separation and of conflict.

Run r flies the scenario with seed ``run_seed(S, r)`` (a SeedSequence of the base seed and r):
its truth wind and every agent stream differ, reproducibly. A run touches no file of ``DIR``:
it returns its summary document (and its MCAP's bytes with --keep-logs) and this process
writes ``DIR/runs/run-XXXX/summary.json`` (atomically: a run whose file exists is done), so a
killed Monte Carlo resumes where it stopped, and workers on other machines need no shared file
system. Any ``concurrent.futures.Executor`` runs them: ProcessPoolExecutor(J) by default, a
Dask cluster with ``scheduler=`` (fleet/run/cluster.py, docs/analysis.md).

Guarantee (5.32): with Np >= ln(beta) / ln(1 - eps_p) runs, hp = max over runs and steps of
||xi|| bounds ||xi|| with probability >= 1 - eps_p, at confidence >= 1 - beta. Per pair,
p_los_upper is the Clopper-Pearson upper bound on P(LoS) at confidence 1 - beta.
"""

from __future__ import annotations

import dataclasses
import json
import os
from collections.abc import Callable
from concurrent.futures import Executor, Future, ProcessPoolExecutor, as_completed, wait
from contextlib import ExitStack
from pathlib import Path

import numpy as np
from scipy.stats import beta as beta_dist

from agents.detection import los_events, state_based
from agents.scenario_count import n_validation
from agents.units import M_PER_FT, M_PER_NM
from fleet.analysis.summary import summary_from_log
from fleet.run.cluster import dask_executor
from fleet.run.threads import single_blas_thread
from fleet.scenario import Scenario, parse_scenario
from fleet.world.plant import InitialStateError


def run_seed(base: int, r: int) -> int:
    """The seed of run r: independent of the other runs' for any base seed."""
    return int(np.random.SeedSequence([int(base), int(r)]).generate_state(1, dtype=np.uint32)[0])


def clopper_pearson_upper(k: int, n: int, beta: float) -> float:
    """One-sided upper bound on p from k successes in n trials, at confidence 1 - beta."""
    if k >= n:
        return 1.0
    return float(beta_dist.ppf(1.0 - beta, k + 1, n - k))


def no_wind(sc: Scenario) -> Scenario:
    """The same scenario flown by controllers that ignore the wind (the Sim 3 controller)."""
    acs = tuple(
        dataclasses.replace(a, controller=dataclasses.replace(a.controller, program="no-wind"))
        for a in sc.aircraft
    )
    return dataclasses.replace(sc, aircraft=acs)


def _pairs(recs: list, ids: list[str], h_m: float, v_m: float, lookahead_s: float) -> dict:
    t = recs[0].t
    pos = np.stack([r.states[:, 0:3] for r in recs], axis=1)
    vel = np.gradient(pos, t, axis=0) if len(t) > 1 else np.zeros_like(pos)
    los = {(ids[e.i], ids[e.j]) for e in los_events(t, pos, h_m, v_m)}
    conf: set[tuple[str, str]] = set()
    for k in range(len(t)):
        for a, b in state_based(pos[k], vel[k], h_m, v_m, lookahead_s).pairs:
            conf.add((ids[int(a)], ids[int(b)]))
    return {"los": sorted(map(list, los)), "conflict": sorted(map(list, conf))}


@dataclasses.dataclass(frozen=True)
class RunOutput:
    """What a run sends back (pickled, from any worker): its summary document, the contents of
    DIR/runs/run-XXXX/summary.json, and with keep_log its MCAP's bytes (run.mcap)."""

    summary: dict
    mcap: bytes | None = None


def one_run(
    scenario_text: str,
    source: str,
    r: int,
    base_seed: int,
    steps: int | None,
    keep_log: bool,
    wind_model: bool,
    h_nm: float,
    v_ft: float,
    lookahead_s: float,
) -> RunOutput:
    """Fly run r (in a worker process, on any machine) and return its summary (its record
    under "montecarlo") and, with keep_log, its MCAP; writes nothing but a temporary file."""
    import tempfile

    from fleet.run.session import recording_for, records, run

    # The worker's numpy is loaded by now (on a Dask worker, before any task): threadpoolctl
    # limits the loaded BLAS, which is why this works here and in any executor's workers.
    single_blas_thread()
    sc = parse_scenario(scenario_text, source)
    seed = run_seed(base_seed, r)
    sc = dataclasses.replace(sc, seed=seed)
    if not wind_model:
        sc = no_wind(sc)
    with tempfile.TemporaryDirectory(prefix="twfleet-mc-") as tmp:
        path = Path(tmp) / "run.mcap" if keep_log else None
        with recording_for(sc, f"mc-{r}", path=path) as rec:
            run(sc, steps=steps, recording=rec)
        mcap = path.read_bytes() if path is not None else None
    doc = summary_from_log(rec.log())
    recs = records(rec)
    norms = [np.linalg.norm(x.xi[1:], axis=1) for x in recs]
    ids = [x.aircraft_id for x in recs]
    doc["montecarlo"] = {
        "run": r,
        "key": run_key(scenario_text, base_seed, steps, wind_model),
        "wind_model": wind_model,
        "max_norm_xi_m": float(max(n.max() for n in norms)),
        "mean_norm_xi_m": float(np.mean(np.concatenate(norms))),
        "mean_xi_m": {i: x.xi[1:].mean(axis=0).tolist() for i, x in zip(ids, recs, strict=True)},
        "pairs": _pairs(recs, ids, h_nm * M_PER_NM, v_ft * M_PER_FT, lookahead_s),
    }
    return RunOutput(doc, mcap)


def _write(path: Path, data: bytes) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_bytes(data)
    os.replace(tmp, path)  # atomic: a reader sees the whole file or none


def write_run(out_dir: Path, r: int, output: RunOutput) -> None:
    """DIR/run-XXXX/: run.mcap (if kept), then summary.json, each atomically: the run is done
    once its summary.json exists."""
    d = out_dir / f"run-{r:04d}"
    d.mkdir(parents=True, exist_ok=True)
    if output.mcap is not None:
        _write(d / "run.mcap", output.mcap)
    _write(d / "summary.json", json.dumps(output.summary).encode())


def run_key(scenario_text: str, base_seed: int, steps: int | None, wind_model: bool) -> str:
    """What a finished run must match to be reused: the scenario, the seed, the steps."""
    import hashlib

    h = hashlib.sha256(scenario_text.encode()).hexdigest()[:16]
    return f"{h}:{base_seed}:{steps}:{'wind' if wind_model else 'no-wind'}"


class ResumeError(ValueError):
    pass


def _done(out_dir: Path, r: int, key: str) -> dict | None:
    p = out_dir / f"run-{r:04d}" / "summary.json"
    if not p.exists():
        return None
    try:
        got = json.loads(p.read_text())["montecarlo"]
    except (ValueError, KeyError):
        return None  # a damaged file: the run is flown again
    if got.get("key") != key:
        raise ResumeError(
            f"{p}: this run was flown with another scenario, seed or step count "
            f"({got.get('key')} != {key}): use another --out"
        )
    return got


def run_montecarlo(
    scenario: Scenario,
    n: int,
    out: Path,
    seed: int | None = None,
    steps: int | None = None,
    jobs: int = 1,
    keep_logs: bool = False,
    compare_no_wind: bool = False,
    epsilon_p: float = 0.05,
    beta: float = 1e-6,
    h_nm: float | None = None,
    v_ft: float | None = None,
    lookahead_s: float | None = None,
    executor: Executor | None = None,
    progress: Callable[[int], None] | None = None,
    scheduler: str | None = None,
    scheduler_timeout_s: float = 10.0,
) -> dict:
    """The Monte Carlo document (DIR/montecarlo.json). Runs already in ``out`` are reused.

    The runs go to ``executor``, else to the Dask scheduler at ``scheduler`` (SchedulerError
    if it does not answer within ``scheduler_timeout_s``), else to ProcessPoolExecutor(jobs);
    every per-run file is written here, whichever ran it. The minima and look-ahead of the
    pair probabilities not given are the scenario's [separation]."""
    if n < 1:
        raise ValueError(f"-n must be >= 1, got {n}")
    if scheduler is not None and (jobs > 1 or executor is not None):
        raise ValueError("a scheduler runs the runs: give neither jobs > 1 nor an executor")
    base = scenario.seed if seed is None else int(seed)
    out.mkdir(parents=True, exist_ok=True)
    sets = [("runs", True)] + ([("runs-no-wind", False)] if compare_no_wind else [])
    results: dict[str, dict[int, dict]] = {name: {} for name, _ in sets}
    todo = []
    for name, wm in sets:
        for r in range(n):
            got = _done(out / name, r, run_key(scenario.text, base, steps, wm))
            if got is not None:
                results[name][r] = got
                if progress:
                    progress(1)
            else:
                todo.append((name, wm, r))
    sep = scenario.separation.override(h_nm, v_ft, lookahead_s)
    h_nm, v_ft, lookahead_s = sep.h_nm, sep.v_ft, sep.lookahead_s
    minima = (h_nm, v_ft, lookahead_s)
    with ExitStack() as stack:
        ex = executor
        if ex is None and todo:
            ex = stack.enter_context(
                dask_executor(scheduler, scheduler_timeout_s)
                if scheduler
                else ProcessPoolExecutor(max_workers=jobs, initializer=single_blas_thread)
            )
        futs = {
            ex.submit(
                one_run, scenario.text, scenario.source, r, base, steps, keep_logs, wm, *minima
            ): (name, r)
            for name, wm, r in todo
        }
        collected: set[Future] = set()
        try:
            for f in as_completed(futs):
                collected.add(f)
                name, r = futs[f]
                results[name][r] = _collect(f, out / name, r, base)
                if progress:
                    progress(1)
        except BaseException:
            _keep_finished([f for f in futs if f not in collected], futs, out)
            raise
    np_req = n_validation(epsilon_p, beta)
    ids = [a.id for a in scenario.aircraft]
    doc = _document(results["runs"], n, np_req, epsilon_p, beta, ids)
    doc["seed"] = base
    doc["steps"] = steps
    doc["guarantee"] = n >= np_req
    doc["h_nm"], doc["v_ft"], doc["lookahead_s"] = h_nm, v_ft, lookahead_s
    if compare_no_wind:
        nw = _document(results["runs-no-wind"], n, np_req, epsilon_p, beta, ids)
        doc["no_wind"] = {k: nw[k] for k in ("hp_m", "max_norm_xi_m", "mean_norm_xi_m", "pairs")}
    tmp = out / "montecarlo.json.tmp"
    tmp.write_text(json.dumps(doc, indent=1))
    os.replace(tmp, out / "montecarlo.json")
    return doc


def _collect(f: Future, out_dir: Path, r: int, base: int) -> dict:
    """Write the per-run files of a finished run; its Monte Carlo record."""
    try:
        output = f.result()
    except InitialStateError as exc:  # its own wind: name the run (finished ones stay)
        raise InitialStateError(f"run {r} (seed {run_seed(base, r)}): {exc}") from exc
    write_run(out_dir, r, output)
    return output.summary["montecarlo"]


def _keep_finished(rest: list[Future], futs: dict[Future, tuple[str, int]], out: Path) -> None:
    """After an error (or an interrupt): cancel the runs not started, wait for those running
    and write every one that finished, so that a resumed Monte Carlo does not fly them again."""
    running = [f for f in rest if not f.cancel()]
    wait(running)
    for f in running:
        if not f.cancelled() and f.exception() is None:
            name, r = futs[f]
            write_run(out / name, r, f.result())


def _document(
    res: dict[int, dict], n: int, np_req: int, eps: float, beta: float, ids: list[str]
) -> dict:
    runs = [res[r] for r in range(n)]
    counts_los: dict[tuple[str, str], int] = {}
    counts_conf: dict[tuple[str, str], int] = {}
    for m in runs:
        for p in m["pairs"]["los"]:
            counts_los[tuple(p)] = counts_los.get(tuple(p), 0) + 1
        for p in m["pairs"]["conflict"]:
            counts_conf[tuple(p)] = counts_conf.get(tuple(p), 0) + 1
    pairs = [(a, b) for i, a in enumerate(ids) for b in ids[i + 1 :]]  # every pair, in order
    return {
        "runs": n,
        "np_required": np_req,
        "epsilon_p": eps,
        "beta": beta,
        "hp_m": float(max(m["max_norm_xi_m"] for m in runs)),
        "max_norm_xi_m": [m["max_norm_xi_m"] for m in runs],
        "mean_norm_xi_m": [m["mean_norm_xi_m"] for m in runs],
        "pairs": [
            {
                "pair": list(p),
                "p_los": counts_los.get(p, 0) / n,
                "p_los_upper": clopper_pearson_upper(counts_los.get(p, 0), n, beta),
                "p_conflict": counts_conf.get(p, 0) / n,
            }
            for p in pairs
        ],
        "mean_xi_m": [m["mean_xi_m"] for m in runs],
    }


__all__ = [
    "ResumeError",
    "RunOutput",
    "clopper_pearson_upper",
    "no_wind",
    "one_run",
    "run_montecarlo",
    "run_seed",
    "write_run",
]
