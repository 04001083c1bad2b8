"""The MPC in situations its models do not foresee (issue 4): every limit must still hold."""

import dataclasses

import numpy as np
import pytest

from fleet.analysis.summary import summary
from fleet.run.session import run_single
from fleet.scenario import load_scenario, resolve_scenario_path
from fleet.world.wind.build import build_truth_wind
from fleet.world.wind.truth import TruthWind

LIMIT = 1 + 1e-9


class GustWind(TruthWind):
    """The scenario's truth wind plus a 25 m/s (90 km/h) crosswind gust for 60 s, with 10 s
    ramps: outside every model the agent has."""

    def __init__(self, base: TruthWind, t0: float, direction: np.ndarray) -> None:
        self.__dict__.update(base.__dict__)
        self._base, self._t0, self._dir = base, t0, direction / np.linalg.norm(direction)

    def sample(self, pos, t):  # noqa: ANN001, ANN201
        ramp = np.clip(min(t - self._t0, self._t0 + 70 - t) / 10.0, 0.0, 1.0)
        return self._base.sample(pos, t) + 25.0 * ramp * self._dir


def sim2():
    return load_scenario(resolve_scenario_path("thesis-sim2"))


def check(sc, rec):
    s = summary(sc, rec)["aircraft"][0]
    assert max(s["limit_ratio_max"].values()) <= LIMIT, s["limit_ratio_max"]
    assert np.all(np.isfinite(rec.states))
    return s


@pytest.mark.slow
def test_gust_outside_the_model():
    sc = sim2()
    base = np.linalg.norm(run_single(sc, steps=160).xi, axis=1)
    wind = GustWind(build_truth_wind(sc), t0=100.0, direction=np.array([1.0, -1.0, 0.0]))
    rec = run_single(sc, steps=160, truth_wind=wind)  # gust over steps 50-85
    s = check(sc, rec)
    err = np.linalg.norm(rec.xi, axis=1)
    assert err[80:110].max() > base[80:110].max() + 100.0  # the gust did push it off
    assert err[130:].max() < 50.0  # and it is back on the reference afterwards
    assert s["fallbacks"] <= 3


@pytest.mark.slow
def test_start_two_km_off_the_reference():
    sc = sim2()
    ac = sc.aircraft[0]
    pos = np.array(ac.initial.position_m) + np.array([1414.0, -1414.0, 0.0])
    ini = dataclasses.replace(ac.initial, position_m=tuple(pos))
    sc = dataclasses.replace(sc, aircraft=(dataclasses.replace(ac, initial=ini),))
    rec = run_single(sc, steps=160)
    check(sc, rec)
    err = np.linalg.norm(rec.xi, axis=1)
    assert err[0] == pytest.approx(2000.0, rel=1e-3)
    assert err[-20:].max() < 50.0  # converges back onto the reference


@pytest.mark.slow
def test_tw_sequence_needing_vmax():
    """TW 2 moved so that leg 1-2 needs a PWA profile up to the speed cap."""
    sc = sim2()
    ac = sc.aircraft[0]
    tws = list(ac.tws)
    tws[1] = dataclasses.replace(tws[1], t_s=148.0)  # 36 km in 148 s: ~880 km/h on average
    sc = dataclasses.replace(sc, aircraft=(dataclasses.replace(ac, tws=tuple(tws)),))
    rec = run_single(sc, steps=80)
    s = check(sc, rec)
    v = rec.states[:, 3]
    assert v.max() > 0.97 * ac.params.v_max_ms  # it does fly close to Vmax
    assert s["limit_ratio_max"]["tas_max"] <= LIMIT
