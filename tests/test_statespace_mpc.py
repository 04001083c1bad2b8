"""The scenario programs in state-space form (agents.statespace_mpc) against the condensed
reference (agents.mpc), and the drift bound of the held original inputs (agents.hold_margin)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from agents import statespace_mpc as ssm
from agents.constraints import alpha_range, step_limits
from agents.hold_margin import hold_margin
from agents.linearization import inverse
from agents.models import linear_state, rhs
from agents.mpc import BALL_FAN_RAD, ComponentwiseMPC, TwoNormMPC
from agents.params import preset
from agents.sparse_pattern import SparsePattern
from fleet.analysis.summary import summary
from fleet.run.session import run_single
from fleet.scenario import load_scenario, parse_scenario, resolve_scenario_path

# --- recorded steps --------------------------------------------------------------------------


def record(name: str, steps: int, program: str | None = None) -> tuple[object, list[tuple]]:
    """The inputs of every MPC solve of a closed-loop run (state-space form)."""
    sc = load_scenario(resolve_scenario_path(name))
    if program is not None:
        ac = sc.aircraft[0]
        ac = dataclasses.replace(ac, controller=dataclasses.replace(ac.controller, program=program))
        sc = dataclasses.replace(sc, aircraft=(ac,))
    calls: list[tuple] = []
    real = {c: c.solve for c in (ssm.StateSpaceComponentwiseMPC, ssm.StateSpaceTwoNormMPC)}

    def spy(cls):  # noqa: ANN001, ANN202
        def solve(self, state, ref_pos, ref_psi, wind, wind_rest=None):  # noqa: ANN001, ANN202
            seed = None if self._seed_u is None else self._seed_u.copy()
            calls.append((state.copy(), ref_pos.copy(), ref_psi.copy(), wind.copy(),
                          None if wind_rest is None else wind_rest.copy(), seed))  # fmt: skip
            return real[cls](self, state, ref_pos, ref_psi, wind, wind_rest)

        return solve

    mp = pytest.MonkeyPatch()
    try:
        for cls in real:
            mp.setattr(cls, "solve", spy(cls))
        run_single(sc, steps=steps)
    finally:
        mp.undo()
    return sc.aircraft[0], calls


def compare(ac, calls, first_bound_only: bool = False) -> tuple[float, float]:  # noqa: ANN001
    """max over the steps of the relative errors |du_0| / |u_0| and |dh| / |h| (Euclidean
    norms: u_0 (3,), the bounds of the whole horizon (M, 3) or (M,), or with
    ``first_bound_only`` those of step 1), condensed vs state-space on identical inputs (the
    same seed cuts of the Vmax ball)."""
    c, p = ac.controller, ac.params
    two = c.program in ("two-norm", "multi-chance")
    ref_cls, ss_cls = (
        (TwoNormMPC, ssm.StateSpaceTwoNormMPC)
        if two
        else (ComponentwiseMPC, ssm.StateSpaceComponentwiseMPC)
    )
    a, b = ref_cls(p, c.horizon, c.ts_s), ss_cls(p, c.horizon, c.ts_s)
    du, dh = 0.0, 0.0
    for state, ref, psi, wind, rest, seed in calls:
        a._seed_u = None if seed is None else seed.copy()
        b._seed_u = None if seed is None else seed.copy()
        ra, rb = a.solve(state, ref, psi, wind, rest), b.solve(state, ref, psi, wind, rest)
        assert ra.status == rb.status == "solved", (ra.status, rb.status)
        du = max(du, np.linalg.norm(ra.u[0] - rb.u[0]) / max(np.linalg.norm(ra.u[0]), 1e-12))
        ha, hb = (ra.h[:1], rb.h[:1]) if first_bound_only else (ra.h, rb.h)
        dh = max(dh, float(np.linalg.norm(ha - hb) / np.linalg.norm(ha)))
    return du, dh


@pytest.mark.parametrize(
    ("name", "program"),
    [("thesis-sim2", None), ("thesis-sim1", None)],
)
def test_both_forms_give_the_same_u0_and_bounds_over_200_recorded_steps(name, program):
    """The contract: on the same inputs, u_0 and the bounds h agree to 1e-6 relative over 200
    recorded steps (measured: Sim 2 5e-11 / 2e-8, Sim 1 5e-7 / 4e-9). Element by element the
    worst bound is 1.1e-6 apart (Sim 2, step 82: 36 Vmax cuts, near-parallel at its last seven
    steps, leave the vertical bound of step 6 determined to that; the solver, not the form)."""
    ac, calls = record(name, 200, program)
    assert len(calls) == 200
    du, dh = compare(ac, calls)
    assert du <= 1e-6 and dh <= 1e-6, (du, dh)


def test_the_fanned_seed_cuts_keep_the_solution_within_the_inset_and_save_rounds():
    """The seed's cuts fanned out +-BALL_FAN_RAD about the vertical (agents.mpc): tangent
    planes of the ball of radius (1 - BALL_INSET) Vmax, as the seed's own cut, so the optimum
    moves only within that band. On 120 recorded Sim 2 steps, against the seed's cuts alone
    (measured: u_0 within 1.6e-5 relative, the bounds within 9.2e-4 of the largest, i.e. 5 cm
    on 50 m, at the far steps), in both forms, on fewer piqp iterations (2390 against 2534 in
    the state-space form)."""
    ac, calls = record("thesis-sim2", 120)
    c, p = ac.controller, ac.params
    for cls in (ssm.StateSpaceComponentwiseMPC, ComponentwiseMPC):
        fan, alone = cls(p, c.horizon, c.ts_s), cls(p, c.horizon, c.ts_s)
        assert fan.ball_rule.fan == BALL_FAN_RAD > 0.0
        alone.ball_rule = dataclasses.replace(fan.ball_rule, fan=0.0)
        its, du, dh = np.zeros(2), 0.0, 0.0
        for state, ref, psi, wind, rest, seed in calls:
            got = []
            for j, mpc in enumerate((fan, alone)):
                mpc._seed_u = None if seed is None else seed.copy()
                got.append(mpc.solve(state, ref, psi, wind, rest))
                its[j] += got[-1].iterations
            a, b = got
            assert a.status == b.status == "solved"
            du = max(du, np.linalg.norm(a.u[0] - b.u[0]) / max(np.linalg.norm(b.u[0]), 1e-12))
            dh = max(dh, float(np.abs(a.h - b.h).max() / np.abs(b.h).max()))
        assert du <= 1e-4 and dh <= 2e-3, (cls.__name__, du, dh)
        assert its[0] < 0.97 * its[1], (cls.__name__, its)


OTHER_PROGRAMS = [
    ("thesis-sim2", "componentwise-multi-chance"),
    ("thesis-sim1", "multi-chance"),
    ("thesis-sim3", None),  # the no-wind program
]


def check_other(name: str, program: str | None, steps: int) -> None:
    """As the contract, for the multi-chance (5.27)/(5.20) and no-wind programs. The no-wind
    program's bounds are the nominal |errors| of a plan that can meet its reference: at its
    optimum both rows of a bound are active (a kink), and there the far steps' inputs are
    determined only to the solver's tolerance (Sim 3, step 70: the same cut sets in both
    forms, u_0 2e-10 apart, the far inputs 1.4e-3 m/s^2, the bounds 1.2e-5 relative). Its
    first-step bound, fixed by u_0, is compared."""
    ac, calls = record(name, steps, program)
    du, dh = compare(ac, calls, first_bound_only=ac.controller.program == "no-wind")
    assert du <= 1e-6 and dh <= 1e-6, (du, dh)


@pytest.mark.parametrize(("name", "program"), OTHER_PROGRAMS)
def test_both_forms_agree_on_the_other_programs(name, program):
    check_other(name, program, 40)


@pytest.mark.slow
@pytest.mark.parametrize(("name", "program"), OTHER_PROGRAMS)
def test_both_forms_agree_on_the_other_programs_over_200_steps(name, program):
    check_other(name, program, 200)


# --- the fixed pattern --------------------------------------------------------------------------


def test_pattern_index_map_writes_every_entry_once():
    pat = SparsePattern(4, 3)
    a = pat.add([[0, 1], [2, 3]], [[0, 2], [1, 0]])
    b = pat.add([0, 3], [1, 2])
    m = pat.build()
    assert m.nnz == 6 and m.has_sorted_indices
    pat.data[pat.index[a]] = [[1.0, 2.0], [3.0, 4.0]]
    pat.data[pat.index[b]] = [5.0, 6.0]
    np.testing.assert_array_equal(m.toarray(), [[1, 5, 0], [0, 0, 2], [0, 3, 0], [4, 0, 6]])
    pat.data[pat.index[a]] = 0.0  # structural zeros stay stored
    assert pat.matrix.nnz == 6
    with pytest.raises(ValueError, match="twice"):
        dup = SparsePattern(2, 2)
        dup.add([0, 0], [1, 1])
        dup.build()


def test_the_pattern_never_changes_and_cut_slots_grow_when_needed():
    """One setup for many steps; a step needing more Vmax cuts than its slots grows them and
    sets up again; the values stay those of the step."""
    p = preset("thesis-sim2")
    mpc = ssm.StateSpaceComponentwiseMPC(p, 20, 2.0)
    mpc.slots["ball"] = ssm.CutSlots(20, 1)  # one slot per step: forces a growth
    mpc._build()
    st = np.array([0.0, 0.0, 6000.0, p.v_max_ms - 0.5, 0.0, 0.0, 150e3])
    t = 2.0 * np.arange(1, 21)
    ref = np.column_stack([(p.v_max_ms + 30) * t, 3000 * np.sin(t / 20), 6000 + 0 * t])
    psi = np.arctan2(np.gradient(ref[:, 1]), np.gradient(ref[:, 0]))
    wind = np.zeros((1, 20, 3))
    nnz = mpc._pat_g.matrix.nnz
    res = mpc.solve(st, ref, psi, wind)
    assert res.status == "solved" and res.cuts > 0
    assert mpc.slots["ball"].k > 1 and mpc.setups >= 2  # grown, set up again
    v = mpc.velocities(st, res.u.ravel())
    assert np.all(np.linalg.norm(v, axis=1) <= p.v_max_ms * (1 + 1e-6))
    assert np.linalg.norm(v[0]) <= p.v_max_ms * (1 + 1e-9)
    setups, nnz = mpc.setups, mpc._pat_g.matrix.nnz
    for _ in range(5):  # steps that fit the slots: updates only, the same result
        mpc._seed_u = None  # the same inputs as the first solve (no seed cuts)
        again = mpc.solve(st, ref, psi, wind)
        np.testing.assert_allclose(again.u, res.u, rtol=1e-6, atol=1e-9)
    assert mpc.setups == setups and mpc._pat_g.matrix.nnz == nnz
    ref_res = ComponentwiseMPC(p, 20, 2.0).solve(st, ref, psi, wind)
    np.testing.assert_allclose(res.u[0], ref_res.u[0], rtol=1e-6)


def test_a_failed_solve_is_retried_once_on_another_backend(monkeypatch):
    """A non-solved status sets up a fresh solver on the other KKT backend before the agent's
    fallback; the retry is counted and reported."""
    p = preset("thesis-sim2")
    mpc = ssm.StateSpaceComponentwiseMPC(p, 20, 2.0)
    st = np.array([0.0, 0.0, 6000.0, 236.0, 0.3, 0.0, 150e3])
    t = 2.0 * np.arange(1, 21)
    ref = np.column_stack([236 * np.cos(0.3) * t, 236 * np.sin(0.3) * t, 6000 + 0 * t])
    wind = np.random.default_rng(0).normal(0, 1.0, (59, 20, 3))
    mpc.solve(st, ref, np.full(20, 0.3), wind)  # set up on the default backend
    kkts = []
    real_solver = ssm._solver

    class Stuck:
        """The first backend's solver, stopping at max_iter."""

        def __init__(self, inner) -> None:  # noqa: ANN001
            self.inner = inner

        def __getattr__(self, name):  # noqa: ANN001, ANN204
            return getattr(self.inner, name)

        def solve(self):  # noqa: ANN202
            self.inner.solve()
            return ssm.piqp.PIQP_MAX_ITER_REACHED

    def solver(kkt, settings):  # noqa: ANN001, ANN202
        kkts.append(kkt)
        s = real_solver(kkt, settings)
        return Stuck(s) if kkt == ssm.DEFAULT_KKT else s

    monkeypatch.setattr(ssm, "_solver", solver)
    mpc._solver = None  # the next solve sets up (on the stuck default backend)
    res = mpc.solve(st, ref, np.full(20, 0.3), wind)
    assert res.status == "solved" and res.extra["retries"] == 1 and mpc.retries == 1
    assert kkts == [ssm.DEFAULT_KKT, ssm.RETRY_KKT[ssm.DEFAULT_KKT]]
    assert "MAX_ITER" in mpc.retry_reason
    np.testing.assert_allclose(res.u[0], ComponentwiseMPC(p, 20, 2.0).solve(
        st, ref, np.full(20, 0.3), wind).u[0], rtol=1e-6)  # fmt: skip


# --- the hold of the original inputs ----------------------------------------------------------


def held_flight(state, inputs, p, ts, n=200):  # noqa: ANN001, ANN201
    """The plant (2.2)/(2.3) under constant inputs over ts (RK4, n sub-steps, no wind); for the
    simple model the path angle ramps at the held rate from the commanded one."""
    s = state.copy()
    if p.model == "simple":
        s[5] = inputs[2]
    h = ts / n
    for _ in range(n):
        k1 = rhs(s, inputs, np.zeros(3), p)
        k2 = rhs(s + 0.5 * h * k1, inputs, np.zeros(3), p)
        k3 = rhs(s + 0.5 * h * k2, inputs, np.zeros(3), p)
        k4 = rhs(s + h * k3, inputs, np.zeros(3), p)
        s = s + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return s


@pytest.mark.parametrize(("name", "ts"), [("thesis-sim2", 2.0), ("thesis-sim1", 5.0)])
def test_the_hold_margin_bounds_the_drift_of_held_inputs(name, ts):
    """For random states and u_0 on the corners of the rows' box (|tau| = aL, |u3| = aZ, the
    bank limit), the held inputs end within dV of d.v_1 in speed and within dx6 of x6_1: the
    bound of agents.hold_margin holds, and it is not loose by more than 30x."""
    p = preset(name)
    rng = np.random.default_rng(3)
    worst_v, worst_6 = 0.0, 0.0
    for _ in range(60):
        v = rng.uniform(p.v_min_ms, p.v_max_ms)
        gam = rng.uniform(p.gamma_min_rad, p.gamma_max_rad)
        st = np.array([0, 0, rng.uniform(1000, 11000), v, rng.uniform(0, 6.3), gam, 1.4e5])
        a = alpha_range(st, p) if p.model == "complex" else (0.0, 0.0)
        hm = hold_margin(st, p, ts, *a, w_z_max=0.0)
        lim = step_limits(st, p, 1, ts)
        d, lat, up = lim.d, lim.lat, np.cross(lim.d, lim.lat)
        for tau in (-p.a_l_ms2, p.a_l_ms2):
            for u3 in (-p.a_z_ms2, p.a_z_ms2):
                for a_lat in (-0.9, 0.0, 0.9):
                    a_lat *= 9.81 * np.tan(p.phi_max_rad) * np.cos(gam)
                    c = (u3 - tau * d[2] - a_lat * lat[2]) / up[2]
                    u = tau * d + a_lat * lat + c * up
                    inv = inverse(st[None], u[None], p)
                    if not inv.valid[0]:
                        continue
                    end = held_flight(st, inv.inputs[0], p, ts)
                    v1 = linear_state(st)[3:6] + ts * u
                    dv = abs(end[3] - d @ v1)
                    d6 = abs(linear_state(end)[5] - v1[2])
                    assert dv <= hm.dv and d6 <= hm.dx6, (dv, hm.dv, d6, hm.dx6)
                    worst_v, worst_6 = max(worst_v, dv / hm.dv), max(worst_6, d6 / hm.dx6)
    assert worst_v > 1 / 30 and worst_6 > 1 / 30, (worst_v, worst_6)


SATURATING = """
[scenario]
name = "saturating"
seed = 3
duration_s = {duration}
origin = {{ lat_deg = 45.46, lon_deg = 9.19, alt_m = 0.0 }}

[wind]
preset = "thesis"
jet_speed_kmh = 200
jet_direction_deg = {jet_deg}

[world]
hold = "{hold}"

[[aircraft]]
id = "AC1"
model = "complex"
params = "thesis-sim2"
speed_kmh = {speed}
initial = {{ x_km = 0, y_km = 0, z_km = 6, vx_kmh = {v0}, vy_kmh = 0, vz_kmh = 0 }}
tws = [
    {{ x_km = 0, y_km = 0, z_km = 6, t_s = 0 }},
    {{ x_km = {x1}, y_km = 0, z_km = 6.5, t_s = {t1} }},
    {{ x_km = {x2}, y_km = 0, z_km = 6, t_s = {duration} }},
]

[aircraft.controller]
Ts_s = 2
horizon = 20
program = "componentwise"
scenarios = "receding"
"""


@pytest.mark.parametrize("hold", ["inputs", "linearized"])
@pytest.mark.parametrize(
    ("case", "speed", "jet_deg"),
    [("vmax", 900, 180), ("vmin", 660, 0)],  # a headwind / a tailwind of ~100 km/h
)
def test_limits_hold_in_closed_loop_when_the_reference_saturates_vmax_or_vmin(
    hold, case, speed, jet_deg
):
    """References that need a TAS above Vmax (into the jet) or below Vmin (with it), and a
    climb and a descent: under both world holds every limit ratio stays <= 1 + 1e-9 and the
    aircraft does saturate the speed limit it is pushed against."""
    v = speed / 3.6
    t1, duration = 160, 320
    v0 = 880 if case == "vmax" else 680  # air speed at the start, within the limits
    text = SATURATING.format(hold=hold, speed=speed, v0=v0, jet_deg=jet_deg, duration=duration,
                             t1=t1, x1=v * t1 / 1000, x2=v * duration / 1000)  # fmt: skip
    sc = parse_scenario(text, "saturating.toml")
    rec = run_single(sc, steps=140)
    s = summary(sc, rec)["aircraft"][0]
    assert s["fallbacks"] == 0
    assert max(s["limit_ratio_max"].values()) <= 1 + 1e-9, s["limit_ratio_max"]
    tas = rec.states[:, 3] * 3.6
    p = sc.aircraft[0].params
    if case == "vmax":
        assert tas.max() > p.v_max_ms * 3.6 - 1.0  # within 1 km/h of Vmax: saturated
    else:
        assert tas.min() < p.v_min_ms * 3.6 + 1.0
