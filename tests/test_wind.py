"""Truth wind: grid interpolation, forecast, Kronecker factor, statistics of (2.12), seeds."""

import dataclasses

import numpy as np
import pytest

from fleet.scenario import load_scenario, parse_scenario, resolve_scenario_path
from fleet.world.wind.build import build_truth_wind
from fleet.world.wind.forecast import JetParams, synthetic_forecast
from fleet.world.wind.grid import WindGrid, interpolate
from fleet.world.wind.stochastic import (
    THESIS,
    WHOLE_GRID_FRACTION,
    KroneckerFactor,
    StochasticField,
    StochasticParams,
)
from fleet.world.wind.truth import TruthWind


def test_trilinear_interpolation_is_exact_for_multilinear_functions(small_grid):
    g = small_grid
    pts = g.points()
    f = lambda p: 3 + 2e-4 * p[:, 0] - 1e-4 * p[:, 1] + 5e-3 * p[:, 2] + 1e-9 * p[:, 0] * p[:, 1]  # noqa: E731
    vals = np.column_stack([f(pts), -f(pts), 2 * f(pts)])
    rng = np.random.default_rng(0)
    q = np.column_stack(
        [
            rng.uniform(g.x_m[0], g.x_m[-1], 500),
            rng.uniform(g.y_m[0], g.y_m[-1], 500),
            rng.uniform(g.z_m[0], g.z_m[-1], 500),
        ]
    )
    idx, w = g.weights(q)
    np.testing.assert_allclose(w.sum(axis=1), 1.0, rtol=1e-14)
    assert np.all(w >= 0)
    out = interpolate(vals, idx, w)
    # the z-levels are not evenly spaced, but the function is linear in z within each cell
    np.testing.assert_allclose(out[:, 0], f(q), rtol=1e-12)
    np.testing.assert_allclose(out[:, 2], 2 * f(q), rtol=1e-12)
    # at the grid points themselves interpolation returns the stored values
    idx, w = g.weights(pts)
    np.testing.assert_allclose(interpolate(vals, idx, w), vals, rtol=1e-12)


def test_outside_the_grid_takes_the_boundary_value(small_grid):
    g = small_grid
    vals = np.arange(g.n_points, dtype=float)[:, None].repeat(3, axis=1)
    inside = np.array([[g.x_m[-1], g.y_m[0], g.z_m[-1]]])
    outside = np.array([[g.x_m[-1] + 50e3, g.y_m[0] - 1e5, 30e3]])
    a = interpolate(vals, *g.weights(inside))
    b = interpolate(vals, *g.weights(outside))
    np.testing.assert_array_equal(a, b)


def test_forecast_is_linear_in_time_and_wz_follows_omega(small_grid):
    jet = JetParams()
    fc = synthetic_forecast(small_grid, np.array([0.0, 3600.0]), jet)
    pos = np.array([[1e4, -2e4, 6000.0], [0.0, 0.0, 9000.0]])
    w0, w1, wm = fc.sample(pos, 0.0), fc.sample(pos, 3600.0), fc.sample(pos, 900.0)
    np.testing.assert_allclose(wm, 0.75 * w0 + 0.25 * w1, rtol=1e-12)
    np.testing.assert_array_equal(fc.sample(pos, 7200.0), w1)  # held after the last time
    # wz on the grid = -Omega / (rho g), rho = p / (R_dry T)
    p = np.tile(small_grid.p_pa, small_grid.nx * small_grid.ny)
    rho = p / (287.05 * fc.temperature_k[0])
    np.testing.assert_allclose(fc.wind[0, :, 2], -fc.omega_pa_s[0] / (rho * 9.80665), rtol=1e-12)
    assert np.abs(fc.wind[0, :, 2]).max() < 0.5  # synoptic vertical motion: cm/s to dm/s


def test_jet_strengthens_with_altitude(small_grid):
    fc = synthetic_forecast(small_grid, np.zeros(1), JetParams())
    g = small_grid
    speed = np.hypot(fc.wind[0, :, 0], fc.wind[0, :, 1]).reshape(g.nx * g.ny, g.nz)
    mean_by_level = speed.mean(axis=0)
    low, high = np.searchsorted(g.z_m, 2000.0), np.searchsorted(g.z_m, 10000.0)
    assert mean_by_level[high] > 2 * mean_by_level[low]
    # meander and drift move the jet core slowly: 1 h later the field differs, smoothly
    fc2 = synthetic_forecast(small_grid, np.array([0.0, 3600.0]), JetParams())
    d = np.abs(fc2.wind[1] - fc2.wind[0]).max()
    assert 0.1 < d < 30.0


def test_kronecker_factor_reproduces_the_2_12_covariance_exactly():
    g = WindGrid.covering(0, 30e3, 0, 45e3)
    g = dataclasses.replace(g, p_pa=g.p_pa[10:15], z_m=g.z_m[10:15])
    p = THESIS
    std = p.std_ms(g.z_m)
    f = KroneckerFactor.build(g, p.sigma2, p.sigma3, std, dtype=np.float64)
    pts = g.points()
    dxy = np.hypot(pts[:, None, 0] - pts[None, :, 0], pts[:, None, 1] - pts[None, :, 1])
    dz = np.abs(pts[:, None, 2] - pts[None, :, 2])
    k = p.std_ms(pts[:, 2])
    r0 = k[:, None] * k[None, :] * np.exp(-p.sigma2 * dxy) * np.exp(-p.sigma3 * dz)  # (2.12)
    lfull = f.dense()
    np.testing.assert_allclose(lfull @ lfull.T, r0, rtol=1e-10, atol=1e-14)
    assert np.allclose(lfull, np.tril(lfull))  # a Cholesky factor of R0
    e = np.random.default_rng(1).standard_normal((2, g.nx * g.ny, g.nz))
    np.testing.assert_allclose(
        f.apply(e).reshape(2, -1), (lfull @ e.reshape(2, -1).T).T, rtol=1e-12, atol=1e-14
    )
    f32 = KroneckerFactor.build(g, p.sigma2, p.sigma3, std)  # the default single precision
    np.testing.assert_allclose(f32.apply(e), f.apply(e), rtol=0, atol=5e-6)


def test_field_snapshots_are_the_2_13_recursion_evaluated_where_asked():
    """The field keeps the white noise's AR(1) state E and applies L only at the points asked
    for: each snapshot equals W(0) = L e0, W(t+Ts) = a W(t) + sqrt(1 - a^2) L e with the dense
    factor and the same normals, and ``at`` equals the whole grid's ``values``."""
    g = WindGrid.covering(0, 30e3, 0, 45e3)
    g = dataclasses.replace(g, p_pa=g.p_pa[10:16], z_m=g.z_m[10:16])
    f = StochasticField(g, THESIS, 5.0, np.random.default_rng(3))
    rng = np.random.default_rng(3)  # the same stream: the normals the field draws
    lh, lz = f.fh.dense(), f.fz.dense()

    def dense_draw() -> np.ndarray:
        e = rng.standard_normal((3, g.nx * g.ny, g.nz), dtype=np.float32).astype(float)
        return np.column_stack([lh @ e[0].ravel(), lh @ e[1].ravel(), lz @ e[2].ravel()])

    want = dense_draw()
    decay = np.array([f.a, f.a, f.az])
    pick = np.random.default_rng(4).integers(0, g.n_points, (50, 8))
    for k in range(4):
        snap = f.snapshot if k == 0 else f.advance()
        if k:
            want = decay * want + np.sqrt(1 - decay**2) * dense_draw()
        few = pick[:1, :2]  # 2 of the 120 points: row by row, then kept
        assert 2 <= WHOLE_GRID_FRACTION * g.n_points
        got_few = snap.at(few)
        np.testing.assert_allclose(got_few, want[few], rtol=1e-12, atol=1e-12)
        got_at = snap.at(pick)  # most of the grid: the whole grid in one product
        np.testing.assert_allclose(got_at, want[pick], rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(snap.values, want, rtol=1e-12, atol=1e-12)
        np.testing.assert_array_equal(snap.at(few), got_few)  # kept as first computed
    assert np.abs(want).max() > 1.0  # a wind of metres per second, not zeros


def _draws(grid, params, n):
    """n independent draws W(0) = Q0 e of all three components, shape (n, n_points, 3)."""
    rng = np.random.default_rng(2024)
    fh, fz = StochasticField.build_factors(grid, params)
    e = rng.standard_normal((3, n, grid.nx * grid.ny, grid.nz))
    out = np.empty((n, grid.n_points, 3))
    out[..., 0] = fh.apply(e[0]).reshape(n, -1)
    out[..., 1] = fh.apply(e[1]).reshape(n, -1)
    out[..., 2] = fz.apply(e[2]).reshape(n, -1)
    return out


@pytest.fixture(scope="module")
def stat_grid():
    g = WindGrid.covering(0, 52e3, 0, 26e3)  # 5 x 3 horizontal points, 13 km apart
    return dataclasses.replace(g, p_pa=g.p_pa[8:24:3], z_m=g.z_m[8:24:3])  # 6 levels


N_DRAWS = 40000
# With n independent samples the relative standard error of a variance is sqrt(2/n) (0.7 %)
# and that of a correlation rho is (1 - rho^2)/sqrt(n): tolerances are 5 standard errors.
VAR_RTOL = 5 * np.sqrt(2 / N_DRAWS)
CORR_ATOL = 5 / np.sqrt(N_DRAWS)  # for rho = 0


def corr_tol(rho: float, n: int = N_DRAWS) -> float:
    return 5 * (1 - rho**2) / np.sqrt(n)


@pytest.mark.slow
def test_variance_matches_k_squared(stat_grid):
    g, p = stat_grid, THESIS
    w = _draws(g, p, N_DRAWS)
    z = g.points()[:, 2]
    var = w.var(axis=0)
    np.testing.assert_allclose(var[:, 0], p.std_ms(z) ** 2, rtol=VAR_RTOL)
    np.testing.assert_allclose(var[:, 1], p.std_ms(z) ** 2, rtol=VAR_RTOL)
    np.testing.assert_allclose(var[:, 2], p.std_z_ms(z) ** 2, rtol=VAR_RTOL)
    # thesis numbers at z = 6 km: k = 6/3 + 5 = 7 km/h, kz = 3.5 km/h
    assert p.std_ms(6000.0) * 3.6 == pytest.approx(7.0)
    assert p.std_z_ms(6000.0) * 3.6 == pytest.approx(3.5)


def _corr(a, b):
    a, b = a - a.mean(0), b - b.mean(0)
    return (a * b).mean(0) / (a.std(0) * b.std(0))


@pytest.mark.slow
def test_spatial_correlations_match_2_12(stat_grid):
    g, p = stat_grid, THESIS
    w = _draws(g, p, N_DRAWS)
    nz = g.nz
    flat = lambda ix, iy, iz: (ix * g.ny + iy) * nz + iz  # noqa: E731
    for d_cells in (1, 2, 4):  # horizontal lags 13, 26, 52 km along x
        i, j = flat(0, 1, 2), flat(d_cells, 1, 2)
        d = 13e3 * d_cells
        for c, s2 in ((0, p.sigma2), (1, p.sigma2), (2, p.sigma2z)):
            rho = np.exp(-s2 * d)
            assert _corr(w[:, i, c], w[:, j, c]) == pytest.approx(rho, abs=corr_tol(rho))
    diag = flat(0, 0, 0), flat(1, 2, 0)  # a diagonal lag: Euclidean distance, isotropic
    d = np.hypot(13e3, 26e3)
    rho = np.exp(-p.sigma2 * d)
    assert _corr(w[:, diag[0], 0], w[:, diag[1], 0]) == pytest.approx(rho, abs=corr_tol(rho))
    for lev in (1, 3, 5):  # vertical lags
        i, j = flat(2, 1, 0), flat(2, 1, lev)
        dz = g.z_m[lev] - g.z_m[0]
        for c, s3 in ((0, p.sigma3), (2, p.sigma3z)):
            rho = np.exp(-s3 * dz)
            assert _corr(w[:, i, c], w[:, j, c]) == pytest.approx(rho, abs=corr_tol(rho))


@pytest.mark.slow
def test_components_are_uncorrelated(stat_grid):
    w = _draws(stat_grid, THESIS, N_DRAWS)
    for a, b in ((0, 1), (0, 2), (1, 2)):
        r = _corr(w[:, :, a], w[:, :, b])
        assert np.abs(r).max() < CORR_ATOL * 1.2  # max over 90 points: allow for the maximum
    i, j = 0, 7  # and across points
    assert abs(_corr(w[:, i, 0], w[:, j, 1])) < CORR_ATOL


@pytest.mark.slow
def test_time_lag_correlation_matches_exp_minus_sigma1_tau():
    """AR(1) recursion (2.13) through TruthWind, many realizations: corr = exp(-s1 tau)."""
    g = WindGrid.covering(0, 13e3, 0, 13e3)
    g = dataclasses.replace(g, p_pa=g.p_pa[16:18], z_m=g.z_m[16:18])
    p = StochasticParams()
    fh, fz = StochasticField.build_factors(g, p)
    lags = np.array([0, 20, 100, 200, 400])  # steps of 5 s: tau up to 2000 s
    n_real = 4000
    vals = np.empty((n_real, len(lags), 3))
    pos = np.array([[0.0, 0.0, g.z_m[0]]])
    for r in range(n_real):
        f = StochasticField(g, p, 5.0, np.random.default_rng([99, r]), factors=(fh, fz))
        tw = TruthWind(g, None, f)
        vals[r] = np.array([tw.sample(pos, 5.0 * k)[0] for k in lags])
    for k, lag in enumerate(lags[1:], start=1):
        for c, s1 in ((0, p.sigma1), (1, p.sigma1), (2, p.sigma1z)):
            expect = np.exp(-s1 * 5.0 * lag)
            tol = corr_tol(expect, n_real)
            assert _corr(vals[:, 0, c], vals[:, k, c]) == pytest.approx(expect, abs=tol)
    np.testing.assert_allclose(
        vals[:, -1].var(0)[:2], p.std_ms(g.z_m[0]) ** 2, rtol=5 * np.sqrt(2 / n_real)
    )


def test_interpolated_field_is_continuous_in_space_and_time(small_grid):
    g = small_grid
    f = StochasticField(g, THESIS, 5.0, np.random.default_rng(5))
    tw = TruthWind(g, None, f)
    s = np.linspace(-60e3, 60e3, 120001)  # 1 m apart, crossing many cells
    pos = np.column_stack([s, 0.3 * s, 5000.0 + 0.01 * s])
    w = tw.sample(pos, 3.0)
    step = np.abs(np.diff(w, axis=0)).max(axis=0)
    # Lipschitz bound: per-axis steepest cell slope times the per-axis step of the line
    grid_vals = f.values.reshape(g.nx, g.ny, g.nz, 3)
    dz_min = np.diff(g.z_m).min()
    slope = [
        np.abs(np.diff(grid_vals, axis=a)).max(axis=(0, 1, 2)) / h
        for a, h in ((0, 13e3), (1, 13e3), (2, dz_min))
    ]
    bound = slope[0] * 1.0 + slope[1] * 0.3 + slope[2] * 0.01  # the line moves (1, 0.3, 0.01) m
    assert np.all(step <= bound * (1 + 1e-9)), (step, bound)
    # across snapshot times (t = 5 s, 10 s): no jump
    a = tw.sample(pos[:5], 10.0 - 1e-9)
    b = tw.sample(pos[:5], 10.0 + 1e-9)
    np.testing.assert_allclose(a, b, atol=1e-8)


def test_truth_wind_refuses_to_go_back_in_time(small_grid):
    tw = TruthWind(
        small_grid, None, StochasticField(small_grid, THESIS, 5.0, np.random.default_rng(0))
    )
    tw.sample(np.zeros((1, 3)), 30.0)
    with pytest.raises(ValueError, match="before the oldest kept snapshot"):
        tw.sample(np.zeros((1, 3)), 10.0)


def _scenario(seed):
    sc = load_scenario(resolve_scenario_path("thesis-sim2"))
    return dataclasses.replace(sc, seed=seed)


def test_same_seed_same_field_bitwise_other_seed_differs():
    a, b, c = (build_truth_wind(_scenario(s)) for s in (7, 7, 8))
    np.testing.assert_array_equal(a.forecast.wind, b.forecast.wind)
    np.testing.assert_array_equal(a.field.values, b.field.values)
    for _ in range(3):
        np.testing.assert_array_equal(a.field.advance().values, b.field.advance().values)
    assert not np.array_equal(a.field.values, c.field.values)
    assert not np.array_equal(a.forecast.wind, c.forecast.wind)


def test_presets_select_the_parts():
    base = _scenario(7)
    calm = build_truth_wind(
        dataclasses.replace(base, wind=dataclasses.replace(base.wind, preset="calm"))
    )
    assert calm.forecast is None and calm.field is None
    np.testing.assert_array_equal(calm.sample(np.zeros((2, 3)), 5.0), 0.0)
    fo = build_truth_wind(
        dataclasses.replace(base, wind=dataclasses.replace(base.wind, preset="forecast-only"))
    )
    assert fo.field is None and fo.forecast is not None
    so = build_truth_wind(
        dataclasses.replace(base, wind=dataclasses.replace(base.wind, preset="stochastic-only"))
    )
    assert so.field is not None and np.all(so.forecast.wind == 0)


def test_the_forecast_spans_the_run_from_its_start_time():
    """A scenario whose first TW is at t0 = 5000 s: the forecast fields run from t0 to past
    t0 + duration (before, they ran from 0 and froze for the last t0 seconds), and the agents'
    forecast equals the truth wind's."""
    from fleet.world.wind.build import agent_forecast

    sc = load_scenario(resolve_scenario_path("thesis-sim2"))
    ac = sc.aircraft[0]
    tws = tuple(dataclasses.replace(w, t_s=w.t_s + 5000.0) for w in ac.tws)
    wind = dataclasses.replace(sc.wind, forecast_interval_s=600.0)
    late = dataclasses.replace(sc, aircraft=(dataclasses.replace(ac, tws=tws),), wind=wind)
    fc = build_truth_wind(late).forecast
    assert fc.times_s[0] == 5000.0 and fc.times_s[-1] >= 5000.0 + sc.duration_s
    np.testing.assert_array_equal(agent_forecast(late).times_s, fc.times_s)
    p = np.array([[0.0, 0.0, 5000.0]])
    assert not np.allclose(fc.sample(p, 5000.0 + 1500.0), fc.sample(p, 5000.0 + 1790.0))


def test_box_mean_of_the_forecast_equals_the_mean_of_its_samples():
    """Forecast.mean_times (one mean per forecast field, interpolated in time) against the mean
    of sample_times over the points, before, across and after the forecast times."""
    sc = load_scenario(resolve_scenario_path("thesis-sim2"))
    fc = build_truth_wind(sc).forecast
    pts = np.random.default_rng(0).uniform(-1, 1, (64, 3)) * [20e3, 10e3, 500] + [-5e4, -4e4, 6e3]
    for t0 in (-50.0, 0.0, 1234.5, 3599.0, 1e6):
        t = t0 + 2.0 * np.arange(20)
        np.testing.assert_allclose(
            fc.mean_times(pts, t), fc.sample_times(pts, t).mean(axis=1), atol=1e-12
        )


def test_box_means_of_many_sets_are_each_sets_own_bits():
    """Forecast.box_means of 40 point sets at once: each set's row is mean_times of that set
    alone, bit for bit, and a slice of the sets gives the same rows (a process averages all
    its agents' boxes in one call; workers 1 and 2 must fly the same bits)."""
    sc = load_scenario(resolve_scenario_path("thesis-sim2"))
    fc = build_truth_wind(sc).forecast
    rng = np.random.default_rng(1)
    pts = rng.uniform(-1, 1, (40, 64, 3)) * [20e3, 10e3, 500] + [-5e4, -4e4, 6e3]
    for t0 in (-50.0, 1234.5, 1e6):
        t = t0 + 2.0 * np.arange(20)
        every = fc.box_means(pts, t)
        assert every.shape == (40, 20, 3)
        for a in (0, 17, 39):
            np.testing.assert_array_equal(every[a], fc.mean_times(pts[a], t))
        np.testing.assert_array_equal(fc.box_means(pts[11:29], t), every[11:29])
        np.testing.assert_allclose(every[5], fc.sample_times(pts[5], t).mean(axis=1), atol=1e-12)


def test_the_agents_forecast_models_at_once_equal_each_agents_own():
    """agents.agent.forecast_models (one forecast call for a host's agents) against each
    agent's forecast_model, bit for bit; the box points against (5.4)'s rotation Rz(psi)
    Ry(gamma) of the unit box scaled by V, as a matrix product."""
    from agents.agent import _unit_box, box_points, forecast_models
    from fleet.run.agents import make_agent
    from fleet.scenario.planning import plan_aircraft
    from fleet.scenario.traffic import TrafficSpec, generate

    sc = parse_scenario(generate(TrafficSpec(6, 3)), "<traffic>")
    fc = build_truth_wind(sc).forecast
    agents = [make_agent(sc, ac, plan_aircraft(ac), fc.box_means) for ac in sc.aircraft]
    rng = np.random.default_rng(2)
    states = [np.array([*ac.initial.position_m, 230.0, rng.uniform(-3, 3),
                        rng.uniform(-0.05, 0.05), 6e4]) for ac in sc.aircraft]  # fmt: skip
    together = forecast_models(agents, states, 36.0)
    for ag, st, w in zip(agents, states, together, strict=True):
        np.testing.assert_array_equal(w, ag.forecast_model(st, 36.0))
    np.testing.assert_array_equal(forecast_models(agents[2:4], states[2:4], 36.0)[1], together[3])
    st = states[1]
    p = agents[1].p
    cp, sp, cg, sg = np.cos(st[4]), np.sin(st[4]), np.cos(st[5]), np.sin(st[5])
    rot = np.array([[cp * cg, -sp, -cp * sg], [sp * cg, cp, -sp * sg], [sg, 0.0, cg]])
    box = _unit_box(20, 2.0, p.gamma_min_rad, p.gamma_max_rad, 4)
    np.testing.assert_allclose(box_points(st[None], 20, 2.0, p.gamma_min_rad, p.gamma_max_rad)[0],
                               st[0:3] + (st[3] * box) @ rot.T, rtol=0, atol=1e-9)  # fmt: skip
    assert forecast_models([make_agent(sc, sc.aircraft[0], agents[0].plan, None)], states[:1],
                           0.0) == [None]  # fmt: skip


def test_agents_stepped_with_a_hosts_ahead_fly_their_own_bits():
    """steps_ahead (the RLS updates, then the forecast models and the AR models' Psi of a
    host's agents in one call each) then Agent.step with each one's Ahead: the same inputs and
    bounds, bit for bit, as twin agents stepping alone, over steps past the AR's start."""
    from agents.agent import steps_ahead
    from fleet.run.agents import make_agent
    from fleet.scenario.planning import plan_aircraft
    from fleet.scenario.traffic import TrafficSpec, generate

    sc = parse_scenario(generate(TrafficSpec(4, 5)), "<traffic>")
    fc = build_truth_wind(sc).forecast
    plans = [plan_aircraft(ac) for ac in sc.aircraft]
    hosted, alone = ([make_agent(sc, ac, pl, fc.box_means) for ac, pl in
                      zip(sc.aircraft, plans, strict=True)] for _ in range(2))  # fmt: skip
    states = [np.array([*ac.initial.position_m, ac.speed_ms, 0.3 * i, 0.0, ac.params.mass_kg])
              for i, ac in enumerate(sc.aircraft)]  # fmt: skip
    used_psi = 0
    for k in range(8):
        t = 2.0 * k
        made = steps_ahead(hosted, states, t)
        used_psi += sum(a.psi is not None for a in made)
        for ag, twin, st, a in zip(hosted, alone, states, made, strict=True):
            got, want = ag.step(t, st, ahead=a), twin.step(t, st)
            np.testing.assert_array_equal(got.mpc.u, want.mpc.u)
            np.testing.assert_array_equal(got.mpc.h, want.mpc.h)
        for st in states:  # straight on, with a little wind in the reconstructions
            st[0:3] += 2.0 * st[3] * np.array([np.cos(st[4]), np.sin(st[4]), 0.0]) + 0.7 * k
    assert used_psi > 0  # the AR models were identified and their Psi made ahead


def _two_truths(g, step_s=3.7):
    """Two identical truth winds (forecast with several times, stochastic field)."""
    jet = JetParams.random(np.random.default_rng(3))
    out = []
    for _ in range(2):
        fc = synthetic_forecast(g, np.array([0.0, 40.0, 80.0]), jet)
        out.append(TruthWind(g, fc, StochasticField(g, THESIS, step_s, np.random.default_rng(4))))
    return out


def test_the_point_sampler_is_the_grid_interpolation_to_1e_12(small_grid):
    """sample_point (a few points, Python floats, one table of the four parts) against
    sample_parts (numpy, each part interpolated on its own), at times across forecast times
    (40 s) and field snapshots (3.7 s apart, hit exactly too), also outside the grid."""
    a, b = _two_truths(small_grid)
    rng = np.random.default_rng(9)
    times = np.sort(np.concatenate([rng.uniform(0.0, 100.0, 60), [0.0, 3.7, 7.4, 40.0, 80.0]]))
    worst = 0.0
    for t in times:
        pos = rng.uniform([-130e3, -130e3, -500.0], [130e3, 130e3, 17000.0], (3, 3))
        want = sum(a.sample_parts(pos, float(t)))
        got = np.array([b.sample_point(*p, float(t)) for p in pos.tolist()])
        worst = max(worst, float(np.abs(got - want).max()))
        np.testing.assert_array_equal(b.sample(pos, float(t)), got)  # sample: the same path
    assert worst < 1e-12  # another summation order: equal to rounding


def test_the_point_weights_are_the_vectorized_ones_bit_for_bit(small_grid):
    g = small_grid
    rng = np.random.default_rng(2)
    pos = rng.uniform([-130e3, -130e3, -500.0], [130e3, 130e3, 17000.0], (500, 3))
    pos[:5, 2] = g.z_m[[0, 3, 10, -1, -2]]  # on levels
    idx, w = g.weights(pos)
    for k, p in enumerate(pos.tolist()):
        base, wk = g.cell(*p)
        np.testing.assert_array_equal(base + g.corner_offsets, idx[k])
        np.testing.assert_array_equal(wk, w[k])
