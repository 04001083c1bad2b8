"""AR-RLS wind models (5.6)-(5.8) and their scenarios."""

import numpy as np
import pytest

from agents.discrete import DiscreteModel
from agents.wind_ar import ARRLS, reconstruct_wind


def simulate_ar(n, a, c, lam, rng):
    w = np.zeros((n, 3))
    for k in range(2, n):
        w[k] = a[0] * w[k - 1] + a[1] * w[k - 2] + c + lam * rng.standard_normal(3)
    return w


def test_reconstruction_5_6_inverts_the_discrete_model():
    m = DiscreteModel.build(2.0)
    rng = np.random.default_rng(0)
    x = rng.normal(0, 100, (5, 6))
    u = rng.normal(0, 1, (5, 3))
    w = rng.normal(0, 5, (5, 3))
    np.testing.assert_allclose(reconstruct_wind(x, m.step(x, u, w), u, 2.0), w, atol=1e-10)


def test_rls_identifies_a_known_ar2_process():
    rng = np.random.default_rng(1)
    a, c, lam = (0.5, 0.3), np.array([0.2, -0.1, 0.0]), 0.1
    w = simulate_ar(20000, a, c, lam, rng)
    m = ARRLS(order=2, forgetting=1.0)
    for s in w[100:]:
        m.update(s)
    # standard errors ~ lam / (std(w) sqrt(n)) ~ 1e-3: allow 10x
    np.testing.assert_allclose(m.theta[:, 0], 0.5, atol=0.02)
    np.testing.assert_allclose(m.theta[:, 1], 0.3, atol=0.02)
    np.testing.assert_allclose(m.theta[:, 2], c, atol=0.02)
    np.testing.assert_allclose(m.noise_variance(), lam**2, rtol=0.05)


def test_rls_with_forgetting_equals_weighted_least_squares():
    rng = np.random.default_rng(2)
    w = simulate_ar(400, (0.7, 0.1), np.array([0.5, 0.0, -0.2]), 0.3, rng)
    mu = 0.97
    m = ARRLS(order=2, forgetting=mu, s0=1e8)
    for s in w:
        m.update(s)
    k = len(w)
    for comp in range(3):
        phi = np.column_stack([w[1 : k - 1, comp], w[0 : k - 2, comp], np.ones(k - 2)])
        y = w[2:, comp]
        wt = mu ** np.arange(len(y) - 1, -1, -1)
        theta = np.linalg.solve(phi.T @ (wt[:, None] * phi), phi.T @ (wt * y))
        np.testing.assert_allclose(m.theta[comp], theta, rtol=1e-5, atol=1e-6)
        res = y - phi @ theta
        assert m.noise_variance()[comp] == pytest.approx(np.sum(wt * res**2) / wt.sum(), rel=1e-5)


def test_scenarios_start_from_the_last_data_and_follow_the_model():
    m = ARRLS(order=1, forgetting=1.0)
    m.theta[:] = [[0.9, 1.0]] * 3  # w_k = 0.9 w_{k-1} + 1
    m.history = [np.array([10.0, 0.0, -10.0])]
    m._sweight = 0.0  # no noise estimate: deterministic scenarios
    sc = m.scenarios(4, 3, np.random.default_rng(0))
    assert sc.shape == (4, 3, 3)
    np.testing.assert_allclose(sc[:, 0], [[10.0, 1.0, -8.0]] * 4)
    np.testing.assert_allclose(sc[:, 1], [[10.0, 1.9, -6.2]] * 4)
    a = ARRLS(order=3)
    rng = np.random.default_rng(3)
    for s in rng.normal(0, 1, (50, 3)):
        a.update(s)
    s1 = a.scenarios(59, 20, np.random.default_rng(9))
    s2 = a.scenarios(59, 20, np.random.default_rng(9))
    np.testing.assert_array_equal(s1, s2)
    assert np.std(s1[:, 0, 0]) == pytest.approx(np.sqrt(a.noise_variance()[0]), rel=0.3)


def test_bad_parameters_are_rejected():
    with pytest.raises(ValueError, match="order"):
        ARRLS(order=0)
    with pytest.raises(ValueError, match="forgetting"):
        ARRLS(forgetting=1.5)


def test_innovation_variance_estimates_the_one_step_prediction_error():
    rng = np.random.default_rng(7)
    a, c, lam = (0.5, 0.3), np.array([0.2, -0.1, 0.0]), 0.1
    w = simulate_ar(20000, a, c, lam, rng)
    thesis, innov = ARRLS(2, 1.0), ARRLS(2, 1.0, variance="innovations")
    for s in w[100:]:
        thesis.update(s)
        innov.update(s)
    np.testing.assert_allclose(innov.noise_variance(), lam**2, rtol=0.05)
    # a-priori errors include the parameter uncertainty: never below the in-sample residuals
    assert np.all(innov.noise_variance() >= thesis.noise_variance() * 0.999)
    with pytest.raises(ValueError, match="variance"):
        ARRLS(variance="other")


def test_agent_draws_scenarios_before_rls_is_ready():
    """The first order + 1 steps, before RLS can identify (5.7), the AR-RLS agent takes its
    N scenarios from the AR(1) approximation (5.12) of the known field, not the forecast
    alone (one scenario: a bound with no margin, violated about half the time)."""
    from agents.agent import Agent
    from fleet.scenario import load_scenario, resolve_scenario_path
    from fleet.scenario.planning import plan_aircraft

    ac = load_scenario(resolve_scenario_path("thesis-sim1")).aircraft[0]
    agent = Agent(
        ac.params, plan_aircraft(ac), 5.0, 12, n_scenarios=50, rng=np.random.default_rng(0),
        forecast=None,
        program="two-norm",
    )  # fmt: skip
    assert not agent.ar.ready
    st = np.array([0.0, 0.0, 3000.0, 236.0, 0.0, 0.0, 150e3])
    w = agent._winds(np.zeros((12, 3)), st, 0.0)
    assert w.shape == (50, 12, 3) and np.all(w.std(axis=0) > 0)


def test_scenarios_by_impulse_response_equal_the_recursion():
    """ARRLS.scenarios (free response + Toeplitz impulse response) against the AR recursion
    w_i = sum_j a_j w_{i-1-j} + c + lambda e_i run step by step on the same draws."""
    rng = np.random.default_rng(0)
    for order in (1, 2, 3, 5):
        ar = ARRLS(order, 0.99)
        x = np.zeros(3)
        for k in range(40):
            x = 0.8 * x + rng.normal(0, 1, 3) + 0.1
            ar.update(x)
            if k not in (0, 1, order, 39):
                continue
            got = ar.scenarios(7, 12, np.random.default_rng(5))
            e = np.random.default_rng(5).standard_normal((12, 7, 3))
            lam = np.sqrt(ar.noise_variance())
            a, c = ar.theta[:, :order], ar.theta[:, order]
            past = [np.broadcast_to(h, (7, 3)) for h in ar.history]
            past = [np.zeros((7, 3))] * (order - len(past)) + past
            want = np.empty((7, 12, 3))
            for i in range(12):
                w = sum(past[-1 - j] * a[:, j] for j in range(order)) + c + lam * e[i]
                want[:, i] = w
                past = past[1:] + [w]
            np.testing.assert_allclose(got, want, rtol=1e-10, atol=1e-12)


def test_impulse_matrices_of_many_models_are_each_models_own():
    """impulse_matrices (one inversion for a host's agents): each model's Psi the same bits as
    its own, a sub-batch the same rows, Psi T = I, and the scenarios from a given Psi equal
    those the model makes itself."""
    from agents.wind_ar import _toeplitz_index, impulse_matrices

    rng = np.random.default_rng(3)
    models = []
    for _ in range(9):
        ar, x = ARRLS(3, 0.99), np.zeros(3)
        for _ in range(30):
            x = rng.uniform(0.3, 0.9) * x + rng.normal(0, 1, 3)
            ar.update(x)
        models.append(ar)
    every = impulse_matrices(models, 20)
    for ar, psi in zip(models, every, strict=True):
        np.testing.assert_array_equal(psi, ar.impulse(20))
        g = np.zeros((3, 21))
        g[:, 0], g[:, 1:4] = 1.0, -ar.theta[:, :3]
        np.testing.assert_allclose(psi @ g[:, _toeplitz_index(20)], np.tile(np.eye(20), (3, 1, 1)),
                                   atol=1e-9)  # fmt: skip
    for a, b in zip(impulse_matrices(models[3:6], 20), every[3:6], strict=True):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(
        models[4].scenarios(6, 20, np.random.default_rng(1), every[4]),
        models[4].scenarios(6, 20, np.random.default_rng(1)),
    )
    assert impulse_matrices([], 20) == []


def test_an_explosive_fit_gives_no_scenarios_and_the_agent_takes_the_prior():
    """An AR(3) whose polynomial has a root at 1.6 (impulse response 1.6^19 ~ 7600 at the far
    step) is no wind model: scenarios() gives None. A stable one (roots 0.9, 0.5, -0.3) gives
    its scenarios as ever."""
    from agents.wind_ar import IMPULSE_MAX

    ar = ARRLS(3)
    ar.history = [np.zeros(3)] * 3
    ar.n_updates = 10
    for roots, explosive in (((1.6, 0.5, -0.3), True), ((0.9, 0.5, -0.3), False)):
        a = -np.poly(roots)[1:]  # z^3 - a1 z^2 - a2 z - a3
        ar.theta = np.tile(np.concatenate([a, [0.0]]), (3, 1))
        got = ar.scenarios(5, 20, np.random.default_rng(0))
        assert (got is None) == explosive
        if not explosive:
            assert got.shape == (5, 20, 3) and np.all(np.isfinite(got))
    assert 1.6**19 > IMPULSE_MAX > 1.0 / (1 - 0.9)  # the stable one's response stays below
