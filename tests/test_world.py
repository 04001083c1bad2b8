"""The world: RK4 plants under the truth wind, u = 0 flight (Sec. 3.4), determinism."""

import dataclasses

import numpy as np
import pytest

from agents import linearization as fl
from agents.limits import Limits
from agents.models import GAMMA, MASS, PSI, V
from agents.params import preset
from fleet.scenario import load_scenario, resolve_scenario_path
from fleet.world.plant import World, world_from_scenario
from fleet.world.wind.forecast import Forecast
from fleet.world.wind.truth import TruthWind
from tests.conftest import level_state

TS = 2.0
PRESETS = ["thesis-sim1", "thesis-sim2"]


def gammas(p):
    return [p.gamma_min_rad, 0.0, p.gamma_max_rad]


@pytest.mark.parametrize("name", PRESETS)
@pytest.mark.parametrize("which", ["min", "level", "max"])
def test_u_zero_linearized_flies_straight_at_constant_tas_heading_path_angle(name, which, calm):
    """u = 0 with the continuous FL inner loop: V, psi, gamma constant, the track a straight
    line, the inputs inside their limits at every step (Sec. 3.4), for 200 s."""
    p = preset(name)
    gam = dict(zip(["min", "level", "max"], gammas(p), strict=True))[which]
    s0 = level_state(gamma=gam)
    w = World([p], s0, calm)
    states, inputs = [w.state[0].copy()], []
    for _ in range(100):
        inputs.append(w.fl_inputs(w.state, np.zeros((1, 3)))[0])
        states.append(w.step_linearized(np.zeros((1, 3)), TS)[0].copy())
    st, ins = np.array(states), np.array(inputs)
    np.testing.assert_allclose(st[:, V], s0[0, V], rtol=1e-12)
    np.testing.assert_allclose(st[:, PSI], s0[0, PSI], rtol=1e-12)
    np.testing.assert_allclose(st[:, GAMMA], gam, atol=1e-13)
    t = TS * np.arange(len(st))
    vel = s0[0, V] * np.array([np.cos(0.7) * np.cos(gam), np.sin(0.7) * np.cos(gam), np.sin(gam)])
    np.testing.assert_allclose(st[:, 0:3], s0[0, 0:3] + t[:, None] * vel, atol=1e-6)
    assert np.all(np.diff(st[:, MASS]) < 0)  # fuel is burnt
    np.testing.assert_allclose(ins[:, 1], 0.0, atol=1e-14)  # wings level
    assert Limits(p).satisfied(st[:-1], ins), Limits(p).report(st[:-1], ins)
    if which == "level":  # constant inputs up to the fuel burnt (0.1 % of thrust in 200 s)
        assert np.ptp(ins[:, 0]) / ins[0, 0] < 2e-3
        assert np.ptp(ins[:, 2]) < 1e-4


@pytest.mark.parametrize("name", PRESETS)
def test_u_zero_held_inputs_keep_tas_heading_path_angle(name, calm):
    """Zero-order hold of the FL(u = 0) inputs: heading exactly constant; TAS and path angle
    drift only by the within-step change of air density and mass (first order in Ts)."""
    p = preset(name)
    for gam in gammas(p):
        w = World([p], level_state(gamma=gam), calm)
        for _ in range(150):
            inp = fl.inverse(w.state, np.zeros((1, 3)), p).inputs
            assert Limits(p).satisfied(w.state, inp)
            before = w.state.copy()
            after = w.step(inp, TS)
            assert after[0, PSI] == before[0, PSI]
            assert abs(after[0, V] - before[0, V]) < 1e-2  # m/s per step
            assert abs(after[0, GAMMA] - before[0, GAMMA]) < 2e-4  # rad per step
        level_drift = abs(w.state[0, V] - 230.0)
        # climbing/descending: density changes within each held step (~4e-3 m/s per step);
        # level: mass loss only
        assert level_drift < (1.0 if gam else 1e-2)


def test_mass_burn_and_rk4_against_fine_reference(calm):
    """Mass: m' = -eta T exactly linear under held T. State: RK4 with 10 sub-steps agrees with a
    tight-tolerance ODE solution of the same right-hand side to < 1e-6 m."""
    from scipy.integrate import solve_ivp

    from agents.models import rhs

    p = preset("thesis-sim2")
    s0 = level_state(gamma=0.02)
    inp = np.array([[120e3, 0.3, 0.02, 0.0]])
    w = World([p], s0, calm)
    out = w.step(inp, TS)
    assert out[0, MASS] == pytest.approx(150e3 - p.eta_kg_per_ns * 120e3 * TS, rel=1e-13)
    ref = solve_ivp(
        lambda t, y: rhs(y[None, :], inp, np.zeros((1, 3)), p)[0],
        (0, TS),
        s0[0],
        rtol=1e-12,
        atol=1e-9,
        method="DOP853",
    )
    np.testing.assert_allclose(out[0, 0:3], ref.y[0:3, -1], atol=1e-6)
    np.testing.assert_allclose(out[0, 3:6], ref.y[3:6, -1], rtol=1e-8)


def test_uniform_wind_displaces_position_only(small_grid):
    p = preset("thesis-sim2")
    n = small_grid.n_points
    wind = np.tile([10.0, -5.0, 0.0], (n, 1))[None]
    temp = np.full((1, n), 250.0)
    fc = Forecast(small_grid, np.zeros(1), wind, np.zeros((1, n)), temperature_k=temp)
    s0 = level_state()
    inp = fl.inverse(s0, np.zeros((1, 3)), p).inputs
    calm_w = World([p], s0, TruthWind(small_grid, None, None))
    windy = World([p], s0, TruthWind(small_grid, fc, None))
    a, b = calm_w.step(inp, 10.0), windy.step(inp, 10.0)
    np.testing.assert_allclose(b[0, 0:3] - a[0, 0:3], [100.0, -50.0, 0.0], atol=1e-9)
    np.testing.assert_array_equal(b[0, 3:], a[0, 3:])


def test_mixed_fleet_is_vectorized_per_model(calm):
    ps = [preset("thesis-sim1"), preset("thesis-sim2"), preset("thesis-sim2")]
    s0 = np.repeat(level_state(), 3, axis=0)
    s0[:, 1] = [0.0, 5e3, 10e3]
    w = World(ps, s0, calm)
    u = np.array([[0.1, 0.2, 0.0], [0.0, -0.3, 0.1], [0.0, 0.0, 0.0]])
    inp = w.fl_inputs(w.state, u)
    out = w.step(inp, TS)
    for i, p in enumerate(ps):  # same as flying each alone
        alone = World([p], s0[i : i + 1], calm).step(inp[i : i + 1], TS)
        np.testing.assert_array_equal(out[i], alone[0])


def test_bad_commands_are_rejected(calm):
    w = World([preset("thesis-sim2")], level_state(), calm)
    with pytest.raises(ValueError, match="commands must be"):
        w.step(np.zeros((2, 4)), TS)
    with pytest.raises(ValueError, match="finite"):
        w.step(np.full((1, 4), np.nan), TS)
    with pytest.raises(ValueError, match="dt must be positive"):
        w.step(np.zeros((1, 4)), 0.0)
    with pytest.raises(ValueError, match="substeps"):
        World([preset("thesis-sim2")], level_state(), calm, substeps=5)


def _fly(seed: int) -> np.ndarray:
    sc = load_scenario(resolve_scenario_path("thesis-sim2"))
    sc = type(sc)(**{**sc.__dict__, "seed": seed})
    w = world_from_scenario(sc)
    p = sc.aircraft[0].params
    traj = [w.state.copy()]
    for _ in range(20):
        inp = fl.inverse(w.state, np.zeros((1, 3)), p).inputs
        traj.append(w.step(inp, sc.aircraft[0].controller.ts_s))
    return np.array(traj)


def test_same_seed_same_trajectory_bitwise_other_seed_differs():
    a, b, c = _fly(7), _fly(7), _fly(8)
    np.testing.assert_array_equal(a, b)
    assert np.max(np.abs(a[-1, :, 0:3] - c[-1, :, 0:3])) > 1.0


def test_advance_dispatches_on_the_hold_mode(calm):
    p = preset("thesis-sim2")
    a = World([p], level_state(), calm, hold="inputs")
    b = World([p], level_state(), TruthWind(calm.grid, None, None), hold="linearized")
    u = np.array([[0.2, -0.1, 0.05]])
    a.advance(a.fl_inputs(a.state, u), TS)
    b.advance(u, TS)
    np.testing.assert_allclose(a.state[:, 0:3], b.state[:, 0:3], atol=0.05)  # same to O(Ts^3)
    assert not np.array_equal(a.state, b.state)
    with pytest.raises(ValueError, match="hold"):
        World([p], level_state(), calm, hold="foh")


def test_inputs_outside_the_model_domain_are_rejected(calm):
    w = World([preset("thesis-sim2")], level_state(), calm)
    with pytest.raises(ValueError, match="aircraft 0: inputs outside the model domain"):
        w.step(np.array([[-1000.0, 0.0, 0.0, 0.0]]), TS)
    with pytest.raises(ValueError, match="outside the model domain"):
        w.step(np.array([[1e5, 0.0, 1.6, 0.0]]), TS)
    assert w.time_s == 0.0  # nothing was integrated


def test_a_ground_frame_initial_velocity_starts_the_aircraft_on_its_reference():
    """thesis-sim2 gives x0's velocity (600, 600, 0) km/h in the ground frame: the world starts
    with air velocity + truth wind = that velocity, at the start time, to rounding."""
    from agents.models import linear_state

    sc = load_scenario(resolve_scenario_path("thesis-sim2"))
    ac = sc.aircraft[0]
    assert ac.initial.frame == "ground"
    for shift in (0.0, 1000.0):  # the world's clock and the subtracted wind are at TW 1's time
        tws = tuple(dataclasses.replace(w, t_s=w.t_s + shift) for w in ac.tws)
        late = dataclasses.replace(sc, aircraft=(dataclasses.replace(ac, tws=tws),))
        world = world_from_scenario(late)
        assert world.time_s == shift
        air = linear_state(world.state)[0, 3:6]
        ground = air + world.wind_at_aircraft()[0]
        np.testing.assert_allclose(ground, np.array(ac.initial.velocity_ms), atol=1e-9)
        assert np.linalg.norm(world.wind_at_aircraft()[0]) > 5.0  # the wind is subtracted
    world = world_from_scenario(sc)
    air_sc = dataclasses.replace(
        sc,
        aircraft=(dataclasses.replace(ac, initial=dataclasses.replace(ac.initial, frame="air")),),
    )
    np.testing.assert_allclose(
        linear_state(world_from_scenario(air_sc).state)[0, 3:6], ac.initial.velocity_ms, atol=1e-9
    )


def test_a_ground_velocity_needing_a_tas_above_vmax_is_refused_by_name(tmp_path):
    """Into the wind at Vmax - 1 km/h ground speed: TAS > Vmax. fleet run exits 2 naming the
    file and the field, before anything is flown."""
    from click.testing import CliRunner

    from fleet.cli import main
    from fleet.world.wind.build import build_truth_wind

    path = resolve_scenario_path("thesis-sim2")
    sc = load_scenario(path)
    w = build_truth_wind(sc).sample(np.array([[-60e3, -60e3, 6e3]]), 0.0)[0]
    v = -w[:2] / np.linalg.norm(w[:2]) * (909.0 / 3.6)  # ground speed 909 km/h, into the wind
    text = path.read_text().replace(
        "vx_kmh = 600, vy_kmh = 600,", f"vx_kmh = {v[0] * 3.6:.6f}, vy_kmh = {v[1] * 3.6:.6f},"
    )
    bad = tmp_path / "into-the-wind.toml"
    bad.write_text(text)
    r = CliRunner().invoke(main, ["run", str(bad), "--steps", "2", "--out", str(tmp_path / "o")])
    assert r.exit_code == 2, r.output
    assert str(bad) in r.stderr and "aircraft[0].initial.velocity_frame" in r.stderr
    assert "outside [Vmin, Vmax]" in r.stderr


def test_a_small_fleets_scalar_step_is_the_vectorized_one(monkeypatch):
    """World.step_linearized for a few aircraft (Python floats: the RK4 through
    TruthWind.sample_point, the inverse FL by agents.linearization.inverse_one) against the
    numpy path, under a forecast plus a field whose snapshots (3.7 s) fall inside sub-steps,
    3 aircraft, 40 steps."""
    import fleet.world.plant as plant
    from fleet.world.wind.forecast import JetParams, synthetic_forecast
    from fleet.world.wind.grid import WindGrid
    from fleet.world.wind.stochastic import THESIS, StochasticField

    g = WindGrid.covering(-100e3, 100e3, -100e3, 100e3)
    p = preset("thesis-sim2")
    s0 = np.repeat(level_state(), 3, axis=0)
    s0[:, 1] = [0.0, 20e3, -20e3]
    s0[:, 4] = [0.3, 1.5, 3.0]

    def world() -> World:
        fc = synthetic_forecast(g, np.array([0.0, 50.0, 100.0]), JetParams(core_speed_ms=30.0))
        f = StochasticField(g, THESIS, 3.7, np.random.default_rng(4))
        return World([p] * 3, s0, TruthWind(g, fc, f), hold="linearized")

    u = np.array([[0.2, -0.1, 0.05], [0.0, 0.3, -0.02], [-0.1, 0.0, 0.0]])
    scalar, vec = world(), world()
    for _ in range(40):
        a = scalar.advance(u, TS)
        with monkeypatch.context() as m:
            m.setattr(plant, "FEW_AIRCRAFT", 0)
            b = vec.advance(u, TS)
        np.testing.assert_allclose(a[:, 0:3], b[:, 0:3], rtol=0, atol=1e-8)
        np.testing.assert_allclose(a[:, 3:6], b[:, 3:6], rtol=1e-12)
        np.testing.assert_allclose(a[:, 6], b[:, 6], rtol=1e-12)
    assert not np.array_equal(a[:, 0:3], s0[:, 0:3])
