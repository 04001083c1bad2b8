"""Point-mass aircraft models: simple (2.2) and complex (2.3), vectorized over aircraft.

State layout, shared by both models (SI, ENU, heading psi from the x axis counter-clockwise):

    state[..., 0:3] = x, y, z          position [m]
    state[..., 3]   = V                true air speed [m/s]
    state[..., 4]   = psi              heading [rad]
    state[..., 5]   = gamma            path angle [rad]
    state[..., 6]   = m                mass [kg]

Inputs ``inputs[..., :]``:

    simple  (2.2): T [N], phi [rad], gamma [rad], gamma_rate [rad/s]
    complex (2.3): T [N], phi [rad], alpha [rad], (unused, 0)

In (2.2) the path angle gamma is an input, while the feedback linearization (3.10) makes gamma
the integral of u3; holding gamma constant over Ts would freeze it. The plant therefore realizes
the simple model's gamma input as a path-angle state that is set to the commanded gamma at the
start of each hold interval and ramps at the commanded gamma_rate (from (3.4c)) within it.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from agents.atmosphere import G0, isa_density
from agents.params import AircraftParams

X, Y, Z, V, PSI, GAMMA, MASS = range(7)
N_STATE = 7
N_INPUT = 4
STATE_NAMES = ("x", "y", "z", "V", "psi", "gamma", "m")

Array = NDArray[np.float64]


def simple_lift_coefficient(z: Array, v: Array, phi: Array, m: Array, p: AircraftParams) -> Array:
    """Trimmed lift coefficient CL = 2 m g / (rho S V^2 cos phi), Sec. 2.1."""
    return 2.0 * m * G0 / (isa_density(z) * p.wing_area_m2 * v**2 * np.cos(phi))


def simple_kd(z: Array, v: Array, phi: Array, m: Array, p: AircraftParams) -> Array:
    """K_D = CD rho S / 2 with CD = CD0 + CD2 CL^2, below (2.2)."""
    cl = simple_lift_coefficient(z, v, phi, m, p)
    return (p.cd0 + p.cd2 * cl**2) * isa_density(z) * p.wing_area_m2 / 2.0


def complex_drag_lift(z: Array, v: Array, alpha: Array, p: AircraftParams) -> tuple[Array, Array]:
    """D(z,V,alpha) and L(z,V,alpha) of (2.3)."""
    qs = 0.5 * isa_density(z) * p.wing_area_m2 * v**2
    drag = qs * p.cd * (1.0 + p.b1 * alpha + p.b2 * alpha**2)
    lift = qs * p.cl * (1.0 + p.a * alpha)
    return drag, lift


def simple_rates(state: Array, inputs: Array, p: AircraftParams) -> tuple[Array, Array, Array]:
    """(V', psi', gamma') of the simple model (2.2)."""
    z, v, gam, m = state[..., Z], state[..., V], state[..., GAMMA], state[..., MASS]
    thrust, phi, gamma_rate = inputs[..., 0], inputs[..., 1], inputs[..., 3]
    vdot = -simple_kd(z, v, phi, m, p) * v**2 / m - G0 * np.sin(gam) + thrust / m
    psidot = G0 / v * np.tan(phi)
    return vdot, psidot, np.asarray(gamma_rate, dtype=float) * np.ones_like(v)


def complex_rates(state: Array, inputs: Array, p: AircraftParams) -> tuple[Array, Array, Array]:
    """(V', psi', gamma') of the complex model (2.3)."""
    z, v, gam, m = state[..., Z], state[..., V], state[..., GAMMA], state[..., MASS]
    thrust, phi, alpha = inputs[..., 0], inputs[..., 1], inputs[..., 2]
    drag, lift = complex_drag_lift(z, v, alpha, p)
    lt = lift + thrust * np.sin(alpha)
    vdot = (-drag + thrust * np.cos(alpha)) / m - G0 * np.sin(gam)
    psidot = lt * np.sin(phi) / (m * v * np.cos(gam))
    gamdot = lt * np.cos(phi) / (m * v) - G0 / v * np.cos(gam)
    return vdot, psidot, gamdot


def rates(state: Array, inputs: Array, p: AircraftParams) -> tuple[Array, Array, Array]:
    """(V', psi', gamma') of the model named by ``p.model``."""
    if p.model == "simple":
        return simple_rates(state, inputs, p)
    return complex_rates(state, inputs, p)


def rhs(state: Array, inputs: Array, wind: Array, p: AircraftParams) -> Array:
    """Full right-hand side d(state)/dt of (2.2) or (2.3), with mass dynamics m' = -eta T.

    ``state`` (..., 7), ``inputs`` (..., 4), ``wind`` (..., 3) in m/s.
    """
    v, psi, gam = state[..., V], state[..., PSI], state[..., GAMMA]
    vdot, psidot, gamdot = rates(state, inputs, p)
    out = np.empty(np.broadcast_shapes(state.shape, wind.shape[:-1] + (N_STATE,)))
    cg = np.cos(gam)
    out[..., X] = v * np.cos(psi) * cg + wind[..., 0]
    out[..., Y] = v * np.sin(psi) * cg + wind[..., 1]
    out[..., Z] = v * np.sin(gam) + wind[..., 2]
    out[..., V] = vdot
    out[..., PSI] = psidot
    out[..., GAMMA] = gamdot
    out[..., MASS] = -p.eta_kg_per_ns * inputs[..., 0]
    return out


def linear_state(state: Array) -> Array:
    """The feedback-linearized state (3.3)/(3.15): position and air-relative velocity, (..., 6)."""
    v, psi, gam = state[..., V], state[..., PSI], state[..., GAMMA]
    out = np.empty(state.shape[:-1] + (6,))
    out[..., 0:3] = state[..., 0:3]
    out[..., 3] = v * np.cos(psi) * np.cos(gam)
    out[..., 4] = v * np.sin(psi) * np.cos(gam)
    out[..., 5] = v * np.sin(gam)
    return out


def speed_heading_path_angle(xlin: Array) -> tuple[Array, Array, Array]:
    """V, psi, gamma from the linear state by (3.12)/(3.16); psi in [0, 2 pi)."""
    vx, vy, vz = xlin[..., 3], xlin[..., 4], xlin[..., 5]
    v = np.sqrt(vx**2 + vy**2 + vz**2)
    psi = np.mod(np.arctan2(vy, vx), 2 * np.pi)
    gam = np.arcsin(vz / v)
    return v, psi, gam
