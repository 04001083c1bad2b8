"""World step for 100 aircraft per Ts (RK4, 10 sub-steps, thesis wind), and the inverse FL."""

from __future__ import annotations

import numpy as np

from agents import linearization as fl
from agents.params import preset
from bench.common import best_of, row
from fleet.world.plant import World
from fleet.world.wind.forecast import JetParams, synthetic_forecast
from fleet.world.wind.grid import WindGrid
from fleet.world.wind.stochastic import THESIS, StochasticField
from fleet.world.wind.truth import TruthWind

TS = 2.0
K = 100


def fleet_states(k: int, rng: np.random.Generator) -> np.ndarray:
    s = np.zeros((k, 7))
    s[:, 0:2] = rng.uniform(-150e3, 150e3, (k, 2))
    s[:, 2] = rng.uniform(3e3, 11e3, k)
    s[:, 3] = rng.uniform(200.0, 245.0, k)
    s[:, 4] = rng.uniform(0, 2 * np.pi, k)
    s[:, 6] = 150e3
    return s


def main() -> None:
    print(f"world: {K} aircraft, Ts = {TS:g} s, RK4 with 10 sub-steps, thesis wind")
    rng = np.random.default_rng(0)
    grid = WindGrid.covering(-200e3, 200e3, -200e3, 200e3)
    fc = synthetic_forecast(grid, np.array([0.0, 3600.0]), JetParams())

    def wind() -> TruthWind:
        return TruthWind(grid, fc, StochasticField(grid, THESIS, 5.0, np.random.default_rng(1)))

    s0 = fleet_states(K, rng)
    params = [preset("thesis-sim2")] * (K // 2) + [preset("thesis-sim1")] * (K - K // 2)
    world = World(params, s0, wind())
    u = rng.uniform(-0.3, 0.3, (K, 3))
    inputs = world.fl_inputs(world.state, u)
    t_fleet = best_of(lambda: world.step(inputs, TS), repeat=9)
    singles = [World([params[i]], s0[i : i + 1], wind()) for i in range(K)]
    t_loop = best_of(
        lambda: [w.step(inputs[i : i + 1], TS) for i, w in enumerate(singles)], repeat=3
    )
    print(
        row(
            f"World.step, {K} aircraft at once (mixed models)",
            t_fleet,
            note=f"{K} one-aircraft worlds in a loop: {t_loop * 1e3:.1f} ms "
            f"(ratio {t_loop / t_fleet:.1f}x)",
        )
    )
    print(row("  per aircraft", t_fleet / K))
    p2 = preset("thesis-sim2")
    st = fleet_states(K, rng)
    uu = rng.uniform(-0.5, 0.5, (K, 3))
    t_inv = best_of(lambda: fl.inverse(st, uu, p2), repeat=9, number=5)
    t_inv1 = best_of(
        lambda: [fl.inverse(st[i : i + 1], uu[i : i + 1], p2) for i in range(K)], repeat=3
    )
    print(
        row(
            f"inverse FL (complex, alpha root), {K} aircraft",
            t_inv,
            note=f"loop of {K}: {t_inv1 * 1e3:.1f} ms, ratio {t_inv1 / t_inv:.1f}x",
        )
    )
    t_lin = best_of(lambda: world.step_linearized(u, TS), repeat=3)
    print(
        row(
            "World.step_linearized (FL inner loop every stage)",
            t_lin,
            note=f"ratio to held inputs {t_lin / t_fleet:.1f}x",
        )
    )


if __name__ == "__main__":
    main()
