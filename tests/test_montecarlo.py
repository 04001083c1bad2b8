"""Monte Carlo validation: Np and the Clopper-Pearson bound, seeds, resuming, the CLI contract,
the runs on a Dask cluster, correlated errors through the shared wind (slow) and the thesis'
validation setting (slow)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from agents.scenario_count import n_validation
from comms.zenoh_bus import free_tcp_port
from fleet.analysis.montecarlo import clopper_pearson_upper, run_montecarlo, run_seed
from fleet.scenario import load_scenario, parse_scenario, resolve_scenario_path


def test_np_and_the_clopper_pearson_bound() -> None:
    assert n_validation(0.05, 1e-6) == 270  # ceil(ln 1e-6 / ln 0.95)
    # no LoS in n runs: the bound solves (1 - p)^n = beta
    assert clopper_pearson_upper(0, 270, 1e-6) == pytest.approx(1 - 1e-6 ** (1 / 270), rel=1e-9)
    assert clopper_pearson_upper(0, 270, 1e-6) <= 0.05  # Np runs certify eps_p
    assert clopper_pearson_upper(270, 270, 1e-6) == 1.0
    ups = [clopper_pearson_upper(k, 100, 1e-3) for k in range(0, 101, 10)]
    assert all(a < b for a, b in zip(ups, ups[1:], strict=False))
    assert clopper_pearson_upper(30, 100, 1e-3) > 0.3


def test_run_seeds_are_reproducible_and_distinct() -> None:
    seeds = [run_seed(7, r) for r in range(2000)]
    assert len(set(seeds)) == 2000 and seeds == [run_seed(7, r) for r in range(2000)]
    assert run_seed(8, 0) != run_seed(7, 0)


def test_a_stopped_monte_carlo_resumes_from_its_finished_runs(tmp_path: Path) -> None:
    sc = load_scenario(resolve_scenario_path("thesis-sim2"))
    first = run_montecarlo(sc, 2, tmp_path / "mc", steps=4, jobs=1)
    f0 = tmp_path / "mc" / "runs" / "run-0000" / "summary.json"
    m0 = f0.stat().st_mtime_ns
    (tmp_path / "mc" / "runs" / "run-0001" / "summary.json").write_text("{damaged")
    again = run_montecarlo(sc, 3, tmp_path / "mc", steps=4, jobs=1)  # as after a kill
    assert f0.stat().st_mtime_ns == m0  # run 0 was not flown again
    fresh = run_montecarlo(sc, 3, tmp_path / "fresh", steps=4, jobs=2)
    assert again["max_norm_xi_m"] == fresh["max_norm_xi_m"]  # same seeds, same runs
    assert again["max_norm_xi_m"][:1] == first["max_norm_xi_m"][:1]
    assert len(set(fresh["max_norm_xi_m"])) == 3  # independent winds: different runs


def test_the_pair_probabilities_take_the_minima_of_the_scenario(tmp_path: Path) -> None:
    text = resolve_scenario_path("thesis-sim2").read_text()
    sc = parse_scenario(text + "\n[separation]\nh_nm = 3\nv_ft = 2000\nlookahead_s = 120\n")
    doc = run_montecarlo(sc, 1, tmp_path / "a", steps=2, jobs=1)
    assert (doc["h_nm"], doc["v_ft"], doc["lookahead_s"]) == (3.0, 2000.0, 120.0)
    doc = run_montecarlo(sc, 1, tmp_path / "b", steps=2, jobs=1, h_nm=4.0)  # given: it wins
    assert (doc["h_nm"], doc["v_ft"], doc["lookahead_s"]) == (4.0, 2000.0, 120.0)


def test_montecarlo_cli_writes_the_contract_and_says_when_no_guarantee(tmp_path: Path):
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "fleet",
            "montecarlo",
            "thesis-sim2",
            "-n",
            "2",
            "--jobs",
            "2",
            "--steps",
            "4",
            "--out",
            str(tmp_path),
            "--compare-no-wind",
            "--keep-logs",
        ],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert r.returncode == 0, r.stderr
    assert "the guarantee does NOT hold: 2 runs < Np = 270" in r.stdout
    doc = json.loads((tmp_path / "montecarlo.json").read_text())
    assert {
        "runs",
        "np_required",
        "epsilon_p",
        "beta",
        "hp_m",
        "max_norm_xi_m",
        "mean_norm_xi_m",
        "pairs",
    } <= set(doc)
    assert doc["runs"] == 2 and doc["np_required"] == 270 and doc["beta"] == 1e-6
    assert doc["hp_m"] == max(doc["max_norm_xi_m"]) and len(doc["mean_norm_xi_m"]) == 2
    assert doc["pairs"] == []  # one aircraft: no pair
    assert "no_wind" in doc and (tmp_path / "max_norm_xi_m.png").exists()
    assert (tmp_path / "runs" / "run-0001" / "run.mcap").exists()  # --keep-logs


def _fleet_montecarlo(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "fleet", "montecarlo", *args, "-q"],
        capture_output=True,
        text=True,
        timeout=300,
    )


def _without_solve_times(summary: dict) -> dict:
    """A run's summary.json but its solve times (wall clock, the one field that differs)."""
    for a in summary["aircraft"]:
        del a["solve_ms"]
    return summary


def _blas_threads(dask_worker: object) -> tuple[int, list[int]]:
    """On a Dask worker: the tasks it ran, the thread counts of the BLAS it has loaded."""
    from threadpoolctl import threadpool_info

    ran = dask_worker.state.executed_count  # type: ignore[attr-defined]
    return ran, [i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"]


def test_the_runs_on_a_dask_cluster_write_what_the_local_pool_writes(tmp_path: Path) -> None:
    """A real LocalCluster (2 worker processes, 1 thread each), reached at its tcp address as
    a remote one is: DIR/montecarlo.json (it holds no timing field) is identical to the local
    pool's, the per-run summary.json files too but for their solve times, and --keep-logs
    brings every MCAP back to DIR. The workers that ran runs have one BLAS thread: the nanny's
    OPENBLAS_NUM_THREADS=1 is turned off here, so it is the run's own limit that does it."""
    import dask
    from dask.distributed import Client, LocalCluster

    args = ["thesis-sim2", "-n", "4", "--steps", "4", "--keep-logs"]
    with (
        dask.config.set({"distributed.nanny.pre-spawn-environ": {}}),
        LocalCluster(
            n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0"
        ) as cluster,
        Client(cluster, set_as_default=False) as client,
    ):
        r = _fleet_montecarlo(
            *args, "--scheduler", cluster.scheduler_address, "--out", str(tmp_path / "dask")
        )
        assert r.returncode == 0, r.stderr
        workers = client.run(_blas_threads)
    ran = [blas for n, blas in workers.values() if n > 0]
    assert sum(n for n, _ in workers.values()) == 4 and ran, workers
    assert all(blas and set(blas) == {1} for blas in ran), workers
    r = _fleet_montecarlo(*args, "--out", str(tmp_path / "local"))
    assert r.returncode == 0, r.stderr
    got, want = (
        json.loads((tmp_path / d / "montecarlo.json").read_text()) for d in ("dask", "local")
    )
    assert got == want and got["runs"] == 4
    for i in range(4):
        d, loc = (tmp_path / w / "runs" / f"run-{i:04d}" for w in ("dask", "local"))
        assert _without_solve_times(json.loads((d / "summary.json").read_text())) == (
            _without_solve_times(json.loads((loc / "summary.json").read_text()))
        )
        assert (d / "run.mcap").stat().st_size > 0 and not list(d.glob("*.tmp"))


def test_an_unreachable_scheduler_exits_2_naming_the_option(tmp_path: Path) -> None:
    nobody = f"tcp://127.0.0.1:{free_tcp_port()}"
    out = str(tmp_path / "mc")
    r = _fleet_montecarlo(
        "thesis-sim2", "-n", "2", "--steps", "2", "--out", out,
        "--scheduler", nobody, "--scheduler-timeout", "1",
    )  # fmt: skip
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"error: --scheduler {nobody}: "), r.stderr
    assert "cannot reach the scheduler" in lines[0] and "Traceback" not in r.stderr
    assert not (tmp_path / "mc" / "montecarlo.json").exists()
    r = _fleet_montecarlo(
        "thesis-sim2", "-n", "2", "--out", out, "--scheduler", nobody, "--jobs", "2"
    )
    assert r.returncode == 2 and "--scheduler and --jobs > 1" in r.stderr, r.stderr


PAIR = """
[[aircraft]]
id = "%s"
model = "complex"
params = "thesis-sim2"
speed_kmh = 800
initial = { x_km = -60, y_km = %g, z_km = 7, vx_kmh = 800, vy_kmh = 0, vz_kmh = 0 }
tws = [
    { x_km = -60, y_km = %g, z_km = 7, t_s = 0 },
    { x_km = -15, y_km = %g, z_km = 7, t_s = 202.5 },
    { x_km = 30, y_km = %g, z_km = 7, t_s = 405 },
]
[aircraft.controller]
Ts_s = 2
horizon = 20
"""


def _pair(dy_km: float):  # noqa: ANN202
    body = "".join(PAIR % (i, y, y, y, y) for i, y in (("A", 0.0), ("B", dy_km)))
    head = (
        '[scenario]\nname = "pair"\nseed = 3\nduration_s = 400\n[wind]\n'
        'preset = "stochastic-only"\n[world]\nhold = "linearized"\n'
    )
    return parse_scenario(head + body, "pair.toml")


@pytest.mark.slow
def test_the_shared_wind_correlates_the_errors_of_nearby_aircraft(tmp_path: Path) -> None:
    """Two aircraft in parallel, 3 km apart, feel nearly the same random wind (its horizontal
    correlation is exp(-sigma2 d) = 0.95 at 3 km): their along-track errors move together
    across runs. 150 km apart (exp(-2.4) = 0.09) they do not. 30 runs: the sampling standard
    deviation of a correlation estimate is ~0.18."""
    corr = {}
    for dy in (3.0, 150.0):
        doc = run_montecarlo(_pair(dy), 30, tmp_path / f"d{dy:g}", steps=100, jobs=2)
        a = np.array([m["A"][0] for m in doc["mean_xi_m"]])
        b = np.array([m["B"][0] for m in doc["mean_xi_m"]])
        corr[dy] = float(np.corrcoef(a, b)[0, 1])
        pair = doc["pairs"][0]
        assert pair["pair"] == ["A", "B"]
        assert pair["p_los"] == (1.0 if dy == 3.0 else 0.0)  # 3 km < 5 NM: always in LoS
    assert corr[3.0] > 0.7, corr
    assert abs(corr[150.0]) < 0.5, corr


@pytest.mark.slow
def test_thesis_validation_setting_with_and_without_the_wind_model(tmp_path: Path):
    """Sec. 5.5.4: Sim 2, eps_p = 0.05, beta = 1e-6: Np = 270 runs (of 20 steps here; the bench
    flies 500). hp is computed and certified, and the wind model's hp is below the no-wind
    controller's, as are its mean errors in the bulk of the runs. Measured: hp 30.5 m with the
    wind model, 290.5 m without; median of the runs' mean |xi| 2.7 m vs 75.8 m, the with-wind
    mean below in every run (60 runs of 60 steps: hp 45 m vs 266 m)."""
    sc = load_scenario(resolve_scenario_path("thesis-sim2"))
    doc = run_montecarlo(sc, 270, tmp_path, steps=20, jobs=2, compare_no_wind=True)
    assert doc["guarantee"] and doc["np_required"] == 270 and doc["runs"] == 270
    assert doc["hp_m"] == max(doc["max_norm_xi_m"]) and len(set(doc["max_norm_xi_m"])) > 250
    wind = np.array(doc["mean_norm_xi_m"])
    none = np.array(doc["no_wind"]["mean_norm_xi_m"])
    assert np.median(wind) < np.median(none)
    assert doc["hp_m"] < doc["no_wind"]["hp_m"]
    print(
        f"hp = {doc['hp_m']:.1f} m, without the wind model {doc['no_wind']['hp_m']:.1f} m; "
        f"median mean |xi| {np.median(wind):.1f} m vs {np.median(none):.1f} m; with-wind mean "
        f"below no-wind in {np.mean(wind < none):.0%} of the runs"
    )


def test_a_start_no_run_can_fly_exits_2_naming_the_file_run_and_field(tmp_path: Path) -> None:
    """A ground velocity of 1100 km/h needs a TAS above Vmax = 910 km/h in any wind of the
    scenario: the worker's error reaches the CLI as one line, exit 2, no traceback."""
    from click.testing import CliRunner

    from fleet.cli import main

    text = resolve_scenario_path("thesis-sim2").read_text()
    bad = tmp_path / "too-fast.toml"
    bad.write_text(text.replace("vx_kmh = 600, vy_kmh = 600,", "vx_kmh = 777.8, vy_kmh = 777.8,"))
    r = CliRunner().invoke(
        main, ["montecarlo", str(bad), "-n", "2", "--steps", "2", "--out", str(tmp_path / "mc")]
    )
    assert r.exit_code == 2, r.output
    assert str(bad) in r.stderr and "run " in r.stderr
    assert "aircraft[0].initial.velocity_frame" in r.stderr and "Traceback" not in r.output
