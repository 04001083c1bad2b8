"""MPC-side wind models built on the random field's covariance (2.12), Sec. 5.2.2.2-5.2.2.3.

The agent knows the model of the field (its parameters), never the truth realization: it
conditions that model on the winds it reconstructed along its own past positions (5.6).

- :class:`FieldReconstruction`, (5.10)-(5.11): the lower-triangular Q of the thesis, built
  coefficient by coefficient so that [past; future] winds have the covariance (2.12), is the
  Cholesky factor of their joint covariance. Recovering V from the past data by inverting Q and
  drawing the new v's is therefore sampling the future winds from their Gaussian distribution
  conditioned on the past: that is how it is computed here (same distribution, one Cholesky).
  The future positions are those of the previous MPC solution, as in the thesis.
- :func:`ar1_parameters`, (5.12): a = k(z1)/k(z0) exp(-s1 Ts) exp(-s2 |dxy|) exp(-s3 |dz|) and
  the noise *variance* lambda^2 = k(z0)^2 (1 - a^2) (the text prints lambda = k^2 (1 - a^2),
  which is the variance: E[w^2] = lambda^2/(1 - a^2) must equal k(z0)^2).
"""

from __future__ import annotations

from dataclasses import KW_ONLY, dataclass

import numpy as np
from numpy.typing import NDArray

from agents.units import MS_PER_KMH

Array = NDArray[np.float64]


@dataclass(frozen=True)
class FieldModel:
    """Parameters of (2.12) (Sec. 5.5 values by default): s1 in 1/s, s2 and s3 in 1/m;
    k(z) = scale (k_slope z_km + k0) in km/h, kz = kz_factor k. The truth field of the world
    (fleet.world.wind.stochastic) uses the same class."""

    sigma1: float = 6e-4
    sigma2: float = 1.6e-5
    sigma3: float = 1.5e-4
    sigma1z: float = 6e-4
    _: KW_ONLY
    sigma2z: float = 1.5e-4
    sigma3z: float = 1.6e-5
    k_slope_kmh_per_km: float = 1.0 / 3.0
    k0_kmh: float = 5.0
    kz_factor: float = 0.5  # kz(z) = 0.5 (z/3 + 5)
    scale: float = 1.0  # multiplies k and kz

    def std_ms(self, z_m: Array) -> Array:
        """k(z) in m/s."""
        return (
            self.scale
            * (self.k_slope_kmh_per_km * np.asarray(z_m) / 1000.0 + self.k0_kmh)
            * MS_PER_KMH
        )

    def std_z_ms(self, z_m: Array) -> Array:
        """kz(z) in m/s."""
        return self.kz_factor * self.std_ms(z_m)

    def std(self, z_m: Array) -> tuple[Array, Array]:
        """(k(z), kz(z)) in m/s."""
        return self.std_ms(z_m), self.std_z_ms(z_m)

    def covariance(self, pos: Array, t: Array) -> tuple[Array, Array]:
        """Covariances (n, n) of the horizontal and of the vertical components at points
        ``pos`` (n, 3) and times ``t`` (n,), by (2.12)."""
        dxy = np.hypot(pos[:, None, 0] - pos[None, :, 0], pos[:, None, 1] - pos[None, :, 1])
        dz = np.abs(pos[:, None, 2] - pos[None, :, 2])
        dt = np.abs(t[:, None] - t[None, :])
        k, kz = self.std(pos[:, 2])
        ch = np.outer(k, k) * np.exp(-self.sigma1 * dt - self.sigma2 * dxy - self.sigma3 * dz)
        cz = np.outer(kz, kz) * np.exp(-self.sigma1z * dt - self.sigma2z * dxy - self.sigma3z * dz)
        return ch, cz


def ar1_parameters(model: FieldModel, p0: Array, p1: Array, ts: float) -> tuple[Array, Array]:
    """(5.12): (a, lambda^2) for the (x, y, z) components, (3,) each, from the current
    position p0 and the next one p1 (one step ahead)."""
    k0, kz0 = model.std(p0[2])
    k1, kz1 = model.std(p1[2])
    dxy = float(np.hypot(*(p1[:2] - p0[:2])))
    dz = abs(float(p1[2] - p0[2]))
    a = k1 / k0 * np.exp(-model.sigma1 * ts - model.sigma2 * dxy - model.sigma3 * dz)
    az = kz1 / kz0 * np.exp(-model.sigma1z * ts - model.sigma2z * dxy - model.sigma3z * dz)
    aa = np.array([a, a, az])
    lam2 = np.array([k0**2, k0**2, kz0**2]) * (1 - aa**2)
    return aa, lam2


def ar1_scenarios(
    model: FieldModel,
    w_last: Array,
    p0: Array,
    p1: Array,
    ts: float,
    n: int,
    horizon: int,
    rng: np.random.Generator,
) -> Array:
    """n realizations (n, horizon, 3) of the stochastic wind at k..k+M-1 from the AR(1)
    approximation (5.12), started from the last reconstructed stochastic wind w_{k-1}."""
    a, lam2 = ar1_parameters(model, p0, p1, ts)
    out = np.empty((n, horizon, 3))
    w = np.broadcast_to(np.asarray(w_last, dtype=float), (n, 3))
    e = rng.standard_normal((horizon, n, 3))
    for i in range(horizon):
        w = a * w + np.sqrt(lam2) * e[i]
        out[:, i] = w
    return out


class FieldReconstruction:
    """(5.10)-(5.11): future stochastic winds conditioned on the last ``n_past`` reconstructed
    ones, at their known positions and times."""

    def __init__(self, model: FieldModel, n_past: int = 10) -> None:
        if n_past < 1:
            raise ValueError(f"n_past must be >= 1, got {n_past}")
        self.model, self.n_past = model, int(n_past)
        self.past: list[tuple[Array, float, Array]] = []  # (position, time, wind (3,))

    def update(self, position: Array, t: float, w: Array) -> None:
        self.past.append((np.asarray(position, float).copy(), float(t), np.asarray(w, float)))
        if len(self.past) > self.n_past:
            self.past.pop(0)

    @property
    def ready(self) -> bool:
        return len(self.past) >= 2

    def scenarios(
        self, future_pos: Array, future_t: Array, n: int, rng: np.random.Generator
    ) -> Array:
        """n realizations (n, M, 3) at the future positions (M, 3) and times (M,)."""
        pp = np.array([p for p, _, _ in self.past])
        tp = np.array([t for _, t, _ in self.past])
        wp = np.array([w for _, _, w in self.past])  # (P, 3)
        pos = np.vstack([pp, future_pos])
        t = np.concatenate([tp, future_t])
        npast, m = len(pp), len(future_t)
        out = np.empty((n, m, 3))
        for comp, cov in zip(((0, 1), (2,)), self.model.covariance(pos, t), strict=True):
            c_pp = cov[:npast, :npast] + 1e-10 * np.eye(npast) * cov[0, 0]
            c_fp = cov[npast:, :npast]
            c_ff = cov[npast:, npast:]
            gain = np.linalg.solve(c_pp, c_fp.T).T  # (M, P)
            cond = c_ff - gain @ c_fp.T
            lf = np.linalg.cholesky(cond + 1e-10 * np.eye(m) * max(cond.trace() / m, 1e-12))
            for c in comp:
                mean = gain @ wp[:, c]
                out[:, :, c] = mean[None, :] + rng.standard_normal((n, m)) @ lf.T
        return out
