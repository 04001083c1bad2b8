"""A fixed sparsity pattern for a solver that is set up once and updated in place.

Blocks of (row, col) coordinates are registered once; :meth:`SparsePattern.build` turns them
into a CSC matrix whose structural zeros are stored explicitly, and gives every block the
positions of its entries in the CSC ``data`` array. Each step then writes values through that
index map (``data[block] = values``) without rebuilding the matrix, so the pattern a sparse
factorization was analysed for never changes.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import sparse

Index = NDArray[np.intp]


class SparsePattern:
    """Coordinates of a matrix's entries, grouped in named blocks."""

    def __init__(self, n_rows: int, n_cols: int) -> None:
        self.shape = (int(n_rows), int(n_cols))
        self._rows: list[Index] = []
        self._cols: list[Index] = []
        self._shapes: list[tuple[int, ...]] = []
        self.matrix: sparse.csc_matrix | None = None
        self.index: list[Index] = []

    def add(self, rows: ArrayLike, cols: ArrayLike) -> int:
        """Register the entries (rows[k], cols[k]) (broadcast together); returns the block id.
        ``index[id]`` has the broadcast shape, so values of that shape fill the block."""
        r, c = np.broadcast_arrays(np.asarray(rows, dtype=np.intp), np.asarray(cols, dtype=np.intp))
        if r.size and (
            r.min() < 0 or r.max() >= self.shape[0] or c.min() < 0 or c.max() >= self.shape[1]
        ):
            raise ValueError(f"entries outside the {self.shape} matrix")
        self._rows.append(r.ravel().copy())
        self._cols.append(c.ravel().copy())
        self._shapes.append(r.shape)
        return len(self._rows) - 1

    def build(self) -> sparse.csc_matrix:
        """The CSC matrix (all values 0, every registered entry stored) and the index map."""
        rows = np.concatenate(self._rows) if self._rows else np.zeros(0, np.intp)
        cols = np.concatenate(self._cols) if self._cols else np.zeros(0, np.intp)
        order = np.lexsort((rows, cols))  # CSC: by column, then row
        r_sorted, c_sorted = rows[order], cols[order]
        dup = (np.diff(r_sorted) == 0) & (np.diff(c_sorted) == 0)
        if np.any(dup):
            k = int(np.flatnonzero(dup)[0])
            raise ValueError(f"entry ({r_sorted[k]}, {c_sorted[k]}) registered twice")
        indptr = np.zeros(self.shape[1] + 1, dtype=np.int32)
        np.add.at(indptr, c_sorted + 1, 1)
        indptr = np.cumsum(indptr).astype(np.int32)
        data = np.zeros(len(rows))
        self.matrix = sparse.csc_matrix(
            (data, r_sorted.astype(np.int32), indptr), shape=self.shape, copy=False
        )
        position = np.empty(len(rows), dtype=np.intp)
        position[order] = np.arange(len(rows))
        self.index = []
        start = 0
        for shape, r in zip(self._shapes, self._rows, strict=True):
            self.index.append(position[start : start + len(r)].reshape(shape))
            start += len(r)
        return self.matrix

    @property
    def data(self) -> NDArray[np.float64]:
        """The CSC values, in place (write through ``index``)."""
        assert self.matrix is not None, "build() first"
        return self.matrix.data
