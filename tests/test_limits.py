"""The limits object (2.4)-(2.10)."""

import numpy as np
import pytest

from agents import linearization as fl
from agents.limits import Limits
from agents.params import preset
from agents.units import M_PER_FT as FT
from tests.conftest import level_state


def test_report_names_every_limit_and_its_ratio():
    p = preset("thesis-sim2")
    st = level_state()
    inp = fl.inverse(st, np.zeros((1, 3)), p).inputs
    rep = {c.name: c for c in Limits(p).report(st, inp)}
    assert set(rep) == {
        "tas_min",
        "tas_max",
        "long_accel",
        "thrust_min",
        "thrust_max",
        "bank",
        "path_angle_min",
        "path_angle_max",
        "vertical_accel",
    }
    assert all(c.satisfied for c in rep.values())
    assert rep["tas_max"].ratio == pytest.approx(230.0 / (910 / 3.6))
    assert rep["tas_min"].ratio == pytest.approx(230.0 / (650 / 3.6))
    assert rep["bank"].worst == pytest.approx(0.0, abs=1e-14)
    assert rep["vertical_accel"].equation == "(2.10)"


def test_violations_are_reported_with_worst_over_bound():
    p = preset("thesis-sim2")
    st = np.repeat(level_state(psi=0.0), 3, axis=0)  # heading along x: u1 is V'
    st[1, 3] = 260.0  # above Vmax = 252.8 m/s
    u = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.8, 0.0, 0.0]])  # 0.8 m/s^2 > aL
    inp = fl.inverse(st, u, p).inputs
    rep = {c.name: c for c in Limits(p).report(st, inp)}
    assert not rep["tas_max"].satisfied
    assert rep["tas_max"].worst == 260.0
    assert rep["tas_max"].ratio == pytest.approx(260.0 / (910 / 3.6))
    assert not rep["long_accel"].satisfied
    assert rep["long_accel"].ratio == pytest.approx(0.8 / (2 * FT), rel=1e-6)


def test_vertical_bound_is_aN_minus_aL_sin_gamma_max():
    p = preset("thesis-sim1")
    assert p.a_z_ms2 == pytest.approx(5 * FT - 2 * FT * np.sin(np.radians(5.0)))
    assert p.a_z_ms2 == pytest.approx(1.4709, abs=1e-4)
    # u3 = aZ exactly is on the bound; 1 % more violates (2.10) (psi = 0, gamma = 0 state)
    st = level_state(psi=0.0)
    for scale, ok in ((1.0, True), (1.01, False)):
        inp = fl.inverse(st, np.array([[0.0, 0.0, scale * p.a_z_ms2]]), p).inputs
        rep = {c.name: c for c in Limits(p).report(st, inp)}
        assert rep["vertical_accel"].satisfied is ok


def test_zero_bound_gives_nan_ratio_and_az_uses_the_steeper_path_angle():
    p = preset("thesis-sim2").replace(thrust_min_n=0.0)
    st = level_state()
    inp = fl.inverse(st, np.zeros((1, 3)), p).inputs
    rep = {c.name: c for c in Limits(p).report(st, inp)}
    assert np.isnan(rep["thrust_min"].ratio) and rep["thrust_min"].satisfied
    steep = preset("thesis-sim2").replace(gamma_min_rad=np.radians(-10.0))
    assert steep.a_z_ms2 == pytest.approx(5 * FT - 2 * FT * np.sin(np.radians(10.0)))
