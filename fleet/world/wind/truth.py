"""The truth wind of a run: forecast plus one realization of the stochastic field, Sec. 2.4.

One :class:`TruthWind` per run, shared by every aircraft. The stochastic part is interpolated
tri-linearly in space and linearly in time between its AR(1) snapshots, which are generated
lazily as time moves forward (only the two bracketing snapshots are kept, so a query earlier
than the older one is an error).
"""

from __future__ import annotations

import numpy as np

from fleet.world.wind.forecast import Forecast
from fleet.world.wind.grid import Array, WindGrid, interpolate
from fleet.world.wind.stochastic import StochasticField


class TruthWind:
    def __init__(
        self,
        grid: WindGrid,
        forecast: Forecast | None,
        field: StochasticField | None,
    ) -> None:
        self.grid, self.forecast, self.field = grid, forecast, field
        if field is not None:
            self._prev = field.values
            self._prev_t = field.time_s
            self._next = field.advance()

    def _sync(self, t: float) -> None:
        f = self.field
        assert f is not None
        if t < self._prev_t - 1e-9:
            raise ValueError(
                f"truth wind queried at t = {t} s, before the oldest kept snapshot {self._prev_t} s"
            )
        while t > f.time_s:
            self._prev, self._prev_t = self._next, f.time_s
            self._next = f.advance()

    def stochastic_grid(self, t: float) -> Array:
        """Stochastic field values on the grid at time t (n_points, 3)."""
        if self.field is None:
            return np.zeros((self.grid.n_points, 3))
        self._sync(t)
        f = (t - self._prev_t) / self.field.step_s
        return (1.0 - f) * self._prev + f * self._next

    def sample_parts(self, pos: Array, t: float) -> tuple[Array, Array]:
        """(forecast, stochastic) wind (K, 3) each [m/s] at positions (K, 3) [m], time t [s]."""
        idx, w = self.grid.weights(pos)
        k = idx.shape[0]
        fc = (
            self.forecast.sample_weighted(idx, w, t)
            if self.forecast is not None
            else np.zeros((k, 3))
        )
        if self.field is None:
            return fc, np.zeros((k, 3))
        self._sync(t)
        f = (t - self._prev_t) / self.field.step_s
        st = interpolate(self._prev, idx, w)
        if f > 0.0:
            st = (1.0 - f) * st + f * interpolate(self._next, idx, w)
        return fc, st

    def sample(self, pos: Array, t: float) -> Array:
        """Total truth wind (K, 3) [m/s]."""
        fc, st = self.sample_parts(pos, t)
        return fc + st
