"""Exact feedback linearization (Sec. 3.1, 3.2) and the discrete model (3.32)."""

import itertools

import numpy as np
import pytest
from scipy.linalg import expm

from agents import linearization as fl
from agents.discrete import DiscreteModel
from agents.models import GAMMA, PSI, V, linear_state, rhs, speed_heading_path_angle
from agents.params import preset

RTOL = 1e-9


def envelope(name: str):
    """A product grid of states and inputs across the flight envelope of a preset."""
    p = preset(name)
    zs = [1000.0, 4000.0, 8000.0, 11000.0]
    vs = np.linspace(p.v_min_ms, p.v_max_ms, 3)
    psis = np.linspace(0, 2 * np.pi, 8, endpoint=False) + 0.1
    gams = [p.gamma_min_rad, 0.0, p.gamma_max_rad]
    ms = [1.2e5, 1.5e5]
    ts = np.linspace(p.thrust_min_n, p.thrust_max_n, 3)
    phis = [-p.phi_max_rad, 0.0, 0.3 * p.phi_max_rad, p.phi_max_rad]
    third = [-0.03, 0.0, 0.05, 0.1] if p.model == "complex" else [-0.004, 0.0, 0.004]
    rows = np.array(list(itertools.product(zs, vs, psis, gams, ms, ts, phis, third)))
    n = len(rows)
    state = np.zeros((n, 7))
    state[:, 0] = 1000.0
    state[:, 1] = -2000.0
    state[:, 2], state[:, V], state[:, PSI], state[:, GAMMA], state[:, 6] = rows[:, :5].T
    inputs = np.zeros((n, 4))
    inputs[:, 0], inputs[:, 1] = rows[:, 5], rows[:, 6]
    if p.model == "complex":
        inputs[:, 2] = rows[:, 7]
    else:
        inputs[:, 2] = state[:, GAMMA]
        inputs[:, 3] = rows[:, 7]
    return p, state, inputs


@pytest.mark.parametrize("name", ["thesis-sim1", "thesis-sim2"])
def test_forward_then_inverse_reproduces_inputs_and_u(name):
    p, state, inputs = envelope(name)
    assert len(state) > 5000
    u = fl.forward(state, inputs, p)
    inv = fl.inverse(state, u, p)
    assert inv.converged.all() and inv.well_posed.all()
    scale = np.array([p.thrust_max_n, p.phi_max_rad, 0.1, 0.01])
    err = np.abs(inv.inputs - inputs) / np.maximum(np.abs(inputs), scale)
    assert err.max() < RTOL, err.max()
    u2 = fl.forward(state, inv.inputs, p)
    np.testing.assert_allclose(u2, u, rtol=RTOL, atol=RTOL * np.abs(u).max())


@pytest.mark.parametrize("name", ["thesis-sim1", "thesis-sim2"])
def test_rhs_driven_by_fl_inputs_is_the_double_integrator(name):
    """(3.11)/(3.31): x1..3' = x4..6 + w and x4..6' = u, for arbitrary u in the envelope."""
    p, state, _ = envelope(name)
    rng = np.random.default_rng(3)
    u = rng.uniform(-1.2, 1.2, (len(state), 3))  # within the aL, aZ scale
    inv = fl.inverse(state, u, p)
    assert inv.converged.all()
    if p.model == "simple":
        np.testing.assert_array_equal(inv.inputs[:, 2], state[:, GAMMA])  # (3.10)
    wind = rng.normal(0, 10, (len(state), 3))
    d = rhs(state, inv.inputs, wind, p)
    x = linear_state(state)
    np.testing.assert_allclose(d[:, 0:3], x[:, 3:6] + wind, rtol=1e-13, atol=1e-10)
    # chain rule: d/dt (V cos psi cos gamma, ...) from the model's own V', psi', gamma'
    acc = fl.accelerations(
        state[:, V], state[:, PSI], state[:, GAMMA], d[:, V], d[:, PSI], d[:, GAMMA]
    )
    np.testing.assert_allclose(acc, u, rtol=0, atol=1e-9 * 1.2)


def test_inverse_complex_matches_thesis_structure():
    """tau (3.23) equals V', phi from (3.25), and T by (3.13) is positive in the envelope."""
    p, state, _ = envelope("thesis-sim2")
    u = np.zeros((len(state), 3))
    inv = fl.inverse(state, u, p)
    assert np.all(inv.tau == 0)
    np.testing.assert_allclose(inv.inputs[:, 1], 0.0, atol=1e-15)  # no lateral accel: wings level
    assert np.all(inv.inputs[:, 0] > 0)


def test_thesis_uniqueness_and_well_posedness_conditions_hold_for_sim2():
    """Sec. 3.2: a Cl - Cd tan(b1/(2 b2)) b1 > 0, and (3.28)'s right side is far below zero."""
    p = preset("thesis-sim2")
    assert p.a * p.cl - p.cd * np.tan(p.b1 / (2 * p.b2)) * p.b1 > 0
    # (-(pi/2)^2 b2 + (pi/2) b1 - 1) = -911.418: any m (tau + g sin gamma) > -911 q S Cd holds
    coef = -((np.pi / 2) ** 2) * p.b2 + np.pi / 2 * p.b1 - 1
    assert coef == pytest.approx(-911.418, abs=1e-3)


def test_simple_inverse_closed_form_against_hand_values():
    """(3.6)-(3.9) at psi = 0, gamma = 0: phi = atan(u2/g), tau = u1, T = KD V^2 + m u1."""
    p = preset("thesis-sim1")
    st = np.array([[0.0, 0.0, 5000.0, 236.0, 0.0, 0.0, 150e3]])
    u = np.array([[0.3, 2.0, 0.0]])
    inv = fl.inverse(st, u, p)
    assert inv.inputs[0, 1] == pytest.approx(np.arctan(2.0 / 9.80665), rel=1e-14)
    from agents.models import simple_kd

    kd = simple_kd(5000.0, 236.0, inv.inputs[0, 1], 150e3, p)
    assert inv.inputs[0, 0] == pytest.approx(kd * 236.0**2 + 150e3 * 0.3, rel=1e-14)
    assert inv.inputs[0, 3] == 0.0


def test_linear_state_round_trip():
    _, state, _ = envelope("thesis-sim2")
    v, psi, gam = speed_heading_path_angle(linear_state(state))
    np.testing.assert_allclose(v, state[:, V], rtol=1e-14)
    np.testing.assert_allclose(np.cos(psi - state[:, PSI]), 1.0, atol=1e-14)
    np.testing.assert_allclose(gam, state[:, GAMMA], atol=1e-14)


def test_discrete_model_is_the_exact_zoh_of_the_double_integrator():
    ts = 2.0
    m = DiscreteModel.build(ts)
    ac = np.zeros((12, 12))
    ac[0:3, 3:6] = np.eye(3)
    ac[3:6, 6:9] = np.eye(3)
    ac[0:3, 9:12] = np.eye(3)
    phi = expm(ac * ts)
    np.testing.assert_allclose(m.A, phi[0:6, 0:6], atol=1e-12)
    np.testing.assert_allclose(m.B, phi[0:6, 6:9], atol=1e-12)
    np.testing.assert_allclose(m.Bw, phi[0:6, 9:12], atol=1e-12)
    assert m.B[0, 0] == ts**2 / 2 and m.Bw[0, 0] == ts
    x = np.arange(12.0).reshape(2, 6)
    u = np.ones((2, 3))
    w = np.full((2, 3), 0.5)
    np.testing.assert_allclose(m.step(x, u, w), x @ m.A.T + u @ m.B.T + w @ m.Bw.T)
    with pytest.raises(ValueError):
        DiscreteModel.build(0.0)


@pytest.mark.parametrize("name", ["thesis-sim1", "thesis-sim2"])
def test_negative_thrust_is_flagged_not_hidden(name):
    """A strong deceleration in a descent at altitude needs T < 0 (outside (2.6) and the model
    domain): the inverse still returns the algebraic solution but flags it invalid."""
    p = preset(name)
    st = np.array([[0.0, 0.0, 11000.0, 650 / 3.6, 0.0, np.radians(-3.0), 150e3]])
    inv = fl.inverse(st, np.array([[-0.6, 0.0, -0.03]]), p)
    assert inv.inputs[0, 0] < 0
    assert not inv.thrust_positive[0] and not inv.valid[0]
    ok = fl.inverse(st, np.zeros((1, 3)), p)
    assert ok.valid[0] and ok.inputs[0, 0] > 0


def test_nu1_zero_with_lateral_acceleration_is_not_well_posed():
    """nu1 = 0 and nu2 != 0 would need phi = +-pi/2 (below (3.25))."""
    p = preset("thesis-sim2")
    st = np.array([[0.0, 0.0, 6000.0, 230.0, 0.0, 0.0, 150e3]])
    u = np.array([[0.0, 1.0, -9.80665]])  # u3 = -g cos^2(gamma) at gamma = 0: nu1 = 0
    inv = fl.inverse(st, u, p)
    assert not inv.well_posed[0]


@pytest.mark.parametrize("name", ["thesis-sim1", "thesis-sim2"])
def test_scalar_inverse_equals_the_vectorized_one(name):
    """inverse_one (the agent's per-step path, scalar arithmetic) against the vectorized
    inverse over the envelope: the same inputs to 1e-11 relative and the same validity."""
    from agents.linearization import inverse_one

    p = preset(name)
    rng = np.random.default_rng(2)
    n = 600
    st = np.column_stack([
        np.zeros(n), np.zeros(n), rng.uniform(500, 12000, n),
        rng.uniform(p.v_min_ms, p.v_max_ms, n), rng.uniform(0, 6.3, n),
        rng.uniform(p.gamma_min_rad, p.gamma_max_rad, n), rng.uniform(1.2e5, 1.6e5, n),
    ])  # fmt: skip
    u = rng.uniform(-1, 1, (n, 3)) * [3.0, 3.0, 1.5]
    ref = fl.inverse(st, u, p)
    for i in range(n):
        x, ok = inverse_one(st[i], u[i], p)
        scale = np.maximum(np.abs(ref.inputs[i]), 1e-6)
        assert np.all(np.abs(x - ref.inputs[i]) <= 1e-11 * scale), (i, x, ref.inputs[i])
        assert ok == bool(ref.valid[i])
