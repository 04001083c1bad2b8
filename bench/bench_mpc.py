"""Scenario MPC: the Sim 2 agent step in state-space form against the condensed reference in
the same run, the MPC solve against piqp's own solve time, the same problems in cvxpy +
Clarabel, and the Sim 1 2-norm step (N = 876)."""

from __future__ import annotations

import functools
import time
import warnings

import numpy as np

from agents import agent as agent_mod
from agents import statespace_mpc
from bench.common import row
from fleet.run import agents as agent_setup
from fleet.run.session import run_single
from fleet.scenario import load_scenario, resolve_scenario_path


def timed_agent_steps(scenario, formulation: str) -> tuple[np.ndarray, list]:  # noqa: ANN001
    """Wall time of every Agent.step of a whole run (and the MPC results), in one form."""
    step_s: list[float] = []
    results: list = []
    plain = agent_mod.Agent.step

    def timed(self, t, state):  # noqa: ANN001, ANN202
        t1 = time.perf_counter()
        out = plain(self, t, state)
        step_s.append(time.perf_counter() - t1)
        results.append(out.mpc)
        return out

    agent_mod.Agent.step = timed
    real_agent = agent_setup.Agent
    agent_setup.Agent = functools.partial(real_agent, formulation=formulation)
    try:
        run_single(scenario)
    finally:
        agent_mod.Agent.step = plain
        agent_setup.Agent = real_agent
    return np.array(step_s), results


def record_inputs(scenario, steps: int) -> list[tuple]:  # noqa: ANN001
    """The inputs of the first ``steps`` MPC solves of a run (state-space form)."""
    calls: list[tuple] = []
    cls = statespace_mpc.StateSpaceComponentwiseMPC
    real = cls.solve

    def spy(self, state, ref_pos, ref_psi, wind, wind_rest=None):  # noqa: ANN001, ANN202
        seed = None if self._seed_u is None else self._seed_u.copy()
        calls.append((state.copy(), ref_pos.copy(), ref_psi.copy(), wind.copy(), seed))
        return real(self, state, ref_pos, ref_psi, wind, wind_rest)

    cls.solve = spy
    try:
        run_single(scenario, steps=steps)
    finally:
        cls.solve = real
    return calls


def cvxpy_ratio(ac, calls: list[tuple]) -> tuple[float, float]:  # noqa: ANN001
    """Median per-QP time of ours (state-space, piqp) and of the same program in cvxpy with
    Parameters solved by Clarabel, on the same recorded inputs (the Vmax cuts left to our
    loop: the cvxpy program is the QP of one round)."""
    import cvxpy as cp

    from agents.constraints import horizon_rows
    from agents.mpc import ComponentwiseMPC

    c, p = ac.controller, ac.params
    m = c.horizon
    ref_mpc = ComponentwiseMPC(p, m, c.ts_s)
    ours = statespace_mpc.StateSpaceComponentwiseMPC(p, m, c.ts_s)
    st0, ref0, psi0, wind0, _ = calls[0]
    lim0 = horizon_rows(st0, p, m, c.ts_s)
    g0, b0 = ref_mpc.position_rows(st0, ref0, psi0, wind0)
    u, h = cp.Variable(3 * m), cp.Variable(3 * m)
    g_lim, h_lim = cp.Parameter(lim0.G.shape), cp.Parameter(lim0.h.shape)
    g_pos, b_pos = cp.Parameter(g0[:, : 3 * m].shape), cp.Parameter(b0.shape)
    chol = cp.Parameter((3 * m, 3 * m))  # Cholesky factor of the u Hessian block
    obj = cp.sum_squares(chol.T @ u) + ref_mpc.c_h @ h
    cons = [g_lim @ u <= h_lim, g_pos @ u + g0[:, 3 * m :] @ h <= b_pos, h >= 0]
    prob = cp.Problem(cp.Minimize(obj), cons)
    t_cvx, t_ours = [], []
    for st, ref, psi, wind, _seed in calls:
        lim = horizon_rows(st, p, m, c.ts_s)
        g, b = ref_mpc.position_rows(st, ref, psi, wind)
        g_lim.value, h_lim.value = lim.G, lim.h
        g_pos.value, b_pos.value = g[:, : 3 * m], b
        chol.value = np.linalg.cholesky(ref_mpc.cost_matrix(st[4]) / 2 + 1e-12 * np.eye(3 * m))
        t0 = time.perf_counter()
        prob.solve(solver=cp.CLARABEL)
        t_cvx.append(time.perf_counter() - t0)
        ours._seed_u = None  # one QP: no seed cuts, as the cvxpy program has none
        t0 = time.perf_counter()
        ours._inputs = (st, ref, psi, wind, None)
        ours._fill(*ours._inputs)
        ours._run()
        t_ours.append(time.perf_counter() - t0)
    return float(np.median(t_ours)), float(np.median(t_cvx))


def main() -> None:
    warnings.simplefilter("ignore")
    print("scenario MPC (Sim 2: 900 steps, M = 20, N = 59; Sim 1: M = 12, N = 876)")
    sc2 = load_scenario(resolve_scenario_path("thesis-sim2"))
    ss, res_ss = timed_agent_steps(sc2, "state-space")
    cond, _ = timed_agent_steps(sc2, "condensed")
    med_ss, med_cond = float(np.median(ss)), float(np.median(cond))
    print(
        row(
            "Sim 2 agent step, state-space (wind models, scenarios, QP, solve, FL inverse), median",
            med_ss,
            goal_s=0.002,
            note=f"p95 {np.percentile(ss, 95) * 1e3:.2f} ms, mean {ss.mean() * 1e3:.2f} ms",
        )
    )
    print(
        row(
            "Sim 2 agent step, condensed reference, median",
            med_cond,
            note=f"ratio {med_cond / med_ss:.2f}x (goal >= 3x)",
        )
    )
    solve = np.array([r.solve_ms for r in res_ss])
    piqp_ms = np.array([r.extra.get("piqp_ms", np.nan) for r in res_ss])
    calls = np.array([r.extra.get("solver_ms", np.nan) for r in res_ss])
    print(
        row(
            "Sim 2 MPC solve (QP values + updates + cut rounds + piqp), median",
            float(np.median(solve)) / 1e3,
            note=f"piqp's own solve time {np.median(piqp_ms):.3f} ms median; per step "
            f"{np.median(solve / piqp_ms):.2f}x it (median; goal <= 1.3)",
        )
    )
    print(
        row(
            "Sim 2 calls into piqp (update + solve) per step, median",
            float(np.median(calls)) / 1e3,
            note=f"{np.median(calls / piqp_ms):.2f}x piqp's own solve time (median)",
        )
    )
    iters = np.array([r.iterations for r in res_ss])
    print(f"  Sim 2 piqp iterations per step: median {np.median(iters):.0f}, "
          f"p95 {np.percentile(iters, 95):.0f}")  # fmt: skip
    try:
        recorded = record_inputs(sc2, 60)
        ours, cvx = cvxpy_ratio(sc2.aircraft[0], recorded)
        print(
            row(
                "one Sim 2 QP: ours (fill + update + piqp), median",
                ours,
                note=f"cvxpy Parameters + Clarabel {cvx * 1e3:.2f} ms, ratio {cvx / ours:.1f}x "
                "(goal >= 10x)",
            )
        )
    except ImportError:
        print("  (cvxpy not installed: pip install cvxpy clarabel for the baseline)")
    sc1 = load_scenario(resolve_scenario_path("thesis-sim1"))
    s1, res1 = timed_agent_steps(sc1, "state-space")
    c1, _ = timed_agent_steps(sc1, "condensed")
    print(
        row(
            "Sim 1 agent step, 2-norm (5.14) state-space, median",
            float(np.median(s1)),
            note=f"MPC solve {np.median([r.solve_ms for r in res1]):.2f} ms; condensed "
            f"{np.median(c1) * 1e3:.2f} ms (ratio {np.median(c1) / np.median(s1):.1f}x); "
            "the cutting-plane form before took 27 ms",
        )
    )


if __name__ == "__main__":
    main()
