"""The RAP-like wind grid (Sec. 2.4) and tri-linear interpolation weights on it.

Horizontal: regular, 13 km spacing. Vertical: 37 pressure levels 2500 Pa apart (1000 hPa down to
100 hPa), placed at the altitudes given by (2.11). Grid values are stored flat in the order
``(ix * ny + iy) * nz + iz``, i.e. horizontal index outer and level inner, which is the order in
which the covariance factorizes as R = Rxy (x) Rz (Kronecker product).
"""

from __future__ import annotations

import bisect
import math
from dataclasses import KW_ONLY, dataclass
from functools import cached_property

import numpy as np
from numpy.typing import NDArray

from agents.atmosphere import LAPSE_ISA, altitude_from_pressure

Array = NDArray[np.float64]

RAP_SPACING_M = 13e3
RAP_LEVELS = 37
RAP_LEVEL_STEP_PA = 2500.0
RAP_BOTTOM_PA = 100000.0


def rap_pressure_levels(n: int = RAP_LEVELS, step_pa: float = RAP_LEVEL_STEP_PA) -> Array:
    """The RAP isobaric levels, 1000 hPa upward in steps of 25 hPa (37 levels to 100 hPa)."""
    return RAP_BOTTOM_PA - step_pa * np.arange(n)


@dataclass(frozen=True)
class WindGrid:
    """A regular horizontal grid times a set of pressure levels."""

    x0_m: float
    y0_m: float
    nx: int
    ny: int
    _: KW_ONLY
    spacing_m: float
    p_pa: Array  # (nz,), decreasing
    z_m: Array  # (nz,), increasing, by (2.11)

    @classmethod
    def covering(
        cls,
        x_min: float,
        x_max: float,
        y_min: float,
        y_max: float,
        spacing_m: float = RAP_SPACING_M,
        n_levels: int = RAP_LEVELS,
        lapse: float = LAPSE_ISA,
    ) -> WindGrid:
        """The smallest grid (on multiples of the spacing) covering the given box."""
        x0 = math.floor(x_min / spacing_m) * spacing_m
        y0 = math.floor(y_min / spacing_m) * spacing_m
        nx = max(2, math.ceil((x_max - x0) / spacing_m) + 1)
        ny = max(2, math.ceil((y_max - y0) / spacing_m) + 1)
        p = rap_pressure_levels(n_levels)
        return cls(
            x0, y0, nx, ny, spacing_m=spacing_m, p_pa=p, z_m=altitude_from_pressure(p, lapse)
        )

    @property
    def nz(self) -> int:
        return len(self.z_m)

    @property
    def n_points(self) -> int:
        return self.nx * self.ny * self.nz

    @property
    def x_m(self) -> Array:
        return self.x0_m + self.spacing_m * np.arange(self.nx)

    @property
    def y_m(self) -> Array:
        return self.y0_m + self.spacing_m * np.arange(self.ny)

    def horizontal_points(self) -> Array:
        """(nx*ny, 2) coordinates in the grid's flat horizontal order (ix outer, iy inner)."""
        xx, yy = np.meshgrid(self.x_m, self.y_m, indexing="ij")
        return np.column_stack([xx.ravel(), yy.ravel()])

    def points(self) -> Array:
        """(n_points, 3) coordinates in flat order."""
        h = self.horizontal_points()
        return np.column_stack(
            [np.repeat(h, self.nz, axis=0), np.tile(self.z_m, self.nx * self.ny)]
        )

    def weights(self, pos: Array) -> tuple[NDArray[np.intp], Array]:
        """Flat indices (K, 8) and tri-linear weights (K, 8) of the cells holding ``pos`` (K, 3).

        Positions outside the grid take the value at its boundary (constant extrapolation).
        """
        pos = np.atleast_2d(np.asarray(pos, dtype=float))
        mn, mx = np.minimum, np.maximum  # ufuncs: np.clip's wrapper dominated small calls
        gx = (pos[:, 0] - self.x0_m) / self.spacing_m
        gy = (pos[:, 1] - self.y0_m) / self.spacing_m
        ix = mn(mx(np.floor(gx).astype(np.intp), 0), self.nx - 2)
        iy = mn(mx(np.floor(gy).astype(np.intp), 0), self.ny - 2)
        fx = mn(mx(gx - ix, 0.0), 1.0)
        fy = mn(mx(gy - iy, 0.0), 1.0)
        z = self.z_m
        iz = mn(mx(np.searchsorted(z, pos[:, 2], side="right") - 1, 0), self.nz - 2)
        fz = mn(mx((pos[:, 2] - z[iz]) / (z[iz + 1] - z[iz]), 0.0), 1.0)
        nz, ny = self.nz, self.ny
        base = (ix * ny + iy) * nz + iz
        idx = base[:, None] + self.corner_offsets[None, :]
        k = len(pos)
        wx = np.empty((k, 2))
        wx[:, 0], wx[:, 1] = 1 - fx, fx
        wy = np.empty((k, 2))
        wy[:, 0], wy[:, 1] = 1 - fy, fy
        wz = np.empty((k, 2))
        wz[:, 0], wz[:, 1] = 1 - fz, fz
        w = (wx[:, :, None, None] * wy[:, None, :, None] * wz[:, None, None, :]).reshape(-1, 8)
        return idx, w

    @cached_property
    def corner_offsets(self) -> NDArray[np.intp]:
        """Flat offsets (8,) of a cell's corners from its base index, in ``weights``' order."""
        nz, nyz = self.nz, self.ny * self.nz
        return np.array([0, 1, nz, nz + 1, nyz, nyz + 1, nyz + nz, nyz + nz + 1])

    @cached_property
    def _z_list(self) -> list[float]:
        return self.z_m.tolist()

    def cell(self, x: float, y: float, z: float) -> tuple[int, list[float]]:
        """``weights`` of one position in Python floats: the cell's base flat index and its
        8 weights, bit for bit the same operations (for one point numpy's per-call cost is
        most of the work; the truth wind's RK4 samples one aircraft 40 times a step)."""
        gx = (x - self.x0_m) / self.spacing_m
        gy = (y - self.y0_m) / self.spacing_m
        ix = min(max(math.floor(gx), 0), self.nx - 2)
        iy = min(max(math.floor(gy), 0), self.ny - 2)
        fx = min(max(gx - ix, 0.0), 1.0)
        fy = min(max(gy - iy, 0.0), 1.0)
        zs = self._z_list
        iz = min(max(bisect.bisect_right(zs, z) - 1, 0), len(zs) - 2)
        fz = min(max((z - zs[iz]) / (zs[iz + 1] - zs[iz]), 0.0), 1.0)
        base = (ix * self.ny + iy) * len(zs) + iz
        w = []
        for a in (1 - fx, fx):
            for b in (1 - fy, fy):
                ab = a * b
                w.append(ab * (1 - fz))
                w.append(ab * fz)
        return base, w


def interpolate(values: Array, idx: NDArray[np.intp], w: Array) -> Array:
    """Tri-linear interpolation of flat grid values (n_points, C) with weights from ``weights``."""
    return weighted(values[idx], w)


def weighted(corners: Array, w: Array) -> Array:
    """Tri-linear interpolation from the cells' corner values (K, 8, C) and ``weights``' w."""
    return np.einsum("kj,kjc->kc", w, corners)
