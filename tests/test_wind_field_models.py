"""Random-field reconstruction (5.10)-(5.11) and the AR(1) approximation (5.12)."""

import dataclasses

import numpy as np
import pytest

from agents.wind_field_models import (
    FieldModel,
    FieldReconstruction,
    ar1_parameters,
    ar1_scenarios,
)
from fleet.analysis.summary import summary
from fleet.run.session import run_single
from fleet.scenario import load_scenario, resolve_scenario_path

M = FieldModel()


def test_ar1_parameters_5_12_by_hand():
    p0 = np.array([0.0, 0.0, 6000.0])
    a, lam2 = ar1_parameters(M, p0, p0, 2.0)  # no displacement: only the time decay
    assert a[0] == pytest.approx(np.exp(-6e-4 * 2.0))
    k = (6 / 3 + 5) / 3.6
    assert lam2[0] == pytest.approx(k**2 * (1 - a[0] ** 2))
    assert lam2[2] == pytest.approx((0.5 * k) ** 2 * (1 - a[2] ** 2))
    p1 = np.array([400.0, 300.0, 6100.0])  # 500 m horizontally, 100 m up
    a, _ = ar1_parameters(M, p0, p1, 2.0)
    k1 = (6.1 / 3 + 5) / 3.6
    assert a[0] == pytest.approx(k1 / k * np.exp(-6e-4 * 2 - 1.6e-5 * 500 - 1.5e-4 * 100))
    assert a[2] == pytest.approx(k1 / k * np.exp(-6e-4 * 2 - 1.5e-4 * 500 - 1.6e-5 * 100))


def test_ar1_scenarios_are_stationary_with_variance_k_squared():
    p0 = np.array([0.0, 0.0, 6000.0])
    sc = ar1_scenarios(
        M, np.zeros(3), p0, p0 + [470.0, 0, 0], 2.0, 20000, 400, np.random.default_rng(0)
    )
    k = (6 / 3 + 5) / 3.6
    # after many steps the variance is lambda^2/(1 - a^2) = k(z0)^2 (5.12)
    assert sc[:, -1, 0].var() == pytest.approx(k**2, rel=0.05)


def test_field_reconstruction_is_the_conditional_gaussian():
    rec = FieldReconstruction(M, n_past=5)
    rng = np.random.default_rng(1)
    for i in range(5):
        rec.update(np.array([470.0 * i, 0.0, 6000.0]), 2.0 * i, np.array([3.0, -1.0, 0.5]))
    # at the last past point and time: the data itself, with no spread
    s = rec.scenarios(np.array([[470.0 * 4, 0.0, 6000.0]]), np.array([8.0]), 2000, rng)
    np.testing.assert_allclose(s[:, 0].mean(axis=0), [3.0, -1.0, 0.5], atol=1e-3)
    assert s[:, 0].std(axis=0).max() < 1e-3
    # far away in space and time: the prior, zero mean and variance k^2
    far = rec.scenarios(np.array([[5e6, 0.0, 6000.0]]), np.array([1e6]), 20000, rng)
    k = (6 / 3 + 5) / 3.6
    assert abs(far[:, 0, 0].mean()) < 0.05
    assert far[:, 0, 0].std() == pytest.approx(k, rel=0.03)
    with pytest.raises(ValueError):
        FieldReconstruction(M, n_past=0)


@pytest.mark.slow
@pytest.mark.parametrize("model", ["field", "ar1"])
def test_closed_loop_with_the_field_based_wind_models(model):
    sc = load_scenario(resolve_scenario_path("thesis-sim2"))
    ac = sc.aircraft[0]
    ctl = dataclasses.replace(ac.controller, wind_model=model)
    sc = dataclasses.replace(sc, aircraft=(dataclasses.replace(ac, controller=ctl),))
    s = summary(sc, run_single(sc, steps=60))["aircraft"][0]
    assert max(s["limit_ratio_max"].values()) <= 1 + 1e-9
    assert s["fallbacks"] == 0 and s["median_norm_xi_m"] < 100


@pytest.mark.slow
def test_one_step_prediction_ar_rls_is_best_as_in_fig_5_5_to_5_7():
    from fleet.analysis.wind_eval import one_step_errors

    sc = load_scenario(resolve_scenario_path("thesis-sim2"))
    rec = run_single(sc, steps=200)
    err = {k: float(np.linalg.norm(v)) for k, v in one_step_errors(sc, rec).items()}
    print("one-step RMS wind prediction error [m/s]:", err)
    others = min(err["field"], err["ar1"])
    assert err["ar-rls"] <= 1.1 * others  # best or close to it
    assert max(err["ar-rls"], err["field"], err["ar1"]) < 0.2 * err["none"]  # all beat no model
