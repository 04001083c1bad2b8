"""Truth wind: Kronecker factorization and AR(1) step on a 1000 km grid; sampling at 1000 points."""

from __future__ import annotations

import time

import numpy as np
from scipy.interpolate import RegularGridInterpolator
from scipy.linalg import cholesky
from scipy.spatial.distance import cdist

from agents.atmosphere import altitude_from_pressure
from bench.common import best_of, row
from fleet.world.wind.grid import WindGrid, rap_pressure_levels
from fleet.world.wind.stochastic import THESIS, StochasticField
from fleet.world.wind.truth import TruthWind


def grid(n: int, levels: int = 37) -> WindGrid:
    p = rap_pressure_levels()[:levels]
    return WindGrid(
        -n * 6.5e3, -n * 6.5e3, n, n, spacing_m=13e3, p_pa=p, z_m=altitude_from_pressure(p)
    )


def dense_r0(g: WindGrid) -> np.ndarray:
    pts = g.points()
    dxy = cdist(pts[:, :2], pts[:, :2])
    dz = np.abs(pts[:, None, 2] - pts[None, :, 2])
    k = THESIS.std_ms(pts[:, 2])
    return k[:, None] * k[None, :] * np.exp(-THESIS.sigma2 * dxy - THESIS.sigma3 * dz)


def main() -> None:
    print("truth wind (thesis parameters, 13 km x 37 levels)")
    big = grid(77)  # 77 x 77 x 37 = 219,373 points, 988 km square
    t0 = time.perf_counter()
    factors = StochasticField.build_factors(big, THESIS)
    t_fact = time.perf_counter() - t0
    field = StochasticField(big, THESIS, 5.0, np.random.default_rng(0), factors=factors)
    t_step = best_of(field.advance, repeat=9)
    t_grid = best_of(lambda: field.advance().values, repeat=5)
    print(row(f"Kronecker factorization, {big.nx}x{big.ny}x{big.nz} = {big.n_points} pts", t_fact))
    print(
        row(
            "AR(1) step (2.13), all 3 components",
            t_step,
            goal_s=0.050,
            note="the white noise's state; L applied only where sampled",
        )
    )
    print(
        row("  the same and L on the whole grid", t_grid, note=f"{t_grid / t_step:.0f}x the step")
    )

    # A grid small enough for a dense Cholesky of the whole covariance: same work both ways.
    small = grid(10, levels=30)  # 3,000 points
    r0 = dense_r0(small)
    t_dense = best_of(lambda: cholesky(r0, lower=True, check_finite=False), repeat=3)
    t_kron = best_of(lambda: StochasticField.build_factors(small, THESIS), repeat=3)
    l_dense = cholesky(r0, lower=True, check_finite=False)
    e = np.random.default_rng(1).standard_normal(small.n_points)
    t_dense_draw = best_of(lambda: l_dense @ e, repeat=9, number=10)
    sf = StochasticField(small, THESIS, 5.0, np.random.default_rng(2))
    t_kron_step = best_of(sf.advance, repeat=9, number=10)
    print(row(f"dense Cholesky of R0, {small.n_points} pts (one component)", t_dense))
    print(
        row(
            "Kronecker factors, same grid (both components)",
            t_kron,
            note=f"ratio dense/Kronecker = {t_dense / t_kron:.1f}x",
        )
    )
    print(row("dense L e, one component", t_dense_draw))
    print(
        row(
            "Kronecker AR(1) step, all 3 components",
            t_kron_step,
            note=f"ratio dense(x3)/Kronecker = {3 * t_dense_draw / t_kron_step:.1f}x",
        )
    )
    dense_bytes = 8 * big.n_points**2
    print(f"  (a dense factor of the 1000 km grid: {dense_bytes / 2**30:.0f} GiB per component)")

    # Sampling at 1000 positions: ours vs scipy's RegularGridInterpolator on the same values.
    tw = TruthWind(big, None, field)
    rng = np.random.default_rng(3)
    pos = np.column_stack(
        [
            rng.uniform(-400e3, 400e3, 1000),
            rng.uniform(-400e3, 400e3, 1000),
            rng.uniform(1e3, 12e3, 1000),
        ]
    )
    t_now = field.time_s - 2.5
    t_sample = best_of(lambda: tw.sample(pos, t_now), repeat=9, number=20)
    idx = big.weights(pos)[0]
    t_first = best_of(lambda: field.advance().at(idx), repeat=5)
    print(
        row(
            "a new snapshot at 1000 positions' cell corners",
            t_first,
            note=f"L at {len(np.unique(idx))} grid points, the AR(1) step included; then kept",
        )
    )
    vals = field.values.reshape(big.nx, big.ny, big.nz, 3)
    rgi = RegularGridInterpolator((big.x_m, big.y_m, big.z_m), vals)
    t_rgi = best_of(lambda: rgi(pos), repeat=9, number=20)
    print(
        row(
            "sample stochastic+time interp, 1000 positions",
            t_sample,
            goal_s=0.001,
            note=f"scipy RegularGridInterpolator, one snapshot: {t_rgi * 1e3:.3f} ms "
            f"(ratio {t_rgi / t_sample:.1f}x)",
        )
    )


if __name__ == "__main__":
    main()
