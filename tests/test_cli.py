"""The `fleet` command line: help, `fleet wind`, `fleet scenario check`, exit statuses."""

import json
import subprocess
import sys
from pathlib import Path

import pytest
from click.testing import CliRunner

from fleet.cli import main

MALFORMED = sorted((Path(__file__).parent / "malformed").glob("*.toml"))


def expected_key(path: Path) -> str:
    first = path.read_text().splitlines()[0]
    assert first.startswith("# expect: ")
    return first.removeprefix("# expect: ").strip()


def run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "fleet", *args], capture_output=True, text=True, timeout=300
    )


def test_help_lists_subcommands():
    r = run("--help")
    assert r.returncode == 0
    for cmd in ("wind", "scenario"):
        assert cmd in r.stdout


def test_malformed_corpus_is_large_enough():
    assert len(MALFORMED) >= 15


@pytest.mark.parametrize("path", MALFORMED, ids=lambda p: p.stem)
def test_malformed_scenario_exits_2_with_one_line_naming_file_and_key(path):
    r = CliRunner().invoke(main, ["scenario", "check", str(path)])
    assert r.exit_code == 2, r.output
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, lines
    assert str(path) in lines[0]
    assert expected_key(path) in lines[0]


def test_malformed_scenario_real_process_exit_status(tmp_path):
    path = next(p for p in MALFORMED if p.stem == "nan")
    for args in (["scenario", "check", str(path)], ["wind", str(path), "--plot", "x.png"]):
        r = run(*args)
        assert r.returncode == 2
        assert r.stderr.count("\n") == 1 and str(path) in r.stderr


def test_missing_file_and_bad_option_exit_2(tmp_path):
    r = run("wind", str(tmp_path / "nope.toml"))
    assert r.returncode == 2 and "nope.toml" in r.stderr
    r = run("wind", "thesis-sim2", "--t-s", "zero")
    assert r.returncode == 2


def test_every_shipped_scenario_checks():
    r = CliRunner().invoke(main, ["scenario", "list"])
    names = r.output.split()
    assert {"thesis-sim1", "thesis-sim2", "thesis-sim3", "table41a", "table41c-shortest"} <= set(
        names
    )
    r = CliRunner().invoke(main, ["scenario", "check", *names])
    assert r.exit_code == 0, r.output
    assert r.output.count(": ok") == len(names)


def test_wind_command_plots_and_prints_statistics(tmp_path):
    out = tmp_path / "wind.png"
    r = run(
        "wind",
        "scenarios/thesis-sim2.toml",
        "--plot",
        str(out),
        "--t-s",
        "0,600,1200",
        "--z-km",
        "6",
    )
    assert r.returncode == 0, r.stderr
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and out.stat().st_size > 20_000
    assert "k(z)" in r.stdout and "1200" in r.stdout
    r = CliRunner().invoke(main, ["wind", "thesis-sim2", "--t-s", "0,300", "--json"])
    assert r.exit_code == 0, r.output
    data = json.loads(r.stdout)
    assert data["grid"]["nz"] == 37 and data["grid"]["spacing_km"] == 13.0
    assert [t["t_s"] for t in data["times"]] == [0.0, 300.0]
    # at 6 km the thesis' k(z) = 7 km/h, kz = 3.5 km/h
    assert data["times"][0]["expected_k_kmh"] == pytest.approx(7.0)
    assert data["times"][0]["expected_kz_kmh"] == pytest.approx(3.5)
    # the sampled stochastic part has about that spread (a few hundred correlated points)
    assert 3.0 < data["times"][0]["stoch_wx_std_kmh"] < 11.0


def test_plan_command_writes_json_and_png(tmp_path):
    js, png = tmp_path / "plan.json", tmp_path / "plan.png"
    r = run("plan", "scenarios/table41b.toml", "--json", str(js), "--plot", str(png))
    assert r.returncode == 0, r.stderr
    assert "cccpcpcc" in r.stdout
    doc = json.loads(js.read_text())
    (ac,) = doc["aircraft"]
    assert ac["id"] == "AC1" and len(ac["legs"]) == 8
    assert ac["legs"][3] == {**ac["legs"][3], "from_tw": 4, "to_tw": 5, "speed_profile": "pwa"}
    assert len(ac["samples"]["t_s"]) == 1821
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 50_000


def test_plan_command_aircraft_filter_and_errors(tmp_path):
    r = CliRunner().invoke(main, ["plan", "table41a", "--aircraft", "AC1"])
    assert r.exit_code == 0 and r.output.startswith("AC1: 9 TWs")
    r = CliRunner().invoke(main, ["plan", "table41a", "--aircraft", "NOPE"])
    assert r.exit_code == 2 and "NOPE" in r.output
    bad = tmp_path / "impossible.toml"
    text = Path("scenarios/table41a.toml").read_text()
    bad.write_text(text.replace("t_s = 180", "t_s = 60"))  # TW 1 -> 2: 40 km in 60 s
    r = CliRunner().invoke(main, ["plan", str(bad)])
    assert r.exit_code == 2
    assert "TW 1 -> TW 2" in r.stderr and str(bad) in r.stderr and "km/h" in r.stderr


def test_run_command_writes_the_summary(tmp_path):
    r = run("run", "thesis-sim2", "--out", str(tmp_path), "--steps", "8", "--seed", "11")
    assert r.returncode == 0, r.stderr
    doc = json.loads((tmp_path / "summary.json").read_text())
    assert doc["scenario"] == "thesis-sim2" and doc["seed"] == 11
    (a,) = doc["aircraft"]
    assert a["id"] == "AC1" and a["steps"] == 8 and a["n_scenarios"] == 59
    assert set(a["limit_ratio_max"]) == {
        "tas_max",
        "tas_min",
        "long_acc",
        "bank",
        "path_angle",
        "vert_acc",
        "thrust_max",
        "thrust_min",
    }
    assert len(a["sum_abs_xi_m"]) == 3 and set(a["solve_ms"]) == {"median", "p95", "max"}
    assert a["tw"][0] == {
        "index": 1,
        "time_error_s": 0.0,
        "lateral_miss_m": 0.0,
        "vertical_miss_m": 0.0,
    }


def test_output_files_get_their_directories_or_a_usage_error(tmp_path: Path) -> None:
    """`make demo` writes runs/traffic-10.toml on a fresh clone, where runs/ does not exist:
    every output file's directory is created; one that cannot be (a file is in the way) is
    exit 2 naming the option, not a traceback."""
    out = tmp_path / "new" / "dir"
    r = CliRunner().invoke(
        main, ["scenario", "new", "--aircraft", "2", "--seed", "1", "--out", str(out / "s.toml")]
    )
    assert r.exit_code == 0, r.output
    assert (out / "s.toml").is_file()
    r = CliRunner().invoke(
        main,
        [
            "plan",
            str(out / "s.toml"),
            "--json",
            str(out / "p" / "p.json"),
            "--plot",
            str(out / "q" / "p.png"),
        ],
    )
    assert r.exit_code == 0, r.output
    assert (out / "p" / "p.json").is_file() and (out / "q" / "p.png").is_file()
    (tmp_path / "afile").write_text("")
    r = CliRunner().invoke(
        main, ["plan", str(out / "s.toml"), "--json", str(tmp_path / "afile" / "x.json")]
    )
    assert r.exit_code == 2 and "--json" in r.output and "cannot create the directory" in r.output
    assert "Traceback" not in r.output


# -- the newcomer slips (issue: run session) ---------------------------------------------------


def _one_error_line(r: subprocess.CompletedProcess, *needles: str) -> str:
    """Exit 2, no traceback, and a stderr line holding every needle."""
    assert r.returncode == 2, (r.returncode, r.stderr)
    assert "Traceback" not in r.stderr
    lines = [ln for ln in r.stderr.splitlines() if all(n in ln for n in needles)]
    assert lines, r.stderr
    return lines[0]


@pytest.mark.parametrize(
    ("command", "option"),
    [
        (["run", "thesis-sim2", "--steps", "1", "-q"], "--out"),
        (["montecarlo", "thesis-sim2", "-n", "1", "--steps", "1", "-q"], "--out"),
        (["plot", "any.mcap"], "--out"),
        (["analyze", "any.mcap"], "--plot"),
    ],
)
def test_an_output_directory_that_cannot_be_made_is_exit_2_naming_the_option(
    command: list[str], option: str
) -> None:
    r = run(*command, option, "/proc/x")
    _one_error_line(r, option, "/proc/x", "cannot create the directory")


@pytest.mark.parametrize(
    ("path", "reason"), [("/dev/null", "not a regular file"), (".", "a directory")]
)
def test_a_scenario_that_is_not_a_file_says_what_it_is(
    path: str, reason: str, tmp_path: Path
) -> None:
    """`fleet run /dev/null` said "no such file": it is there, just not a scenario file."""
    r = run("run", path, "--out", str(tmp_path), "--steps", "1")
    line = _one_error_line(r, path, reason)
    assert "no such file" not in line


def test_a_bad_run_id_is_exit_2_naming_the_option(tmp_path: Path) -> None:
    r = run("run", "thesis-sim2", "--out", str(tmp_path), "--run-id", "a b", "--steps", "1")
    _one_error_line(r, "--run-id", "'a b'")
    assert not (tmp_path / "run.mcap").exists()


def test_traffic_the_box_cannot_hold_is_refused_at_once_with_the_reason(tmp_path: Path) -> None:
    """100000 aircraft in a 300 km box on 12 levels (1100 ft apart): more than fit 5.5 NM
    apart (5 NM and the generator's margin; hexagonal packing: 2 / (sqrt(3) s^2) per level =
    1001 per level, 12012 in all)."""
    from fleet.scenario.traffic import TrafficSpec, capacity

    assert capacity(TrafficSpec(1, 1)) == 12012
    assert capacity(TrafficSpec(1, 1, alt_km=(6.0, 6.0))) == 1001  # one level
    assert capacity(TrafficSpec(1, 1, box_km=600.0)) == int(4 * 1001.62) * 12  # 4 x the area
    r = run("scenario", "new", "--aircraft", "100000", "--seed", "1", "--out", str(tmp_path / "x"))
    _one_error_line(r, "--aircraft 100000", "holds at most 12012 aircraft 5.5 NM apart")
    assert not (tmp_path / "x").exists()


def test_the_generator_reports_progress_for_every_aircraft() -> None:
    from fleet.scenario.traffic import TrafficSpec, generate

    ticks: list[int] = []
    generate(TrafficSpec(7, 3, crossings=1, merges=1), progress=ticks.append)
    assert sum(ticks) == 7 and ticks == [2, 2, 1, 1, 1]


def test_make_demo_prints_a_row_per_aircraft_the_analysis_and_the_paths(tmp_path: Path) -> None:
    """The Makefile's demo recipe, as written, on a copy of the repo's runs/ in tmp_path."""
    import re

    root = Path(__file__).parents[1]
    text = (root / "Makefile").read_text()
    recipe = text[text.index("\ndemo:") + 1 :].split("\n\n")[0].splitlines()[1:]
    fleet_bin = Path(sys.executable).with_name("fleet")
    out = []
    for line in recipe:
        cmd = line.strip().lstrip("@")
        cmd = cmd.replace("$(VENV)/bin/fleet", str(fleet_bin))
        cmd = cmd.replace("$(VENV)", str(Path(sys.executable).parents[1]))
        cmd = cmd.replace("$(DEMO)", str(tmp_path / "traffic-10"))
        assert "$(" not in cmd, cmd
        if cmd.startswith(str(fleet_bin) + " run "):
            cmd += " --steps 240 -q"  # to 480 s: past the head-on loss (362-471 s)
        r = subprocess.run(cmd, shell=True, capture_output=True, text=True, timeout=300)
        assert r.returncode == 0, (cmd, r.stderr)
        out.append(r.stdout)
    stdout = "".join(out)
    rows = [ln for ln in stdout.splitlines() if re.match(r"AC\d+ +240 ", ln)]
    assert [r.split()[0] for r in rows] == [f"AC{i}" for i in range(1, 11)]
    assert len(stdout.splitlines()) < 60, stdout
    assert re.search(r"losses of separation: [1-9]", stdout)  # its head-on pair
    for name in ("run.mcap", "run.rrd", "summary.json", "analysis.json", "png/"):
        assert f"traffic-10/{name}" in stdout
        assert (tmp_path / "traffic-10" / name.rstrip("/")).exists()
    assert len(list((tmp_path / "traffic-10" / "png").glob("*.png"))) >= 7
