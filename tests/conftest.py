"""Shared fixtures: small grids and calm / thesis winds."""

from __future__ import annotations

import numpy as np
import pytest

from fleet.run.threads import single_blas_thread
from fleet.world.wind.grid import WindGrid
from fleet.world.wind.truth import TruthWind

# as `fleet run`, the agent processes and the Monte Carlo workers do: results computed here
# and in those processes then agree bit for bit (BLAS sums in another order on more threads)
single_blas_thread()


@pytest.fixture
def small_grid() -> WindGrid:
    return WindGrid.covering(-100e3, 100e3, -100e3, 100e3)


@pytest.fixture
def calm(small_grid: WindGrid) -> TruthWind:
    return TruthWind(small_grid, None, None)


def level_state(z=6000.0, v=230.0, psi=0.7, gamma=0.0, m=150e3) -> np.ndarray:
    return np.array([[0.0, 0.0, z, v, psi, gamma, m]])
