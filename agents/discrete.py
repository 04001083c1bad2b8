"""The discrete-time double integrator (3.32): x_{k+1} = A x_k + B u_k + Bw w_k."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]


@dataclass(frozen=True)
class DiscreteModel:
    """Matrices of (3.32) for sampling time Ts [s]; identical for both aircraft models."""

    ts: float
    A: Array  # (6, 6)
    B: Array  # (6, 3)
    Bw: Array  # (6, 3)

    @classmethod
    def build(cls, ts: float) -> DiscreteModel:
        if not ts > 0:
            raise ValueError(f"sampling time must be positive, got {ts}")
        i3, z3 = np.eye(3), np.zeros((3, 3))
        a = np.block([[i3, ts * i3], [z3, i3]])
        b = np.vstack([ts**2 / 2 * i3, ts * i3])
        bw = np.vstack([ts * i3, z3])
        for m in (a, b, bw):
            m.flags.writeable = False
        return cls(ts=ts, A=a, B=b, Bw=bw)

    def step(self, x: Array, u: Array, w: Array | None = None) -> Array:
        """One step for many aircraft: x (..., 6), u (..., 3), w (..., 3)."""
        out = x @ self.A.T + u @ self.B.T
        if w is not None:
            out = out + w @ self.Bw.T
        return out


def predict(x: Array, u: Array, ts: float) -> tuple[Array, Array]:
    """Positions and air velocities at steps 1..M (each (M, 3)) of (3.32) with no wind, from the
    linear state x (6,) and the inputs u (M, 3) of steps 0..M-1."""
    v = x[3:6] + ts * np.cumsum(u, axis=0)
    v_prev = np.vstack([x[None, 3:6], v[:-1]])
    p = x[0:3] + np.cumsum(ts * v_prev + 0.5 * ts**2 * u, axis=0)
    return p, v
