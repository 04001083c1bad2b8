"""The correlated stochastic wind field (2.12), generated on the grid by the AR(1) recursion (2.13).

Correlation (2.12), same point in time:  k(z) k(z') exp(-s2 ||dxy||) exp(-s3 |dz|), and in time
exp(-s1 |dt|); the vertical component uses kz, s1z, s2z, s3z. Components are independent.

Units reading (the thesis leaves them implicit; this is the one that fits its figures):
t in s, distances in m, z in km inside k(z) = z/3 + 5, and k in km/h (a standard deviation:
(2.12) at equal points gives the variance k(z)^2). Internally everything is converted to m/s.

The extraction prints the time-decay constants of (2.13) as alpha, alpha_z; they are s1, s1z of
(2.12): a = exp(-s1 Ts), az = exp(-s1z Ts), so that E[W(t) W(t+Ts)^T] = a R0.

Factorization (SPEC item 4): with the grid's flat order (horizontal outer, level inner),
R0 = D (Rxy (x) Rz) D, D = I (x) Dz, whose Cholesky factor is Lxy (x) (Dz Lz). A draw L e is
computed as Lxy @ E @ (Dz Lz)^T with E the (n_xy, n_z) reshaping of e; the dense Cholesky of the
whole grid is never formed.
"""

from __future__ import annotations

from dataclasses import dataclass
from itertools import pairwise

import numpy as np
from numpy.typing import NDArray
from scipy.linalg import cholesky
from scipy.spatial.distance import cdist

from agents.wind_field_models import FieldModel
from fleet.world.wind.grid import Array, WindGrid

StochasticParams = FieldModel  # the parameters of (2.12); one definition, in agents/


THESIS = StochasticParams()  # Sec. 5.5


PANELS = 12  # row panels of the triangular factor; see KroneckerFactor
# A snapshot asked for more than this fraction of its grid points at once computes the whole
# grid in one product instead, row by row being the slower then (1000 aircraft's 7722 cell
# corners on a 77 x 77 x 37 grid: 145 ms by rows, 101 ms for the whole grid; one aircraft's
# 8: 0.1 ms against 0.4 ms on Sim 2's grid)
WHOLE_GRID_FRACTION = 1 / 40


@dataclass(frozen=True)
class KroneckerFactor:
    """Cholesky factor Lxy (x) Mz of one component's covariance on the grid (Mz = Dz Lz).

    Lxy is stored as row panels ``panels[i] = Lxy[r_i:r_{i+1}, c_i:r_{i+1}]`` in ``dtype``
    (float32 by default: the product is compute-bound and single precision doubles the BLAS
    rate; relative error ~1e-7 of a wind of a few m/s). Each panel stops at the diagonal
    (the upper part is zero) and starts at ``c_i``, the first column holding an entry above
    ``eps(dtype) * 1e-3`` of the largest: the factor decays like exp(-sigma d), so for short
    correlation lengths (the vertical wind's sigma2z) it is a band, and the entries dropped
    change the covariance far below the rounding of ``dtype``. Subnormal entries are flushed
    for the same reason (they slow BLAS by an order of magnitude).
    """

    edges: tuple[int, ...]
    starts: tuple[int, ...]
    panels: tuple[Array, ...]
    mz: Array  # (n_z, n_z), lower, float64

    @classmethod
    def build(
        cls,
        grid: WindGrid,
        sigma_h: float,
        sigma_v: float,
        std: Array,
        dtype: type = np.float32,
        n_panels: int = PANELS,
    ) -> KroneckerFactor:
        h = grid.horizontal_points()
        rxy = np.exp(-sigma_h * cdist(h, h))
        lxy = cholesky(rxy, lower=True, overwrite_a=True, check_finite=False)
        rz = np.exp(-sigma_v * np.abs(grid.z_m[:, None] - grid.z_m[None, :]))
        lz = cholesky(rz, lower=True, check_finite=False)
        n = lxy.shape[0]
        info = np.finfo(dtype)
        drop = max(float(info.eps) * 1e-3 * float(np.abs(lxy).max()), float(info.tiny) * 2**24)
        lxy[np.abs(lxy) < drop] = 0.0
        edges = tuple(int(e) for e in np.linspace(0, n, min(n_panels, n) + 1).round())
        starts, panels = [], []
        for a, b in pairwise(edges):
            nz_cols = np.flatnonzero(np.any(lxy[a:b, :b] != 0.0, axis=0))
            c = int(nz_cols[0]) if nz_cols.size else a
            starts.append(c)
            panels.append(np.ascontiguousarray(lxy[a:b, c:b], dtype=dtype))
        return cls(edges, tuple(starts), tuple(panels), std[:, None] * lz)

    @property
    def n_xy(self) -> int:
        return self.edges[-1]

    def apply(self, e: Array, dtype: type | None = None) -> Array:
        """L e for c independent draws e of shape (c, n_xy, n_z); returns (c, n_xy, n_z) float64.
        The products run in ``dtype`` (default: the panels')."""
        c, n_xy, n_z = e.shape
        dt = self.panels[0].dtype if dtype is None else np.dtype(dtype)
        mzt = self.mz.T.astype(dt)
        f = np.empty((n_xy, c * n_z), dtype=dt)  # [E_1 Mz^T | ... | E_c Mz^T]
        for i in range(c):
            np.matmul(e[i].astype(dt, copy=False), mzt, out=f[:, i * n_z : (i + 1) * n_z])
        out = np.empty_like(f)
        for (a, b), c0, panel in zip(pairwise(self.edges), self.starts, self.panels, strict=True):
            np.matmul(panel, f[c0:b], out=out[a:b])
        return out.reshape(n_xy, c, n_z).transpose(1, 0, 2).astype(np.float64)

    def lxy_dense(self) -> Array:
        """Lxy as a dense float64 matrix (tests on small grids only)."""
        n = self.n_xy
        out = np.zeros((n, n))
        for (a, b), c0, panel in zip(pairwise(self.edges), self.starts, self.panels, strict=True):
            out[a:b, c0:b] = panel
        return out

    def dense(self) -> Array:
        """The full factor Lxy (x) Mz (tests on small grids only)."""
        return np.kron(self.lxy_dense(), self.mz)


class FieldSnapshot:
    """The field at one time, W = (Lxy (x) Mz) E per component, evaluated only where asked.

    E (3, n_xy, n_z) is the AR(1) state of the white noise (see :class:`StochasticField`):
    a point's value is one row of Lxy against E Mz^T, so a step costs the normals and the
    points the aircraft's cells need, not the product over the whole grid. Values are kept
    once computed (``at``); ``values`` is the whole grid, by the same factors."""

    def __init__(self, factors: tuple[KroneckerFactor, KroneckerFactor], state: Array) -> None:
        self._factors, self._state = factors, state
        n = state.shape[1] * state.shape[2]
        self._vals = np.empty((n, 3))
        self._known = np.zeros(n, dtype=bool)
        self._mixed_values: Array | None = None
        self._full: Array | None = None

    def _mixed(self) -> Array:
        """E Mz^T per component (3, n_xy, n_z): the vertical factor applied."""
        if self._mixed_values is None:
            fh, fz = self._factors
            m = np.empty_like(self._state)
            np.matmul(self._state[0:2], fh.mz.T, out=m[0:2])
            np.matmul(self._state[2], fz.mz.T, out=m[2])
            self._mixed_values = m
        return self._mixed_values

    def _compute(self, flat: NDArray[np.intp]) -> Array:
        """Values (P, 3) at distinct flat grid indices: each a row of Lxy's panels times the
        column of E Mz^T at its level."""
        n_z = self._state.shape[2]
        ixy, iz = np.divmod(flat, n_z)
        mixed = self._mixed()
        out = np.empty((len(flat), 3))
        for fac, comps in ((self._factors[0], (0, 1)), (self._factors[1], (2,))):
            panel_of = np.searchsorted(fac.edges, ixy, side="right") - 1
            for i in np.unique(panel_of).tolist():
                a, b, c0 = fac.edges[i], fac.edges[i + 1], fac.starts[i]
                sel = np.flatnonzero(panel_of == i)
                rows = fac.panels[i][ixy[sel] - a]  # (P_i, b - c0)
                for c in comps:
                    out[sel, c] = np.einsum("pj,jp->p", rows, mixed[c, c0:b][:, iz[sel]])
        return out

    def at(self, idx: NDArray[np.intp]) -> Array:
        """Values [m/s] at flat grid indices of any shape: shape + (3,)."""
        idx = np.asarray(idx, dtype=np.intp)
        flat = idx.ravel()
        miss = flat[~self._known[flat]]
        if miss.size:
            miss = np.unique(miss)
            if miss.size > WHOLE_GRID_FRACTION * len(self._known):  # many: one BLAS product
                fill = ~self._known  # what was computed before stays as it was
                self._vals[fill] = self.values[fill]
                self._known[:] = True
            else:
                self._vals[miss] = self._compute(miss)
                self._known[miss] = True
        return self._vals[flat].reshape(*idx.shape, 3)

    @property
    def values(self) -> Array:
        """The whole grid (n_points, 3) [m/s], made on first use (the panels' products in
        double precision: ``at`` to rounding)."""
        if self._full is None:
            fh, fz = self._factors
            out = np.empty((self._vals.shape[0], 3))
            out[:, 0:2] = fh.apply(self._state[0:2], np.float64).reshape(2, -1).T
            out[:, 2] = fz.apply(self._state[2:3], np.float64).reshape(-1)
            self._full = out
        return self._full


class StochasticField:
    """One realization of the field on the grid, advanced in time by (2.13).

    (2.13), W(t+Ts) = a W(t) + sqrt(1 - a^2) L e(t+Ts) with W(0) = L e(0), is linear in the
    white noise: W(t) = L E(t) with E(0) = e(0), E(t+Ts) = a E(t) + sqrt(1 - a^2) e(t+Ts).
    The field keeps E (a step is the normals and one update) and hands out a
    :class:`FieldSnapshot` per time, which applies L only at the grid points asked for.
    ``values`` is (n_points, 3) [m/s] at time ``time_s``; ``advance()`` moves it by ``step_s``.
    """

    def __init__(
        self,
        grid: WindGrid,
        params: StochasticParams,
        step_s: float,
        rng: np.random.Generator,
        *,
        factors: tuple[KroneckerFactor, KroneckerFactor] | None = None,
    ) -> None:
        if not step_s > 0:
            raise ValueError(f"stochastic wind step must be positive, got {step_s}")
        self.grid, self.params, self.step_s, self._rng = grid, params, float(step_s), rng
        self.fh, self.fz = factors if factors is not None else self.build_factors(grid, params)
        self.a = float(np.exp(-params.sigma1 * step_s))
        self.az = float(np.exp(-params.sigma1z * step_s))
        self._decay = np.array([self.a, self.a, self.az])[:, None, None]
        self._innov_coef = np.sqrt(1 - self._decay**2)
        self.time_s = 0.0
        self.step_index = 0
        self._state = self._normals().astype(np.float64)  # E(0) = e(0): W(0) = Q0 e
        self.snapshot = FieldSnapshot((self.fh, self.fz), self._state)

    @staticmethod
    def build_factors(
        grid: WindGrid, params: StochasticParams
    ) -> tuple[KroneckerFactor, KroneckerFactor]:
        fh = KroneckerFactor.build(grid, params.sigma2, params.sigma3, params.std_ms(grid.z_m))
        fz = KroneckerFactor.build(grid, params.sigma2z, params.sigma3z, params.std_z_ms(grid.z_m))
        return fh, fz

    def _normals(self) -> Array:
        g = self.grid
        return self._rng.standard_normal((3, g.nx * g.ny, g.nz), dtype=np.float32)

    @property
    def values(self) -> Array:
        """The field on the whole grid (n_points, 3) [m/s] at ``time_s``."""
        return self.snapshot.values

    def advance(self) -> FieldSnapshot:
        """E(t+Ts) = a E(t) + sqrt(1 - a^2) e, i.e. W(t+Ts) = a W(t) + Q e with
        Q Q^T = (1 - a^2) R0, (2.13); returns the new snapshot."""
        new = self._normals() * self._innov_coef
        new += self._state * self._decay
        self._state = new
        self.snapshot = FieldSnapshot((self.fh, self.fz), new)
        self.step_index += 1
        self.time_s = self.step_index * self.step_s
        return self.snapshot
