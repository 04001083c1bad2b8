"""The three motion primitives of Sec. 4.2.1, parameterized by arc length, vectorized.

- ``straight`` (4.1): constant heading psi and path angle gamma.
- ``heading`` adjustment Cxy (4.4): a helix, i.e. a horizontal circle of radius R flown at
  constant gamma; ``turn`` = +1 counter-clockwise (psi increasing), -1 clockwise.
- ``path_angle`` adjustment Cz (4.10): an arc of radius R_gamma in the vertical plane of the
  (constant) heading; ``turn`` = +1 increasing gamma, -1 decreasing.

The thesis parameterizes each primitive by an angle s; here the parameter is the arc length
sigma directly, which makes (4.72) trivial: sigma = sqrt(R^2 + a^2) (s - s_I) for Cxy,
R_gamma (s - s_I) for Cz, sqrt(mx^2 + my^2 + mz^2) s for R. The two k coefficients of (4.10)
(printed both as "k" by the extraction, k^2 + kbar^2 = 1) are cos(psi), sin(psi) here.
"""

from __future__ import annotations

from dataclasses import KW_ONLY, dataclass

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]

KINDS = ("straight", "heading", "path_angle")
STRAIGHT, HEADING, PATH_ANGLE = range(3)


@dataclass(frozen=True)
class Primitive:
    """One primitive: its start point and direction, length and (for arcs) radius and turn."""

    kind: int  # STRAIGHT | HEADING | PATH_ANGLE
    p0: tuple[float, float, float]
    psi0: float
    gamma0: float
    _: KW_ONLY
    length: float
    radius: float = 0.0
    turn: int = 0

    @property
    def kind_name(self) -> str:
        return KINDS[self.kind]

    def end(self) -> tuple[Array, float, float]:
        """(position, psi, gamma) at the end."""
        ev = evaluate(
            PrimitiveArrays.of([self]), np.zeros(1, dtype=np.intp), np.array([self.length])
        )
        return ev.position[0], float(ev.psi[0]), float(ev.gamma[0])


@dataclass(frozen=True)
class PrimitiveArrays:
    """Primitives as parallel arrays (for vectorized evaluation)."""

    kind: NDArray[np.intp]
    p0: Array  # (n, 3)
    psi0: Array
    gamma0: Array
    _: KW_ONLY
    length: Array
    radius: Array
    turn: Array

    @classmethod
    def of(cls, prims: list[Primitive]) -> PrimitiveArrays:
        return cls(
            kind=np.array([p.kind for p in prims], dtype=np.intp),
            p0=np.array([p.p0 for p in prims], dtype=float).reshape(-1, 3),
            psi0=np.array([p.psi0 for p in prims], dtype=float),
            gamma0=np.array([p.gamma0 for p in prims], dtype=float),
            length=np.array([p.length for p in prims], dtype=float),
            radius=np.array([p.radius for p in prims], dtype=float),
            turn=np.array([p.turn for p in prims], dtype=float),
        )


@dataclass(frozen=True)
class Evaluation:
    position: Array  # (n, 3)
    psi: Array  # (n,)
    gamma: Array  # (n,)
    tangent: Array  # (n, 3): unit velocity direction
    _: KW_ONLY
    curvature: Array  # (n, 3): d tangent / d sigma


def evaluate(prims: PrimitiveArrays, index: NDArray[np.intp], sigma: Array) -> Evaluation:
    """Evaluate primitive ``index[i]`` at local arc length ``sigma[i]`` (0 <= sigma <= length)."""
    kind = prims.kind[index]
    p0 = prims.p0[index]
    psi0, gam0 = prims.psi0[index], prims.gamma0[index]
    rad, turn = prims.radius[index], prims.turn[index]
    sigma = np.asarray(sigma, dtype=float)
    n = len(sigma)
    psi, gam = psi0.copy(), gam0.copy()
    pos = np.empty((n, 3))
    curv = np.zeros((n, 3))

    s = kind == STRAIGHT  # each kind only where present: most calls hold one or two
    if s.any():
        cg, sg = np.cos(gam0[s]), np.sin(gam0[s])
        pos[s, 0] = p0[s, 0] + sigma[s] * cg * np.cos(psi0[s])
        pos[s, 1] = p0[s, 1] + sigma[s] * cg * np.sin(psi0[s])
        pos[s, 2] = p0[s, 2] + sigma[s] * sg

    h = kind == HEADING  # helix: horizontal circle of radius R at constant gamma
    if h.any():
        cg = np.cos(gam0[h])
        dpsi_ds = turn[h] * cg / rad[h]
        psi[h] = psi0[h] + dpsi_ds * sigma[h]
        pos[h, 0] = p0[h, 0] + turn[h] * rad[h] * (np.sin(psi[h]) - np.sin(psi0[h]))
        pos[h, 1] = p0[h, 1] - turn[h] * rad[h] * (np.cos(psi[h]) - np.cos(psi0[h]))
        pos[h, 2] = p0[h, 2] + sigma[h] * np.sin(gam0[h])
        curv[h, 0] = -dpsi_ds * cg * np.sin(psi[h])
        curv[h, 1] = dpsi_ds * cg * np.cos(psi[h])

    v = kind == PATH_ANGLE  # vertical arc of radius R_gamma at constant heading
    if v.any():
        dg_ds = turn[v] / rad[v]
        gam[v] = gam0[v] + dg_ds * sigma[v]
        horiz = turn[v] * rad[v] * (np.sin(gam[v]) - np.sin(gam0[v]))
        pos[v, 0] = p0[v, 0] + horiz * np.cos(psi0[v])
        pos[v, 1] = p0[v, 1] + horiz * np.sin(psi0[v])
        pos[v, 2] = p0[v, 2] + turn[v] * rad[v] * (np.cos(gam0[v]) - np.cos(gam[v]))
        curv[v, 0] = -dg_ds * np.sin(gam[v]) * np.cos(psi0[v])
        curv[v, 1] = -dg_ds * np.sin(gam[v]) * np.sin(psi0[v])
        curv[v, 2] = dg_ds * np.cos(gam[v])

    tangent = np.column_stack([np.cos(gam) * np.cos(psi), np.cos(gam) * np.sin(psi), np.sin(gam)])
    return Evaluation(pos, psi, gam, tangent, curvature=curv)


def heading_arc_displacement(psi_a: Array, dpsi: Array, radius: float) -> tuple[Array, Array]:
    """Horizontal displacement (dx, dy) of a turn from heading psi_a by signed angle dpsi."""
    d = np.sign(dpsi)
    psi_b = psi_a + dpsi
    return (
        d * radius * (np.sin(psi_b) - np.sin(psi_a)),
        -d * radius * (np.cos(psi_b) - np.cos(psi_a)),
    )
