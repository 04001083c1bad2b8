"""Exact feedback linearization of (2.2) and (2.3): Sec. 3.1 (3.1)-(3.12), Sec. 3.2 (3.13)-(3.31).

The new inputs u = (u1, u2, u3) are the air-relative Cartesian accelerations, i.e. the time
derivatives of x4, x5, x6 in (3.3)/(3.15); with them both models become the double integrator
(3.11)/(3.31). Everything is vectorized over the leading axes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import elementwise

from agents.atmosphere import G0, isa_density, isa_density_at
from agents.models import GAMMA, MASS, PSI, V, Z, complex_drag_lift, rates, simple_kd
from agents.params import AircraftParams

Array = NDArray[np.float64]

# alpha is searched first in a bracket covering every flyable angle of attack; only if that
# bracket holds no sign change is the whole domain (-pi/2, pi/2) of (3.27) used.
ALPHA_BRACKET_RAD = 0.35
_ALPHA_EDGE = np.pi / 2 - 1e-9


def accelerations(
    v: Array, psi: Array, gam: Array, vdot: Array, psidot: Array, gamdot: Array
) -> Array:
    """u = d/dt (V cos psi cos gamma, V sin psi cos gamma, V sin gamma): (3.4), (3.18)."""
    cp, sp, cg, sg = np.cos(psi), np.sin(psi), np.cos(gam), np.sin(gam)
    u = np.empty(np.shape(v) + (3,))
    u[..., 0] = vdot * cp * cg - v * cg * sp * psidot - v * cp * sg * gamdot
    u[..., 1] = vdot * sp * cg + v * cg * cp * psidot - v * sp * sg * gamdot
    u[..., 2] = vdot * sg + v * cg * gamdot
    return u


def forward(state: Array, inputs: Array, p: AircraftParams) -> Array:
    """Original inputs -> u, for the model named by ``p.model`` (..., 3)."""
    vdot, psidot, gamdot = rates(state, inputs, p)
    return accelerations(state[..., V], state[..., PSI], state[..., GAMMA], vdot, psidot, gamdot)


def _tau_nu(state: Array, u: Array) -> tuple[Array, Array, Array]:
    """tau (3.7)/(3.23) and nu1, nu2 (3.24)."""
    psi, gam = state[..., PSI], state[..., GAMMA]
    cp, sp, cg, sg = np.cos(psi), np.sin(psi), np.cos(gam), np.sin(gam)
    u1, u2, u3 = u[..., 0], u[..., 1], u[..., 2]
    tau = cg * (u1 * cp + u2 * sp) + u3 * sg
    nu1 = u3 - tau * sg + G0 * cg**2
    nu2 = -u1 * sp + u2 * cp
    return tau, nu1, nu2


@dataclass(frozen=True)
class InverseResult:
    """Original inputs from u, with diagnostics. ``inputs`` follows agents.models' layout."""

    inputs: Array  # (..., 4)
    tau: Array  # longitudinal acceleration V' [m/s^2]
    well_posed: Array  # bool: (3.28) holds and not (nu1 = 0, nu2 != 0) (complex) / True (simple)
    converged: Array  # bool: alpha root found (complex) / always True (simple)

    @property
    def thrust_positive(self) -> Array:
        """T > 0: the root of (3.27) is unique only then (Sec. 3.2), and T >= 0 is the domain of
        (2.1)-(2.3); the convexified thrust constraints (Sec. 3.3) are what enforce it."""
        return self.inputs[..., 0] > 0

    @property
    def valid(self) -> Array:
        return self.well_posed & self.converged & self.thrust_positive


def inverse_simple(state: Array, u: Array, p: AircraftParams) -> InverseResult:
    """u -> (T, phi, gamma, gamma_rate) for the simple model, (3.6)-(3.10).

    gamma is the current path angle arcsin(x6/V) (3.10); its rate follows from (3.4c).
    """
    z, v, gam, m = state[..., Z], state[..., V], state[..., GAMMA], state[..., MASS]
    tau, _, nu2 = _tau_nu(state, u)
    cg = np.cos(gam)
    phi = np.arctan(nu2 / (G0 * cg))  # (3.6), (3.9)
    gamdot = (u[..., 2] - tau * np.sin(gam)) / (v * cg)  # (3.4c)
    thrust = simple_kd(z, v, phi, m, p) * v**2 + m * G0 * np.sin(gam) + m * tau  # (3.8)
    inputs = np.stack([thrust, phi, np.broadcast_to(gam, thrust.shape), gamdot], axis=-1)
    ones = np.ones(np.shape(thrust), dtype=bool)
    return InverseResult(inputs=inputs, tau=tau, well_posed=ones, converged=ones)


def well_posed(state: Array, tau: Array, p: AircraftParams) -> Array:
    """Condition (3.28): m (tau + g sin gamma) > (-(pi/2)^2 b2 + (pi/2) b1 - 1) 1/2 rho S V^2 Cd."""
    z, v, gam, m = state[..., Z], state[..., V], state[..., GAMMA], state[..., MASS]
    half = np.pi / 2
    qs = 0.5 * isa_density(z) * p.wing_area_m2 * v**2
    return m * (tau + G0 * np.sin(gam)) > (-(half**2) * p.b2 + half * p.b1 - 1.0) * qs * p.cd


def _alpha_residual(alpha, lhs, qs, m_tau_g, cd, cl, b1, b2, a):
    """Right-hand side minus left-hand side of (3.27)."""
    rhs = qs * cl * (1.0 + a * alpha) + (
        m_tau_g + qs * cd * (1.0 + b1 * alpha + b2 * alpha**2)
    ) * np.tan(alpha)
    return rhs - lhs


def _alpha_residual_and_slope(alpha, lhs, qs, m_tau_g, cd, cl, b1, b2, a):  # noqa: ANN001, ANN202
    """(3.27) residual and its derivative (3.29)."""
    t = np.tan(alpha)
    quad = m_tau_g + qs * cd * (1.0 + b1 * alpha + b2 * alpha**2)
    f = qs * cl * (1.0 + a * alpha) + quad * t - lhs
    df = qs * cl * a + quad / np.cos(alpha) ** 2 + qs * cd * (b1 + 2 * b2 * alpha) * t
    return f, df


def _newton_in_bracket(lo: Array, hi: Array, args: tuple, iters: int = 40) -> tuple[Array, Array]:
    """Safeguarded Newton on (3.27) inside [lo, hi] (a sign-changing bracket): a Newton step
    that leaves the bracket is replaced by bisection, and the bracket shrinks every step.
    Converged where the step is below 1e-15 rad (or the residual is exactly 0)."""
    lo, hi = lo.copy(), hi.copy()
    f_lo = _alpha_residual(lo, *args)
    x = np.clip(np.zeros_like(lo), lo, hi)
    done = np.zeros(lo.shape, dtype=bool)
    for _ in range(iters):
        f, df = _alpha_residual_and_slope(x, *args)
        done |= f == 0  # an exact root: keep it
        left = np.sign(f) == np.sign(f_lo)
        lo = np.where(left & ~done, x, lo)
        f_lo = np.where(left & ~done, f, f_lo)
        hi = np.where(~left & ~done, x, hi)
        with np.errstate(divide="ignore", invalid="ignore"):
            xn = x - f / df
        bad = ~np.isfinite(xn) | (xn < lo) | (xn > hi)
        xn = np.where(bad, 0.5 * (lo + hi), xn)
        step = np.abs(xn - x)
        x = np.where(done, x, xn)
        done |= step < 1e-15
        if np.all(done):
            break
    return x, done


NEWTON_ITERS = 12


def inverse_complex(state: Array, u: Array, p: AircraftParams) -> InverseResult:
    """u -> (T, phi, alpha) for the complex model: tau (3.23), phi (3.25), alpha (3.27), T (3.13).

    alpha is found by a safeguarded Newton iteration inside a sign-changing bracket (Newton
    steps with the derivative (3.29), bisection whenever a step would leave the bracket), with
    Chandrupatla's method (scipy.optimize.elementwise.find_root) as the fallback, instead of
    the thesis' bisection: same root, guaranteed bracket, vectorized over aircraft.
    """
    z, v, gam, m = state[..., Z], state[..., V], state[..., GAMMA], state[..., MASS]
    tau, nu1, nu2 = _tau_nu(state, u)
    cg, sg = np.cos(gam), np.sin(gam)
    both_zero = (nu1 == 0) & (nu2 == 0)
    with np.errstate(divide="ignore", invalid="ignore"):
        phi = np.where(both_zero, 0.0, np.arctan(nu2 * cg / nu1))  # (3.25)
    lhs = m * np.sqrt(nu1**2 / cg**2 + nu2**2) * np.sign(nu1)  # (3.26)
    qs = 0.5 * isa_density(z) * p.wing_area_m2 * v**2
    m_tau_g = m * tau + G0 * m * sg
    shape = np.shape(tau)
    coef = [
        np.broadcast_to(np.asarray(c, dtype=float), shape) for c in (p.cd, p.cl, p.b1, p.b2, p.a)
    ]
    args = (lhs, qs, m_tau_g, *coef)

    lo = np.full(shape, -ALPHA_BRACKET_RAD)
    hi = np.full(shape, ALPHA_BRACKET_RAD)
    f_lo = _alpha_residual(lo, *args)
    f_hi = _alpha_residual(hi, *args)
    narrow_ok = np.sign(f_lo) * np.sign(f_hi) <= 0
    lo = np.where(narrow_ok, lo, -_ALPHA_EDGE)
    hi = np.where(narrow_ok, hi, _ALPHA_EDGE)
    alpha, converged = _newton_in_bracket(lo, hi, args)
    if not np.all(converged):  # rare: Chandrupatla's method on the same brackets
        tol = {"xatol": 1e-15, "xrtol": 4 * np.finfo(float).eps, "fatol": 0.0, "frtol": 0.0}
        bad = ~converged
        res = elementwise.find_root(
            _alpha_residual, (lo[bad], hi[bad]), args=tuple(a[bad] for a in args), tolerances=tol
        )
        alpha[bad] = res.x
        converged[bad] = res.success
    drag, _ = complex_drag_lift(z, v, alpha, p)
    thrust = (drag + m * G0 * sg + tau * m) / np.cos(alpha)  # (3.13)
    inputs = np.stack([thrust, phi, alpha, np.zeros(shape)], axis=-1)
    # nu1 = 0 with nu2 != 0 would need phi = +-pi/2, outside the domain (below (3.25))
    singular = (nu1 == 0) & (nu2 != 0)
    return InverseResult(
        inputs=inputs,
        tau=tau,
        well_posed=well_posed(state, tau, p) & ~singular,
        converged=converged & np.isfinite(alpha),
    )


def inverse(state: Array, u: Array, p: AircraftParams) -> InverseResult:
    """u -> original inputs for the model named by ``p.model``."""
    if p.model == "simple":
        return inverse_simple(state, u, p)
    return inverse_complex(state, u, p)


def alpha_coefficients(qs: float, p: AircraftParams) -> tuple[float, float, float, float, float]:
    """(A, B, qs Cd, E, F) of :func:`alpha_root`'s form of (3.27) at one value of qs (C is m tau
    + m g sin(gamma) + qs Cd): what every root at the same state shares."""
    qcd = qs * p.cd
    return qs * p.cl, qs * p.cl * p.a, qcd, qcd * p.b1, qcd * p.b2


def alpha_root(
    lhs: float,
    qs: float,
    m_tau_g: float,
    p: AircraftParams,
    start: float | None = None,
    coefs: tuple[float, float, float, float, float] | None = None,
) -> float | None:
    """alpha solving (3.27) by plain Newton steps with the slope (3.29), in scalar arithmetic,
    from ``start`` or the linearization of (3.27) at alpha = 0, for points well inside the
    flight envelope (the convexified rows' acceleration box). With t = tan(alpha), (3.27)
    reads A + B alpha + (C + E alpha + F alpha^2) t = lhs, A = qs Cl, B = qs Cl a, C = m tau +
    m g sin(gamma) + qs Cd, E = qs Cd b1, F = qs Cd b2. None where the step does not fall
    below 1e-15 rad inside the bracket of :func:`inverse_complex` (which then decides).
    ``coefs``: :func:`alpha_coefficients` at this qs, if already at hand."""
    a0, b0, qcd, e0, f0 = alpha_coefficients(qs, p) if coefs is None else coefs
    c0 = m_tau_g + qcd
    rhs = lhs - a0
    alpha = rhs / (b0 + c0) if start is None else start
    for _ in range(NEWTON_ITERS):
        t = math.tan(alpha)
        quad = c0 + alpha * (e0 + f0 * alpha)
        slope = b0 + quad * (1.0 + t * t) + (e0 + 2 * f0 * alpha) * t
        step = (b0 * alpha + quad * t - rhs) / slope
        alpha -= step
        if abs(step) < 1e-15:
            return alpha if abs(alpha) < ALPHA_BRACKET_RAD else None
    return None


def inverse_one(state: Array, u: Array, p: AircraftParams) -> tuple[Array, bool]:
    """:func:`inverse` for one aircraft in scalar arithmetic (the agent's every step): the
    original inputs (4,) realizing u (3,) at ``state`` (7,) and whether they are valid
    (InverseResult.valid). The same formulas, (3.6)-(3.10) and (3.23)-(3.27), with alpha by
    Newton's method from the linearization of (3.27) at alpha = 0; where that does not converge
    inside the bracket, the vectorized inverse decides."""
    z, v, psi, gam, m = (float(state[i]) for i in (2, 3, 4, 5, 6))
    u1, u2, u3 = float(u[0]), float(u[1]), float(u[2])
    cp, sp, cg, sg = math.cos(psi), math.sin(psi), math.cos(gam), math.sin(gam)
    tau = cg * (u1 * cp + u2 * sp) + u3 * sg  # (3.7) / (3.23)
    nu2 = -u1 * sp + u2 * cp  # (3.24)
    rho = isa_density_at(z)
    if p.model == "simple":
        phi = math.atan(nu2 / (G0 * cg))  # (3.6), (3.9)
        gamdot = (u3 - tau * sg) / (v * cg)  # (3.4c)
        cl = 2.0 * m * G0 / (rho * p.wing_area_m2 * v * v * math.cos(phi))
        kd = (p.cd0 + p.cd2 * cl * cl) * rho * p.wing_area_m2 / 2.0
        thrust = kd * v * v + m * G0 * sg + m * tau  # (3.8)
        return np.array([thrust, phi, gam, gamdot]), thrust > 0
    nu1 = u3 - tau * sg + G0 * cg * cg  # (3.24)
    if nu1 == 0.0:
        res = inverse_complex(np.asarray(state)[None], np.asarray(u)[None], p)
        return res.inputs[0], bool(res.valid[0])
    phi = math.atan(nu2 * cg / nu1)  # (3.25)
    lhs = m * math.sqrt(nu1 * nu1 / (cg * cg) + nu2 * nu2) * math.copysign(1.0, nu1)  # (3.26)
    qs = 0.5 * rho * p.wing_area_m2 * v * v
    alpha = alpha_root(lhs, qs, m * tau + G0 * m * sg, p)
    if alpha is None:
        res = inverse_complex(np.asarray(state)[None], np.asarray(u)[None], p)
        return res.inputs[0], bool(res.valid[0])
    drag = qs * p.cd * (1.0 + p.b1 * alpha + p.b2 * alpha * alpha)
    thrust = (drag + m * G0 * sg + tau * m) / math.cos(alpha)  # (3.13)
    half = math.pi / 2  # (3.28)
    posed = m * (tau + G0 * sg) > (-(half**2) * p.b2 + half * p.b1 - 1.0) * qs * p.cd
    return np.array([thrust, phi, alpha, 0.0]), bool(posed and thrust > 0)
