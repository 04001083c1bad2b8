"""Wind as a time series, Sec. 5.2.2.1: past winds reconstructed by (5.6), AR(ma) models with a
constant term identified by RLS with forgetting (5.7)-(5.8), the noise-variance estimate, and
scenario generation over the horizon. The three components (x, y, z) are independent models,
handled together as arrays.
"""

from __future__ import annotations

import functools

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]
# the largest impulse response (within the horizon) of an AR model taken as a wind model. The
# early fits of a generated 2-aircraft run reach 10-100 on 91 of 586 steps and still give
# plausible horizons; an explosive one seen on a head-on encounter gave 3651 m/s at the far
# steps. Above 100: Sim 2 (900 steps) has no such step, its results are unchanged.
IMPULSE_MAX = 100.0


def reconstruct_wind(x_prev: Array, x_next: Array, u_prev: Array, ts: float) -> Array:
    """(5.6): w_l = [p_{l+1} - p_l - Ts v_l - Ts^2/2 u_l] / Ts from the linear states (..., 6)
    at l and l+1 and the applied u_l (..., 3)."""
    return (x_next[..., 0:3] - x_prev[..., 0:3] - ts * x_prev[..., 3:6] - 0.5 * ts**2 * u_prev) / ts


@functools.lru_cache(maxsize=8)
def _toeplitz_index(m: int) -> NDArray[np.intp]:
    """(M, M) indices i - l into a coefficient vector of length M + 1 (M: zero above the
    diagonal) that lay it out as a lower-triangular Toeplitz matrix."""
    lags = np.subtract.outer(np.arange(m), np.arange(m))
    out = np.where(lags >= 0, lags, m)
    out.flags.writeable = False
    return out


class ARRLS:
    """AR(ma) + constant for each wind component, identified recursively, (5.7)-(5.8).

    theta (3, ma + 1) with regressor phi_l = [w_{l-1}, ..., w_{l-ma}, 1]. RLS with forgetting
    mu (5.8), printed with S_{j,k} in the denominator where the standard update (and the only
    one that makes theta_k the weighted least-squares estimate) has S_{j,k-1}:
        S_k = (S_{k-1} - S_{k-1} phi phi^T S_{k-1} / (mu + phi^T S_{k-1} phi)) / mu
        theta_k = theta_{k-1} + S_k phi (w - phi^T theta_{k-1}).
    The noise variance lambda^2 = sum mu^(k-i) (w_i - phi_i^T theta_k)^2 / sum mu^(k-i) is kept
    exactly through the discounted sums of w^2, phi w and phi phi^T.
    """

    def __init__(
        self, order: int = 3, forgetting: float = 0.992, s0: float = 1e3, variance: str = "thesis"
    ) -> None:
        if order < 1:
            raise ValueError(f"AR order must be >= 1, got {order}")
        if not 0 < forgetting <= 1:
            raise ValueError(f"forgetting factor must be in (0, 1], got {forgetting}")
        if variance not in ("thesis", "innovations"):
            raise ValueError(f"variance must be 'thesis' or 'innovations', got {variance!r}")
        self.order, self.mu, self.variance = order, forgetting, variance
        self._se2 = np.zeros(3)  # discounted sum of squared a-priori prediction errors
        n = order + 1
        self.theta = np.zeros((3, n))
        self.S = np.tile(np.eye(n) * s0, (3, 1, 1))
        self.history: list[Array] = []  # last `order` stochastic winds, newest last
        self._sw2 = np.zeros(3)
        self._sphiw = np.zeros((3, n))
        self._sphiphi = np.zeros((3, n, n))
        self._sweight = 0.0
        self.n_updates = 0

    def regressor(self, past: list[Array]) -> Array:
        """phi (3, ma + 1) from the newest-last list of past winds (each (3,))."""
        lags = [past[-1 - j] for j in range(self.order)]
        return np.column_stack([*lags, np.ones(3)])

    def update(self, w: Array) -> None:
        """Add one reconstructed stochastic wind sample w (3,) [m/s]."""
        w = np.asarray(w, dtype=float)
        if len(self.history) >= self.order:
            phi = self.regressor(self.history)  # (3, n)
            mu = self.mu
            sphi = np.matmul(self.S, phi[:, :, None])[:, :, 0]  # S phi per component
            denom = mu + np.sum(phi * sphi, axis=1)
            self.S = (self.S - sphi[:, :, None] * sphi[:, None, :] / denom[:, None, None]) / mu
            err = w - np.sum(phi * self.theta, axis=1)  # a-priori (innovation)
            self._se2 = mu * self._se2 + err**2
            self.theta = self.theta + np.matmul(self.S, phi[:, :, None])[:, :, 0] * err[:, None]
            self._sw2 = mu * self._sw2 + w**2
            self._sphiw = mu * self._sphiw + phi * w[:, None]
            self._sphiphi = mu * self._sphiphi + phi[:, :, None] * phi[:, None, :]
            self._sweight = mu * self._sweight + 1.0
            self.n_updates += 1
        self.history.append(w)
        if len(self.history) > self.order:
            self.history.pop(0)

    @property
    def ready(self) -> bool:
        return self.n_updates >= self.order + 1

    def noise_variance(self) -> Array:
        """lambda^2 (3,): by default the thesis' estimate, Sec. 5.2.2.1 (residuals of all past
        data with the current theta); with ``variance="innovations"`` the discounted mean of
        the a-priori one-step prediction errors, the unbiased estimate of the one-step
        prediction variance (the in-sample residuals are smaller than the errors the model
        actually makes one step ahead)."""
        if self._sweight == 0:
            return np.zeros(3)
        if self.variance == "innovations":
            return self._se2 / self._sweight
        th = self.theta
        ss = (
            self._sw2
            - 2 * np.einsum("ci,ci->c", th, self._sphiw)
            + np.einsum("ci,cij,cj->c", th, self._sphiphi, th)
        )
        return np.maximum(ss / self._sweight, 0.0)

    def impulse(self, horizon: int) -> Array:
        """Psi = T^-1 (3, M, M) of :meth:`scenarios`: :func:`impulse_matrices` of this model."""
        return impulse_matrices([self], horizon)[0]

    def scenarios(
        self, n: int, horizon: int, rng: np.random.Generator, psi: Array | None = None
    ) -> Array | None:
        """n realizations (n, horizon, 3) of the stochastic wind at k, ..., k + horizon - 1,
        started from the last reconstructed winds (the model "initialized with the last
        available data").

        The recursion w_i = sum_j a_j w_{i-1-j} + c + lambda e_i of each component is linear:
        T w = r + lambda e, with T the unit lower-triangular Toeplitz matrix of (1, -a_1, ...,
        -a_ma) and r_i = c plus the terms of the past winds. So w = Psi r + lambda Psi e with
        Psi = T^-1, the lower-triangular Toeplitz matrix of the impulse response: all n
        scenarios in one product, instead of a loop over the horizon.

        None when the identified model is explosive: an impulse response above IMPULSE_MAX
        within the horizon (an AR root outside the unit circle; RLS from its diffuse start,
        S_0 = 1e3 I, can give one on the first few samples, and its scenarios then reach
        thousands of m/s at the far steps). ``psi``: :meth:`impulse` of the current model, when
        the host made it for all its agents at once (:func:`impulse_matrices`)."""
        lam = np.sqrt(self.noise_variance())
        e = rng.standard_normal((horizon, n, 3))  # the same draws, in the same order
        ma = self.order
        a, c = self.theta[:, :ma], self.theta[:, ma]
        if psi is None:
            psi = self.impulse(horizon)
        if np.abs(psi[:, :, 0]).max() > IMPULSE_MAX:
            return None
        r = np.repeat(c[:, None], horizon, axis=1)
        past = self.history[::-1]  # w_{k-1}, w_{k-2}, ...; missing ones are 0
        for i in range(min(ma, horizon)):  # w_{k+i-1-j} is a past wind for j >= i
            for j in range(i, min(ma, i + len(past))):
                r[:, i] += a[:, j] * past[j - i]
        free = np.matmul(psi, r[:, :, None])[:, :, 0]  # (3, M)
        noise = np.matmul(psi * lam[:, None, None], e.transpose(2, 0, 1))  # (3, M, n)
        return (noise + free[:, :, None]).transpose(2, 1, 0)


def impulse_matrices(models: list[ARRLS], horizon: int) -> list[Array]:
    """Each model's Psi = T^-1 (3, M, M), the lower-triangular Toeplitz matrix of its impulse
    response (:meth:`ARRLS.scenarios`), in one inversion of all the T (LAPACK inverts each
    matrix on its own: a model's Psi is the same bits alone or among others)."""
    if not models:
        return []
    g = np.zeros((len(models), 3, horizon + 1))  # g[..., horizon] stays 0: the upper triangle
    g[:, :, 0] = 1.0
    for gi, ar in zip(g, models, strict=True):
        ma = ar.order
        gi[:, 1 : min(ma, horizon) + 1] = -ar.theta[:, :ma][:, :horizon]
    psi = np.linalg.inv(g[:, :, _toeplitz_index(horizon)].reshape(-1, horizon, horizon))
    return list(psi.reshape(len(models), 3, horizon, horizon))
