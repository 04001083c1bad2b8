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


# a 300 s scenario in the thesis wind: name, extra tables, then the [[aircraft]] tables
SCENARIO = """
[scenario]
name = "%s"
seed = 5
duration_s = 300
origin = { lat_deg = 45.46, lon_deg = 9.19, alt_m = 0.0 }
[wind]
preset = "thesis"
[world]
hold = "linearized"
%s
%s
"""
EAST = """
[[aircraft]]
id = "%s"
model = "complex"
params = "thesis-sim2"
speed_kmh = 850
initial = { x_km = %.3f, y_km = 0, z_km = 6, vx_kmh = 850, vy_kmh = 0, vz_kmh = 0 }
tws = [
    { x_km = %.3f, y_km = 0, z_km = 6, t_s = 0 },
    { x_km = %.3f, y_km = 0, z_km = 6, t_s = 300 },
]
[aircraft.controller]
Ts_s = 2
horizon = %d
program = "%s"
"""


def line_scenario(aircraft: dict[str, tuple[float, int, str]], extra: str = ""):  # noqa: ANN201
    """Aircraft flying east at 850 km/h on the line y = 0, z = 6 km for 300 s: id -> (start
    x [km], horizon, program); ``extra``: more tables (e.g. [traffic])."""
    from fleet.scenario import parse_scenario

    body = "".join(EAST % (a, x, x, x + 850 * 300 / 3600, m, prog)
                   for a, (x, m, prog) in aircraft.items())  # fmt: skip
    return parse_scenario(SCENARIO % ("line", extra, body), "line.toml")
