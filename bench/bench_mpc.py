"""Scenario MPC: per-step time at the Sim 2 settings against a cvxpy + Clarabel baseline of the
same problem; the 2-norm program at the Sim 1 settings (N = 876); a whole Sim 2 run."""

from __future__ import annotations

import time
import warnings

import numpy as np

from agents.constraints import horizon_rows
from bench.common import row
from fleet.closed_loop import run_single
from fleet.scenario import load_scenario, resolve_scenario_path


def _cvxpy_baseline(rec_problems, mpc, m):  # noqa: ANN001, ANN202
    """The component-wise program of one step in cvxpy with Parameters, solved by Clarabel."""
    import cvxpy as cp

    st0, ref0, psi0, wind0 = rec_problems[0]
    lim0 = horizon_rows(st0, mpc.p, m, mpc.ts)
    g0, b0 = mpc.position_rows(st0, ref0, psi0, wind0)
    u, h = cp.Variable(3 * m), cp.Variable(3 * m)
    G_lim = cp.Parameter(lim0.G.shape)
    h_lim = cp.Parameter(lim0.h.shape)
    G_pos = cp.Parameter(g0[:, : 3 * m].shape)
    b_pos = cp.Parameter(b0.shape)
    L = cp.Parameter((3 * m, 3 * m))  # Cholesky factor of the u Hessian block
    obj = cp.sum_squares(L.T @ u) + mpc.c_h @ h
    g_h = g0[:, 3 * m :]
    prob = cp.Problem(cp.Minimize(obj), [G_lim @ u <= h_lim, G_pos @ u + g_h @ h <= b_pos, h >= 0])
    times = []
    for st, ref, psi, wind in rec_problems:
        lim = horizon_rows(st, mpc.p, m, mpc.ts)
        g, b = mpc.position_rows(st, ref, psi, wind)
        G_lim.value, h_lim.value = lim.G, lim.h
        G_pos.value, b_pos.value = g[:, : 3 * m], b
        L.value = np.linalg.cholesky(mpc.cost_matrix(st[4]) / 2 + 1e-12 * np.eye(3 * m))
        t0 = time.perf_counter()
        prob.solve(solver=cp.CLARABEL)
        times.append(time.perf_counter() - t0)
    return np.array(times)


def main() -> None:
    warnings.simplefilter("ignore")
    print("scenario MPC")
    from agents.agent import Agent

    sc = load_scenario(resolve_scenario_path("thesis-sim2"))
    step_s: list[float] = []
    plain = Agent.step

    def timed(self, t, state):  # noqa: ANN001, ANN202
        t1 = time.perf_counter()
        out = plain(self, t, state)
        step_s.append(time.perf_counter() - t1)
        return out

    Agent.step = timed  # the whole agent step, as the issue counts it
    try:
        t0 = time.perf_counter()
        rec = run_single(sc, steps=100)
        wall = time.perf_counter() - t0
    finally:
        Agent.step = plain
    ms = rec.solve_ms[5:] / 1e3
    agent = np.array(step_s[5:])
    print(
        row(
            "Sim 2 agent step (wind-model update, scenarios, QP build, solve, FL inverse), median",
            float(np.median(agent)),
            goal_s=0.002,
            note=f"p95 {np.percentile(agent, 95) * 1e3:.2f} ms",
        )
    )
    print(row("Sim 2 MPC solve alone (QP build + piqp + cuts), median", float(np.median(ms))))
    print(row("Sim 2 MPC solve per step, p95", float(np.percentile(ms, 95))))
    print(row("Sim 2 closed-loop step (agent + world), mean of 100", wall / 100))
    # the same problems for the baseline: replay the agent's inputs at a few states
    from agents.mpc import ComponentwiseMPC
    from fleet.planning import plan_aircraft

    ac = sc.aircraft[0]
    plan = plan_aircraft(ac)
    mpc = ComponentwiseMPC(ac.params, 20, 2.0)
    rng = np.random.default_rng(0)
    probs = []
    for k in range(10, 40):
        st = rec.states[k]
        t = rec.t[k] + 2.0 * np.arange(1, 21)
        ref = plan.reference(t)
        psi = np.arctan2(ref["velocity"][:, 1], ref["velocity"][:, 0])
        probs.append((st, ref["position"], psi, rng.normal(0, 1, (59, 20, 3))))
    ours = []
    for p in probs:
        t1 = time.perf_counter()
        mpc.solve(*p)
        ours.append(time.perf_counter() - t1)
    try:
        base = _cvxpy_baseline(probs, mpc, 20)
        print(
            row(
                "same problems: ours (rows + piqp), median",
                float(np.median(ours)),
                note=f"cvxpy Parameters + Clarabel {np.median(base) * 1e3:.2f} ms, ratio "
                f"{np.median(base) / np.median(ours):.1f}x (goal >= 20x)",
            )
        )
    except ImportError:
        print("  (cvxpy not installed: pip install cvxpy clarabel for the baseline)")
    s1 = load_scenario(resolve_scenario_path("thesis-sim1"))
    r1 = run_single(s1, steps=20)
    print(
        row(
            "Sim 1 2-norm step (M=12, N=876, cutting planes), median",
            float(np.median(r1.solve_ms)) / 1e3,
            note=f"{len(r1.fallbacks)} fallbacks in 20",
        )
    )
    t0 = time.perf_counter()
    run_single(sc)
    print(row("whole Sim 2 run (900 steps), wall", time.perf_counter() - t0))


if __name__ == "__main__":
    main()
