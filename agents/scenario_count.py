"""How many wind scenarios the scenario approach needs: (5.15), its explicit bound, (5.18),
(5.21), and the validation count of Sec. 5.5.4."""

from __future__ import annotations

import math

from scipy.stats import binom


def _check(eps: float, beta: float | None = None) -> None:
    if not 0 < eps < 1:
        raise ValueError(f"epsilon must be in (0, 1), got {eps}")
    if beta is not None and not 0 < beta < 1:
        raise ValueError(f"beta must be in (0, 1), got {beta}")


def n_finite_horizon(eps: float, beta: float, d: int, tight: bool = False) -> int:
    """Smallest N with sum_{i=0}^{d} C(N, i) eps^i (1 - eps)^(N - i) <= beta, (5.15).

    The thesis sums i = 0 ... d (N = 876 for eps = 0.1, beta = 1e-6, d = 48); the tight
    Campi-Garatti condition sums to d - 1 (``tight=True``: N = 863), which is also valid.
    Exact: a bisection on N of the binomial tail, which decreases monotonically in N.
    """
    _check(eps, beta)
    if d < 1:
        raise ValueError(f"d must be >= 1, got {d}")
    k = d - 1 if tight else d

    def ok(n: int) -> bool:
        return binom.cdf(k, n, eps) <= beta

    hi = max(k + 1, n_explicit(eps, beta, d))
    while not ok(hi):
        hi *= 2
    lo = k  # binom.cdf(k, k, eps) = 1 > beta
    while hi - lo > 1:
        mid = (lo + hi) // 2
        lo, hi = (lo, mid) if ok(mid) else (mid, hi)
    return hi


def n_explicit(eps: float, beta: float, d: int) -> int:
    """The explicit sufficient N of [7, 8] quoted below (5.15):
    N >= (d + 1 + ln(1/beta) + sqrt(2 (d + 1) ln(1/beta))) / eps."""
    _check(eps, beta)
    lb = math.log(1.0 / beta)
    return math.ceil((d + 1 + lb + math.sqrt(2 * (d + 1) * lb)) / eps)


def n_receding(eps: float, d: int) -> int:
    """(5.18) N >= d/eps - 1; with d = zeta, the variables of the first-step constraint only,
    it is (5.21) (zeta = 4 for the 2-norm program: N = 39; zeta = 6 component-wise: N = 59)."""
    _check(eps)
    return max(1, math.ceil(d / eps - 1 - 1e-12))


def n_validation(eps_p: float, beta: float) -> int:
    """Np with (1 - eps_p)^Np <= beta, Sec. 5.5.4 (270 for eps_p = 0.05, beta = 1e-6)."""
    _check(eps_p, beta)
    return math.ceil(math.log(beta) / math.log(1 - eps_p))
