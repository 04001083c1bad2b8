"""The avoidance benchmark's Markdown table (bench/bench_avoidance.py), from stubbed numbers:
the formatting alone, no flight."""

from __future__ import annotations

from types import SimpleNamespace

from bench.bench_avoidance import (
    COLUMNS,
    MODES,
    Numbers,
    combined,
    numbers_of,
    parse_seeds,
    table,
    with_avoidance,
)


def _n(scenario: str, mode: str, **kw: object) -> Numbers:
    base = Numbers(scenario=scenario, mode=mode, los=0, min_h_nm=5.8684, min_v_ft=532.76,
                   extra_path_km=1.7717, extra_fuel_kg=86.947, max_tw_error_s=0.04,
                   tw_missed=0, replans=1)  # fmt: skip
    base.update(kw)  # type: ignore[typeddict-item]
    return base


def _stub() -> list[Numbers]:
    return [
        _n("head-on", "none", los=1, min_h_nm=0.0259, min_v_ft=0.0, extra_path_km=-0.0006,
           extra_fuel_kg=139.38, max_tw_error_s=0.00025, tw_missed=1, replans=0),
        _n("head-on", "mpc", extra_fuel_kg=None),
        _n("head-on", "mvp", min_h_nm=None, min_v_ft=None, max_tw_error_s=None, tw_missed=2),
        _n("traffic-20 seed 1", "none", los=4),
    ]  # fmt: skip


def test_the_table_has_a_header_a_rule_and_a_row_per_scenario_in_order():
    lines = table(_stub()).splitlines()
    assert len(lines) == 2 + 2
    n_cols = 1 + len(MODES) * len(COLUMNS)
    head = lines[0]
    assert head.startswith("| scenario | none LoS | none min sep [NM / ft] |")
    assert head.endswith("| mvp max \\|TW error\\| [s] | mvp re-plans |")
    assert lines[1] == "|---|" + "|".join(["--:"] * (n_cols - 1)) + "|"
    assert [ln.split(" | ")[0] for ln in lines[2:]] == ["| head-on", "| traffic-20 seed 1"]
    for ln in lines:  # every line has every column (escaped pipes aside)
        assert ln.replace("\\|", "").count("|") == n_cols + 1


def test_one_row_exactly():
    row = table(_stub()).splitlines()[2]
    assert row == (
        "| head-on"
        " | 1 | 0.03 / 0 | 0.00 | 139.4 | 0.0 (1 missed) | 0"
        " | 0 | 5.87 / 533 | 1.77 | - | 0.0 | 1"
        " | 0 | - | 1.77 | 86.9 | - (2 missed) | 1 |"
    )


def test_a_flight_missing_leaves_its_cells_empty():
    row = table(_stub()).splitlines()[3]
    assert row.startswith("| traffic-20 seed 1 | 4 | 5.87 / 533 |")
    assert row.endswith(" |  |  |  |  |  |  |  |  |  |  |  |  |")


def test_combined_rows_sum_and_keep_the_extremes():
    runs = [_n("s1", "mpc", los=2, min_h_nm=3.0, min_v_ft=100.0, tw_missed=1, replans=2),
            _n("s2", "mpc", los=1, min_h_nm=2.0, min_v_ft=900.0, max_tw_error_s=7.5,
               extra_fuel_kg=None)]  # fmt: skip
    c = combined(runs, "all")
    assert (c["scenario"], c["mode"], c["los"], c["replans"], c["tw_missed"]) == (
        "all",
        "mpc",
        3,
        3,
        1,
    )
    assert (c["min_h_nm"], c["min_v_ft"], c["max_tw_error_s"]) == (2.0, 900.0, 7.5)
    assert c["extra_fuel_kg"] is None
    assert abs(c["extra_path_km"] - 2 * 1.7717) < 1e-12


def test_seeds_and_the_avoidance_insertion():
    assert parse_seeds("1-5") == parse_seeds("1..5") == [1, 2, 3, 4, 5]
    assert parse_seeds("1-2,7") == [1, 2, 7]
    text = '[[aircraft]]\nid = "A"\n\n[aircraft.controller]\nTs_s = 2.0\n' * 2
    out = with_avoidance(text, "mvp")
    assert out.count('[aircraft.controller]\navoidance = "mvp"\nTs_s = 2.0\n') == 2


def test_the_numbers_of_an_analysis_document():
    """Separation within the vertical minimum only (the pair 0.1 NM apart 1100 ft above the
    other is separated), TWs not crossed counted as missed, sums over the aircraft."""
    plan = {"extra_path_m": 1500.0, "extra_fuel_kg": 20.0, "replans": 1}
    doc = {
        "v_ft": 1000.0,
        "los_events": [{"pair": ["A", "B"], "min_h_nm": 4.2, "min_v_ft": 300.0}],
        "min_separation": [{"min_h_nm": 0.1, "min_v_ft": 1100.0},
                           {"min_h_nm": 3.9, "min_v_ft": 800.0}],
        "against_plan": {"A": plan, "B": {**plan, "extra_fuel_kg": None, "replans": 0}},
        "tw_compliance": {"A": [{"index": 1, "time_error_s": 0.0},
                                {"index": 2, "time_error_s": -3.5}],
                          "B": [{"index": 1, "time_error_s": 0.0},
                                {"index": 2, "time_error_s": None}]},
    }  # fmt: skip
    sc = SimpleNamespace(aircraft=[SimpleNamespace(id="A", tws=(1, 2)),
                                   SimpleNamespace(id="B", tws=(1, 2, 3))])  # fmt: skip
    n = numbers_of(doc, sc, "x", "mpc")  # type: ignore[arg-type]
    assert n == Numbers(scenario="x", mode="mpc", los=1, min_h_nm=3.9, min_v_ft=800.0,
                        extra_path_km=3.0, extra_fuel_kg=None, max_tw_error_s=3.5,
                        tw_missed=2, replans=1)  # fmt: skip
