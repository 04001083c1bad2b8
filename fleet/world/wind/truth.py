"""The truth wind of a run: forecast plus one realization of the stochastic field, Sec. 2.4.

One :class:`TruthWind` per run, shared by every aircraft. The stochastic part is interpolated
tri-linearly in space and linearly in time between its AR(1) snapshots, which are generated
lazily as time moves forward (only the two bracketing snapshots are kept, so a query earlier
than the older one is an error), and evaluated only at the corners of the cells queried
(fleet.world.wind.stochastic.FieldSnapshot).
"""

from __future__ import annotations

import numpy as np

from fleet.world.wind.forecast import Forecast
from fleet.world.wind.grid import Array, WindGrid, weighted
from fleet.world.wind.stochastic import FieldSnapshot, StochasticField

FEW_POINTS = 4  # up to this many points, ``sample`` works point by point (``_sample_few``)
N_SLOTS = 4  # the parts of ``_table``: forecast at two times, field at two snapshots


class TruthWind:
    def __init__(
        self,
        grid: WindGrid,
        forecast: Forecast | None,
        field: StochasticField | None,
    ) -> None:
        self.grid, self.forecast, self.field = grid, forecast, field
        self._table_span = (np.inf, -np.inf, -np.inf)  # [lo, hi) and <= hi: no table yet
        self._table_values = np.zeros((0, 0))
        self._corner_rows: dict[int, Array] = {}  # a cell's corner rows of the table (8, 12)
        self._coef_t: float | None = None  # the time of the slots' weights last made
        self._coef: list[float] = []
        self._table_pairs: list[tuple[float, float | None, int, int]] = []
        self._slot_keys: list[object] = [None] * N_SLOTS
        # the field's slots in use: (slot, its snapshot, the cells whose corners are copied in)
        self._field_slots: list[tuple[int, FieldSnapshot, set[int]]] = []
        if field is not None:
            self._prev: FieldSnapshot = field.snapshot
            self._prev_t = field.time_s
            self._next: FieldSnapshot = field.advance()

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
        return (1.0 - f) * self._prev.values + f * self._next.values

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
        st = weighted(self._prev.at(idx), w)
        if f > 0.0:
            st = (1.0 - f) * st + f * weighted(self._next.at(idx), w)
        return fc, st

    def sample(self, pos: Array, t: float) -> Array:
        """Total truth wind (K, 3) [m/s]."""
        pos = np.asarray(pos, dtype=float)
        if pos.ndim == 2 and len(pos) <= FEW_POINTS:
            return self._sample_few(pos, t)
        fc, st = self.sample_parts(pos, t)
        return fc + st

    def _table(self, t: float) -> tuple[Array, list[float]]:
        """The grid values every part of the wind interpolates, side by side in four slots of
        3 columns (n_points, 12): the forecast's two bracketing times in slots 0-1, the field's
        two snapshots in slots 2-3; and the slots' time weights at t (4,), 0 for a slot not in
        use. One gather and one product per point. When t leaves the bracketing times, only
        the part that changed is put in: a forecast time whole, the field's new snapshot into
        the slot of the one dropped, filled cell by cell by ``sample_point``."""
        if t == self._coef_t:  # the RK4 asks each stage time twice or more
            return self._table_values, self._coef
        lo, hi_open, hi_closed = self._table_span
        if not (lo <= t < hi_open and t <= hi_closed):
            self._build_table(t)
        coef = [0.0] * N_SLOTS
        for t_a, span, sa, sb in self._table_pairs:
            if span is None:
                coef[sa] = 1.0
            else:
                f = (t - t_a) / span
                coef[sa], coef[sb] = 1.0 - f, f
        self._coef_t, self._coef = t, coef
        return self._table_values, coef

    def _place(self, group: int, parts: list[tuple[object, Array | FieldSnapshot]]) -> list[int]:
        """The slots (of ``group``'s two) holding ``parts`` (key, values), putting in those not
        there yet: a forecast time's values are copied in whole; a field snapshot's only cell
        by cell, as ``sample_point`` reaches them (``_field_slots``)."""
        own = (2 * group, 2 * group + 1)
        held = self._slot_keys
        slots = [next((s for s in own if held[s] == key), -1) for key, _ in parts]
        free = [s for s in own if s not in slots]
        for i, (key, values) in enumerate(parts):
            if slots[i] < 0:
                s = slots[i] = free.pop(0)
                if isinstance(values, FieldSnapshot):
                    self._field_slots = [f for f in self._field_slots if f[0] != s]
                    self._field_slots.append((s, values, set()))
                else:
                    self._table_values[:, 3 * s : 3 * s + 3] = values
                held[s] = key
        return slots

    def _build_table(self, t: float) -> None:
        self._corner_rows = {}
        self._coef_t = None
        if self._table_values.shape != (self.grid.n_points, 3 * N_SLOTS):
            self._table_values = np.zeros((self.grid.n_points, 3 * N_SLOTS))
        pairs: list[tuple[float, float | None, int, int]] = []
        lo, hi_open, hi_closed = -np.inf, np.inf, np.inf
        fc = self.forecast
        if fc is not None:
            ts = fc.times_s
            i0, i1, _ = fc._time_weights(t)
            if i0 == i1:  # before the first or after the last forecast time: one field
                (s0,) = self._place(0, [(("fc", i0), fc.wind[i0])])
                pairs.append((0.0, None, s0, s0))
                lo, hi_open = (-np.inf, float(ts[0])) if i0 == 0 else (float(ts[-1]), np.inf)
                hi_open = np.nextafter(hi_open, np.inf)  # t == ts[0] still takes field 0 alone
            else:
                s0, s1 = self._place(0, [(("fc", i0), fc.wind[i0]), (("fc", i1), fc.wind[i1])])
                pairs.append((float(ts[i0]), float(ts[i1] - ts[i0]), s0, s1))
                lo, hi_open = float(ts[i0]), float(ts[i1])
        if self.field is not None:
            self._sync(t)
            nxt = self.field.time_s
            s0, s1 = self._place(1, [(self._prev_t, self._prev), (nxt, self._next)])
            pairs.append((self._prev_t, self.field.step_s, s0, s1))
            lo, hi_closed = max(lo, self._prev_t), nxt
        self._table_pairs = pairs
        self._table_span = (lo, hi_open, hi_closed)

    def sample_point(self, x: float, y: float, z: float, t: float) -> tuple[float, float, float]:
        """``sample`` at one point, in Python floats (the RK4 of a small fleet samples 40 times
        a step and numpy's per-call cost was most of it). The same interpolation as
        ``sample_parts``, summed in another order: equal to ~1e-14 m/s."""
        table, coef = self._table(t)
        base, w = self.grid.cell(x, y, z)
        rows = self._corner_rows.get(base)
        for s, snap, cells in self._field_slots:
            if base not in cells:  # this cell's corners of the snapshot, once
                corners = base + self.grid.corner_offsets
                table[corners, 3 * s : 3 * s + 3] = snap.at(corners)
                cells.add(base)
                rows = None
        if rows is None:  # kept until the table is built again (a neighbour's fill writes
            # the same values into the corners they share)
            rows = self._corner_rows[base] = table[base + self.grid.corner_offsets]
        r = np.dot(w, rows).tolist()
        c0, c1, c2, c3 = coef
        return (
            c0 * r[0] + c1 * r[3] + c2 * r[6] + c3 * r[9],
            c0 * r[1] + c1 * r[4] + c2 * r[7] + c3 * r[10],
            c0 * r[2] + c1 * r[5] + c2 * r[8] + c3 * r[11],
        )

    def _sample_few(self, pos: Array, t: float) -> Array:
        """``sample`` point by point (``sample_point``)."""
        return np.array([self.sample_point(x, y, z, t) for x, y, z in pos.tolist()]).reshape(-1, 3)
