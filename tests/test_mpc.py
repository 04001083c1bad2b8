"""The component-wise scenario MPC (5.25)/(5.29) on piqp, and a short closed loop."""

import dataclasses

import numpy as np
import piqp
import pytest

from agents.mpc import ComponentwiseMPC, rz
from agents.params import preset
from fleet.analysis.summary import summary
from fleet.run.session import run_single
from fleet.scenario import load_scenario, resolve_scenario_path

M, TS = 20, 2.0


def setup_problem(seed=0, n=59):
    p = preset("thesis-sim2")
    mpc = ComponentwiseMPC(p, M, TS)
    st = np.array([100.0, -50.0, 6000.0, 236.0, 0.3, 0.0, 150e3])
    t = TS * np.arange(1, M + 1)
    ref = np.column_stack([236 * np.cos(0.35) * t, 236 * np.sin(0.35) * t, 6000 + 0 * t])
    psi_r = np.full(M, 0.35)
    rng = np.random.default_rng(seed)
    wind = rng.normal(0, 2.0, (n, M, 3)) + np.array([10.0, -3.0, 0.0])
    return p, mpc, st, ref, psi_r, wind


def test_row_wise_reduction_5_29_equals_all_scenario_constraints():
    """(5.29) (6M rows) and the program with every scenario row written out (6MN rows)
    have the same solution within solver tolerance."""
    p, mpc, st, ref, psi_r, wind = setup_problem()
    red = mpc.solve(st, ref, psi_r, wind)
    assert red.status == "solved"
    # the same program with every scenario row, solved directly with piqp
    from agents.constraints import horizon_rows

    lim = horizon_rows(st, p, M, TS)
    rows_g, rows_h = [np.hstack([lim.G, np.zeros((lim.G.shape[0], 3 * M))])], [lim.h]
    for w in wind:
        g, b = mpc.position_rows(st, ref, psi_r, w[None])
        rows_g.append(g)
        rows_h.append(b)
    G, hu = np.vstack(rows_g), np.concatenate(rows_h)
    assert G.shape[0] == lim.G.shape[0] + 6 * M * len(wind)
    n = 6 * M
    P = np.zeros((n, n))
    P[: 3 * M, : 3 * M] = mpc.cost_matrix(st[4])
    P[3 * M :, 3 * M :] = 1e-9 * np.eye(3 * M)
    c = np.concatenate([np.zeros(3 * M), mpc.c_h])
    s = piqp.DenseSolver()
    s.settings.verbose = False
    s.setup(
        P=np.asfortranarray(P),
        c=c,
        G=np.asfortranarray(G),
        h_l=np.full(len(hu), -np.inf),
        h_u=hu,
        x_l=np.concatenate([np.full(3 * M, -np.inf), np.zeros(3 * M)]),
    )
    assert s.solve() == piqp.PIQP_SOLVED
    full = s.result.x
    np.testing.assert_allclose(red.u.ravel(), full[: 3 * M], atol=1e-5)
    np.testing.assert_allclose(red.h.ravel(), full[3 * M :], atol=1e-4)


def test_bounds_cover_every_scenario_and_are_tight():
    p, mpc, st, ref, psi_r, wind = setup_problem(seed=1)
    res = mpc.solve(st, ref, psi_r, wind)
    phi = mpc.phi.reshape(M, 3, 3 * M) @ res.u.ravel()
    x = np.array([st[3] * np.cos(0.3), st[3] * np.sin(0.3), 0.0])
    i = np.arange(1, M + 1)
    p0 = st[None, 0:3] + (i * TS)[:, None] * x[None] + phi
    xi = np.einsum("mab,nmb->nma", rz(psi_r), p0[None] + TS * np.cumsum(wind, axis=1) - ref)
    worst = np.abs(xi).max(axis=0)
    assert np.all(worst <= res.h + 1e-5)  # every scenario inside its bound
    np.testing.assert_allclose(worst, res.h, atol=1e-3)  # and the bounds are the worst case


def test_no_wind_program_with_the_aircraft_on_its_reference_stays_put():
    p, mpc, st, _, _, _ = setup_problem()
    t = TS * np.arange(1, M + 1)
    ref = st[None, 0:3] + np.column_stack([236 * np.cos(0.3) * t, 236 * np.sin(0.3) * t, 0 * t])
    res = mpc.solve(st, ref, np.full(M, 0.3), np.zeros((1, M, 3)))
    assert res.status == "solved"
    np.testing.assert_allclose(res.u, 0.0, atol=1e-6)
    np.testing.assert_allclose(res.h, 0.0, atol=1e-4)


@pytest.mark.slow
def test_sim2_closed_loop_300_steps():
    """Sim 2 settings (Sec. 5.5.2): every limit holds, errors mostly below 100 m, and the
    first-step bound is violated in at most 10 % of the steps (thesis: 5.2 %)."""
    sc = load_scenario(resolve_scenario_path("thesis-sim2"))
    rec = run_single(sc, steps=300)
    s = summary(sc, rec)["aircraft"][0]
    print("sim2 300 steps:", s["median_norm_xi_m"], s["bound_violation_rate"], s["solve_ms"])
    assert s["steps"] == 300 and s["n_scenarios"] == 59
    assert s["bound_violation_rate"] <= 0.10
    assert max(s["limit_ratio_max"].values()) <= 1 + 1e-9, s["limit_ratio_max"]
    assert s["fallbacks"] <= 3  # a solver failure falls back safely (u = 0 or a checked tail)
    assert s["median_norm_xi_m"] < 100.0
    assert np.all(np.isfinite(rec.bounds))
    # the same seed gives the same run
    rec2 = run_single(dataclasses.replace(sc), steps=20)
    np.testing.assert_array_equal(rec2.states, rec.states[:21])


def two_norm_problem(seed=3, n=120):
    from agents.mpc import TwoNormMPC

    p = preset("thesis-sim1")
    m, ts = 12, 5.0
    mpc = TwoNormMPC(p, m, ts)
    st = np.array([0.0, 0.0, 3000.0, 236.0, 0.5, 0.0, 150e3])
    t = ts * np.arange(1, m + 1)
    ref = np.column_stack([236 * np.cos(0.55) * t + 150, 236 * np.sin(0.55) * t, 3000 + 2 * t])
    wind = np.random.default_rng(seed).normal(0, 1.5, (n, m, 3)) + np.array([5.0, 2.0, 0.0])
    return p, mpc, st, ref, wind


@pytest.mark.parametrize("form", ["condensed", "state-space"])
def test_two_norm_program_matches_a_conic_solver(form):
    """(5.14) as the exact QP (common ||e_i||^2 term, active scenario rows) against the same
    QCQP solved by Clarabel (via cvxpy), in both forms."""
    cp = pytest.importorskip("cvxpy")
    from agents.constraints import horizon_rows, velocity_map
    from agents.models import linear_state
    from agents.statespace_mpc import StateSpaceTwoNormMPC

    p, mpc, st, ref, wind = two_norm_problem()
    solver = mpc if form == "condensed" else StateSpaceTwoNormMPC(p, 12, 5.0)
    res = solver.solve(st, ref, np.zeros(12), wind)
    assert res.status == "solved"
    d = mpc.scenario_errors(st, res.u.ravel(), ref, wind)
    f = np.einsum("nma,nma->nm", d, d)
    np.testing.assert_allclose(f.max(axis=0), res.h[:, 0], rtol=1e-12)  # certified, tight
    # the conic reference
    m, ts = 12, 5.0
    lim = horizon_rows(st, p, m, ts)
    u, h = cp.Variable(3 * m), cp.Variable(m)
    q = mpc.cost_matrix(st[4]) / 2
    x = linear_state(st)
    i = np.arange(1, m + 1)
    free = x[None, 0:3] + (i * ts)[:, None] * x[None, 3:6] - ref
    cons = [lim.G @ u <= lim.h, h >= 0]
    pos = cp.reshape(mpc.phi @ u, (m, 3), order="C")
    cum = ts * np.cumsum(wind, axis=1)
    for k in range(m):
        e = cum[:, k, :] + free[k]  # (N, 3)
        cons += [cp.sum_squares(e[j] + pos[k]) <= h[k] for j in range(len(wind))]
    vk = x[3:6]
    vel = cp.reshape(np.tile(vk, m) + velocity_map(m, ts) @ u, (m, 3), order="C")
    cons += [cp.norm(vel[k]) <= p.v_max_ms for k in range(m)]
    prob = cp.Problem(cp.Minimize(cp.quad_form(u, q) + mpc.c_h @ h), cons)
    prob.solve(solver=cp.CLARABEL)
    assert prob.status == "optimal"
    ours = res.u.ravel() @ q @ res.u.ravel() + mpc.c_h @ res.h[:, 0]
    # the same optimum to Clarabel's accuracy (its default tolerances, 1e-8): the cost is flat
    # near it (the last bounds weigh mu_hd^11 ~ 0.007 of the first), so u agrees to 1e-3 |u|
    assert ours == pytest.approx(prob.value, rel=1e-7)
    assert ours <= prob.value * (1 + 1e-8)  # never worse than the conic solver's optimum
    np.testing.assert_allclose(np.sqrt(res.h[:, 0]), np.sqrt(h.value), atol=0.01)
    np.testing.assert_allclose(res.u.ravel(), u.value, atol=1e-3 * np.abs(u.value).max())


@pytest.mark.slow
@pytest.mark.parametrize(("name", "steps"), [("thesis-sim1", 60), ("thesis-sim3", 150)])
def test_sim1_and_sim3_keep_every_limit(name, steps):
    sc = load_scenario(resolve_scenario_path(name))
    s = summary(sc, run_single(sc, steps=steps))["aircraft"][0]
    assert max(s["limit_ratio_max"].values()) <= 1 + 1e-9, s["limit_ratio_max"]
    if name == "thesis-sim1":
        assert s["n_scenarios"] == 876  # (5.15), d = 4M = 48
    else:  # the MPC ignores the wind (Sim 3): its bounds are violated nearly always
        assert s["bound_violation_rate"] >= 0.9


@pytest.mark.slow
def test_sim1_350_steps_violates_its_bound_at_most_1_percent():
    """Sim 1 (Sec. 5.5.1): the thesis reports one violation in 350 steps and errors mostly
    below 100 m; we measure 0 violations, median |xi| 9.4 m, no fallback."""
    sc = load_scenario(resolve_scenario_path("thesis-sim1"))
    s = summary(sc, run_single(sc, steps=350))["aircraft"][0]
    assert s["bound_violation_rate"] <= 0.01 and s["fallbacks"] == 0
    assert max(s["limit_ratio_max"].values()) <= 1 + 1e-9, s["limit_ratio_max"]
    assert s["median_norm_xi_m"] < 100


@pytest.mark.slow
def test_sim3_against_sim2_on_the_same_wind():
    """Sec. 5.5.3: the same 900 steps and wind realization (same seed) with the wind ignored in
    the MPC. Thesis: sum |xi| ratios 6.9, 9.2, 8.4 (L, l, v), 99.8 % violations. Measured
    (seed 7): Sim 2 [5.42 0.126 0.025] km, Sim 3 [53.5 22.6 1.15] km, ratios 9.9, 180, 46;
    Sim 3 violates in 100 % of steps; Sim 2 in 5.3 % (thesis 5.2 %), median 0.26 m."""
    s2 = load_scenario(resolve_scenario_path("thesis-sim2"))
    s3 = load_scenario(resolve_scenario_path("thesis-sim3"))
    assert s2.seed == s3.seed and s2.wind == s3.wind
    a = summary(s2, run_single(s2))["aircraft"][0]
    b = summary(s3, run_single(s3))["aircraft"][0]
    assert a["steps"] == b["steps"] == 900
    ratio = np.array(b["sum_abs_xi_m"]) / np.array(a["sum_abs_xi_m"])
    print("Sim 3 / Sim 2 sum |xi| ratios:", ratio)
    assert np.all(ratio >= 5.0), ratio
    assert b["bound_violation_rate"] >= 0.9
    assert a["bound_violation_rate"] <= 0.10 and a["median_norm_xi_m"] < 100.0
    assert a["fallbacks"] == 0  # Sim 2's own seed: no solver failure in 900 steps
    for x in (a, b):
        assert max(x["limit_ratio_max"].values()) <= 1 + 1e-9, x["limit_ratio_max"]


@pytest.mark.slow
def test_mass_uncertainty_run_keeps_the_limits():
    """Ch. 6: the controller knows m / delta_m only (delta_m ~ N(1, 0.1^2) from the seed); the
    mismatch is absorbed by the AR-RLS disturbance model (6.7)."""
    sc = load_scenario(resolve_scenario_path("thesis-mass"))
    rec = run_single(sc, steps=150)
    assert rec.mass_error != 1.0 and abs(rec.mass_error - 1) < 0.5
    assert run_single(sc, steps=1).mass_error == rec.mass_error  # drawn from the seed
    s = summary(sc, rec)["aircraft"][0]
    assert max(s["limit_ratio_max"].values()) <= 1 + 1e-9, s["limit_ratio_max"]
    assert s["median_norm_xi_m"] < 100 and s["bound_violation_rate"] <= 0.15
    exact = dataclasses.replace(
        sc, aircraft=(dataclasses.replace(sc.aircraft[0], mass_error_std=0.0),)
    )
    assert run_single(exact, steps=1).mass_error == 1.0


def test_multi_chance_5_27_bounds_step_one_by_n_and_the_rest_by_n_prime():
    p, mpc, st, ref, psi_r, wind = setup_problem(seed=2, n=59)
    rest = np.random.default_rng(5).normal(0, 4.0, (300, M, 3)) + np.array([10.0, -3.0, 0.0])
    res = mpc.solve(st, ref, psi_r, wind, rest)
    assert res.status == "solved"
    x = np.array([st[3] * np.cos(0.3), st[3] * np.sin(0.3), 0.0])
    i = np.arange(1, M + 1)
    p0 = st[None, 0:3] + (i * TS)[:, None] * x[None] + (mpc.phi @ res.u.ravel()).reshape(M, 3)

    def worst(w):
        xi = np.einsum("mab,nmb->nma", rz(psi_r), p0[None] + TS * np.cumsum(w, axis=1) - ref)
        return np.abs(xi).max(axis=0)

    np.testing.assert_allclose(res.h[0], worst(wind)[0], atol=1e-3)  # step 1: the N scenarios
    np.testing.assert_allclose(res.h[1:], worst(rest)[1:], atol=1e-3)  # others: the N' ones
    assert np.all(worst(rest)[1:] > worst(wind)[1:])  # the wider set really was used


def test_multi_chance_scenario_counts():
    from agents.scenario_count import n_finite_horizon
    from fleet.run.agents import scenario_count, scenario_count_rest

    sc = load_scenario(resolve_scenario_path("thesis-sim2"))
    ac = sc.aircraft[0]
    mc = dataclasses.replace(
        ac, controller=dataclasses.replace(ac.controller, program="componentwise-multi-chance")
    )
    assert scenario_count(mc) == 59  # (5.21), zeta = 6
    assert scenario_count_rest(mc) == n_finite_horizon(0.1, 1e-6, 6 * 19)
    assert scenario_count_rest(ac) == 0
    two = dataclasses.replace(
        ac, controller=dataclasses.replace(ac.controller, program="multi-chance")
    )
    assert scenario_count(two) == 39  # (5.21), zeta = 4


@pytest.mark.slow
@pytest.mark.parametrize("seed", [1, 2, 3, 4, 5])
def test_sim2_figures_hold_for_other_seeds(seed):
    """Sim 2 (900 steps) on other wind realizations and agent streams. Measured spread
    (seeds 1-6): median |xi| 0.19-0.24 m, violation 4.9-8.0 %, max |xi| 42-51 m, 0-1
    fallbacks; Sim 3 / Sim 2 sum |xi| ratios 6.2-12.9 (L), 127-257 (l), 23-52 (v)."""
    sc = load_scenario(resolve_scenario_path("thesis-sim2"))
    s = summary(dataclasses.replace(sc, seed=seed), run_single(sc, seed=seed))
    a = s["aircraft"][0]
    print(
        f"seed {seed}: median {a['median_norm_xi_m']:.1f} m, violation "
        f"{100 * a['bound_violation_rate']:.1f} %"
    )
    assert s["seed"] == seed
    assert a["median_norm_xi_m"] < 100.0
    assert a["bound_violation_rate"] <= 0.10
    assert max(a["limit_ratio_max"].values()) <= 1 + 1e-9
    assert a["fallbacks"] == 0  # no solver failure reaches the fallback in 900 steps


@pytest.mark.parametrize("form", ["condensed", "state-space"])
def test_two_norm_bounds_vanish_with_the_errors(form):
    """Calm air, one scenario, the aircraft 20 m off a straight reference: the bounds go to
    ~0 along the horizon and are the exact squared errors of the returned u (the tangent cuts
    of the distances used before crawled for 60 rounds here and gave up)."""
    from agents.mpc import TwoNormMPC
    from agents.statespace_mpc import StateSpaceTwoNormMPC

    p = preset("thesis-sim1")
    m, ts = 12, 5.0
    mpc = (TwoNormMPC if form == "condensed" else StateSpaceTwoNormMPC)(p, m, ts)
    st = np.array([0.0, 20.0, 3000.0, 236.0, 0.0, 0.0, 150e3])
    t = ts * np.arange(1, m + 1)
    ref = np.column_stack([236.0 * t, 0 * t, 3000 + 0 * t])
    res = mpc.solve(st, ref, np.zeros(m), np.zeros((1, m, 3)))
    assert res.status == "solved" and res.cuts == 0
    d = TwoNormMPC(p, m, ts).scenario_errors(st, res.u.ravel(), ref, np.zeros((1, m, 3)))[0]
    np.testing.assert_allclose(res.h[:, 0], np.einsum("ma,ma->m", d, d))  # certified bounds
    assert np.sqrt(res.h[0, 0]) < 20.0 and np.sqrt(res.h[-1, 0]) < 1.0


def test_fallback_tail_respects_the_vmax_ball():
    """After a failed solve the agent reuses the last plan's next input only if it keeps the
    first-step limits, the Vmax ball (3.34) included; else u = 0."""
    from agents.agent import Agent
    from agents.mpc import MPCResult
    from fleet.scenario.planning import plan_aircraft

    ac = load_scenario(resolve_scenario_path("thesis-sim1")).aircraft[0]
    agent = Agent(
        ac.params, plan_aircraft(ac), 5.0, 12, n_scenarios=10, rng=np.random.default_rng(0),
        forecast=None,
        program="two-norm",
    )  # fmt: skip
    v = ac.params.v_max_ms - 0.1
    st = np.array([0.0, 0.0, 3000.0, v, 0.0, 0.0, 150e3])
    u = np.zeros((12, 3))
    u[1] = [0.5, 0.0, 0.0]  # within aL and thrust, but |v + Ts u| > Vmax
    agent._last = MPCResult(u, np.zeros((12, 1)), "solved", 0.0)
    np.testing.assert_array_equal(agent._tail(st), np.zeros(3))
    u[1] = [-0.5, 0.0, 0.0]
    np.testing.assert_array_equal(agent._tail(st), u[1])


def test_the_agents_plan_lookups_are_the_plans_track():
    """The agent's reference (and look-ahead) lookups, served from the plan sampled every Ts
    from its start, equal Trajectory.track on and off those samples, past the plan's end
    (straight on) included, and follow a new plan."""
    from agents.agent import Agent
    from fleet.scenario.planning import plan_aircraft

    ac = load_scenario(resolve_scenario_path("thesis-sim2")).aircraft[0]
    plan = plan_aircraft(ac)
    agent = Agent(ac.params, plan, 2.0, 20, n_scenarios=5, rng=np.random.default_rng(0),
                  forecast=None)  # fmt: skip
    for t in (plan.t_start, plan.t_start + 2.0 * 137, plan.t_end - 10.0, plan.t_start + 0.7):
        tt = t + 2.0 * np.arange(1, 21)
        want_pos, want_psi = plan.track(tt)
        got_pos, got_psi = agent._plan_track(tt)
        np.testing.assert_allclose(got_pos, want_pos, rtol=0, atol=1e-6)
        np.testing.assert_allclose(got_psi, want_psi, rtol=0, atol=1e-12)
        np.testing.assert_array_equal(agent.plan_at(tt), got_pos)
    assert np.ptp(got_pos[:, 0]) > 1e3  # 40 s of flight, not one point
    agent.plan = other = plan_aircraft(
        load_scenario(resolve_scenario_path("thesis-sim1")).aircraft[0]
    )
    tt = other.t_start + 2.0 * np.arange(1, 21)
    np.testing.assert_allclose(agent._plan_track(tt)[0], other.track(tt)[0], atol=1e-6)
    assert np.abs(agent._plan_track(tt)[0] - plan.track(tt)[0]).max() > 1.0


def test_cost_block_in_closed_form_is_the_rotated_weight():
    """R = Rrot' Rnor' Rc Rnor Rrot (5.23) written out for a rotation about z."""
    from agents.atmosphere import G0
    from agents.mpc import cost_block

    p = preset("thesis-sim2")
    rc = (0.125, 1.0, 0.25)
    rnor = np.diag([1 / p.a_l_ms2, 1 / (G0 * np.tan(p.phi_max_rad)), 1 / p.a_n_ms2])
    for psi in np.linspace(-4, 7, 23):
        rrot = rz(np.asarray(psi))
        np.testing.assert_allclose(
            cost_block(p, rc, psi), rrot.T @ rnor.T @ np.diag(rc) @ rnor @ rrot, atol=1e-15
        )
