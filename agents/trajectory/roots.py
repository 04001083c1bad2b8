"""A vectorized bracketed root finder: Chandrupatla's method, step for step as in SciPy's
``scipy.optimize.elementwise.find_root`` (same iterates, same termination tests), without its
array-API machinery, which dominated the cost on the generator's small arrays.

Chandrupatla, T. R. (1997), "A new hybrid quadratic/bisection algorithm for finding the zero of
a nonlinear function without using derivatives", Adv. Eng. Software 28(3), 145-149.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from agents.trajectory.primitives import Array

MAX_ITER = 2046  # SciPy's default: the bisections possible between the normal float64 numbers


@dataclass(frozen=True)
class RootResult:
    x: Array  # the root (the bracket end with the smaller |f|); NaN on a bracket error
    f_x: Array
    success: Array  # converged to the tolerances


def find_root(
    f: Callable[..., Array],
    a: Array,
    b: Array,
    args: tuple[Array, ...] = (),
    *,
    xatol: float,
    xrtol: float,
    fatol: float,
) -> RootResult:
    """Roots of the elementwise ``f(x, *args)`` in the brackets [a, b] (1-D arrays).

    Converged when |f(x_min)| <= fatol or |x_r - x_l| < |x_min| xrtol + xatol, x_min being the
    bracket end with the smaller |f| (frtol = 0). An element whose ends have the same sign, or
    whose values are both NaN, fails with x = NaN."""
    x1 = np.array(a, dtype=float)
    x2 = np.array(b, dtype=float)
    args = tuple(np.asarray(g) for g in args)
    n = x1.size
    res_x = np.full(n, np.nan)
    res_f = np.full(n, np.nan)
    res_ok = np.zeros(n, dtype=bool)
    active = np.arange(n)
    if n == 0:
        return RootResult(res_x, res_f, res_ok)
    f1, f2 = f(x1, *args), f(x2, *args)
    # SciPy's fatol + frtol min(|f(a)|, |f(b)|) with frtol = 0: NaN (the |f| test off) where an
    # initial value is NaN or infinite
    fatol_x = fatol + 0.0 * np.minimum(np.abs(f1), np.abs(f2))
    x3 = f3 = np.empty(0)
    t: Array | float = 0.5
    for it in range(MAX_ITER + 1):
        if it > 0:  # one step: the new point replaces the end of its sign (Fig. 1 of the paper)
            x = x1 + t * (x2 - x1)
            fx = f(x, *args)
            x3, f3 = x2.copy(), f2.copy()
            same = np.sign(fx) == np.sign(f1)
            x3[same], f3[same] = x1[same], f1[same]
            x2[~same], f2[~same] = x1[~same], f1[~same]
            x1, f1 = x, fx
        # termination, in SciPy's order (a converged bracket overrides an error status)
        better = np.abs(f1) < np.abs(f2)
        xmin = np.where(better, x1, x2)
        fmin = np.where(better, f1, f2)
        stop = np.abs(fmin) <= fatol_x
        ok = stop.copy()
        bad = ((np.sign(f1) == np.sign(f2)) | ~(np.isfinite(x1) & np.isfinite(x2))) & ~stop
        bad |= np.isnan(f1) & np.isnan(f2) & ~stop
        xmin[bad] = np.nan
        fmin[bad] = np.nan
        stop |= bad
        dx = np.abs(x2 - x1)
        tol = np.abs(xmin) * xrtol + xatol
        small = dx < tol
        ok |= small
        stop |= small
        if it == MAX_ITER:
            stop[:] = True
        if np.any(stop):
            idx = active[stop]
            res_x[idx], res_f[idx], res_ok[idx] = xmin[stop], fmin[stop], ok[stop]
            keep = ~stop
            active = active[keep]
            if active.size == 0:
                break
            x1, f1, x2, f2 = x1[keep], f1[keep], x2[keep], f2[keep]
            dx, tol, fatol_x = dx[keep], tol[keep], fatol_x[keep]
            if it > 0:
                x3, f3 = x3[keep], f3[keep]
            args = tuple(g[keep] for g in args)
        if it == 0:
            continue  # the first step bisects
        # inverse quadratic interpolation where it is safe (eq. 1 of the paper), else bisection
        with np.errstate(divide="ignore", invalid="ignore"):
            xi1 = (x1 - x2) / (x3 - x2)
            phi1 = (f1 - f2) / (f3 - f2)
            alpha = (x3 - x1) / (x2 - x1)
            iqi = ((1 - np.sqrt(1 - xi1)) < phi1) & (phi1 < np.sqrt(xi1))
            t = np.full_like(x1, 0.5)
            f1j, f2j, f3j, aj = f1[iqi], f2[iqi], f3[iqi], alpha[iqi]
            t[iqi] = f1j / (f1j - f2j) * f3j / (f3j - f2j) - aj * f1j / (f3j - f1j) * f2j / (
                f2j - f3j
            )
            tl = 0.5 * tol / dx
        t = np.clip(t, tl, 1 - tl)
    return RootResult(res_x, res_f, res_ok)
