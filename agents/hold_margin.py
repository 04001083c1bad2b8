"""How far the held original inputs can carry the state from where the linear model (3.32) says.

The MPC plans on the double integrator: over [kTs, (k+1)Ts) the air velocity moves along
v(s) = v_k + s u_0. A world that holds the original inputs (T, phi, alpha or gamma) of the
inverse feedback linearization at x_k instead (``hold = "inputs"``) matches that only at
s = 0: V'(0) = tau and gamma'(0) = (u3 - tau sin gamma)/(V cos gamma) (3.4c), but the rates
drift as V, gamma, z and m move. The limits on the inputs still hold exactly (the inputs are
constant and the rows at i = 0 bound them), the state limits (2.4) and (2.8) at the next
sample do not. This module bounds the drift, so that step 1 of the MPC can be tightened by it.

Derivation (rederived here; the thesis flies the linearized plant and has no such term). With
F(s) = V'(s) and G(s) = gamma'(s) along the held inputs, F(0) = tau:

    V(Ts) = V_k + Ts tau + int_0^Ts (Ts - s) F'(s) ds  <=  d_k . v_1 + Ts^2/2 sup|F'|,

because the linear model's d_k . v_1 = V_k + Ts tau <= |v_1|. So |v_1| <= Vmax - dV and
d_k . v_1 >= Vmin + dV with dV = Ts^2/2 sup|F'| keep Vmin <= V(Ts) <= Vmax. Likewise for the
vertical air velocity x6 = V sin(gamma), which the linear model moves as x6_k + s u3 (x6'' = 0):
|x6(Ts) - x6_1| <= dx6 = Ts^2/2 sup|x6''|, and since V(Ts) >= V^wc-_{k+1} - dV (3.41),

    (V^wc- - dV) sin(gamma_min) + dx6 <= x6_1 <= (V^wc- - dV) sin(gamma_max) - dx6

keeps gamma(Ts) within (2.8). The sups are bounded over the box the interval can reach:

    F' = -(D_V F + D_z z' + D_m m')/m + (T cos(alpha) - D) eta T / m^2 - g cos(gamma) G,
    G' = N'/V - N F/V^2 + g sin(gamma) G/V + g cos(gamma) F/V^2,
         N = (L + T sin(alpha)) cos(phi)/m = V G + g cos(gamma),
    x6'' = F' sin(gamma) + 2 F G cos(gamma) - V G^2 sin(gamma) + V G' cos(gamma),

with |D_V| <= 2 D/V (parasitic drag grows as V^2, induced drag falls as V^-2), |D_z| <= kappa D
and |L_z| <= kappa L where kappa = g/(R T_min) bounds |rho'/rho| in the ISA atmosphere, |z'| <=
V sin|gamma| + w_z,max, |F| <= aL + Ts sup|F'| and |G| <= |G(0)| + Ts sup|G'|. These bounds on
the sups depend on the sups themselves: the smallest solution of the (contracting) fixed point
is the bound. In the simple model (2.2) gamma ramps at the held rate, so G' = 0.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from agents.atmosphere import G0, LAPSE_ISA, M_AIR, R_UNIVERSAL, T0, Z_TROPOPAUSE, isa_density
from agents.models import GAMMA, MASS, V, Z
from agents.params import AircraftParams

# |rho'/rho| <= g/(R T) - L/T <= g/(R T_min) in the ISA troposphere and above it
KAPPA = G0 * M_AIR / (R_UNIVERSAL * (T0 - LAPSE_ISA * Z_TROPOPAUSE))
W_Z_MAX_MS = 10.0  # bound on the vertical wind, for the drift of the altitude (density)


@dataclass(frozen=True)
class HoldMargin:
    """Drift bounds of one held step: speed dV [m/s] and vertical air velocity dx6 [m/s]."""

    dv: float
    dx6: float


NO_MARGIN = HoldMargin(0.0, 0.0)


def hold_margin(
    state: object,
    p: AircraftParams,
    ts: float,
    alpha_lo: float = 0.0,
    alpha_hi: float = 0.0,
    w_z_max: float = W_Z_MAX_MS,
) -> HoldMargin:
    """The bounds dV, dx6 of the module docstring at ``state`` (7,), for any u_0 the rows at
    i = 0 admit (|tau| <= aL, |u3| <= aZ; for the complex model alpha in [alpha_lo,
    alpha_hi], the range of (3.54))."""
    v, gam, z, m = float(state[V]), float(state[GAMMA]), float(state[Z]), float(state[MASS])
    a_l, a_z, t_max, eta = (
        float(p.a_l_ms2),
        float(p.a_z_ms2),
        float(p.thrust_max_n),
        float(p.eta_kg_per_ns),
    )
    complex_model = p.model == "complex"
    g_0 = (a_z + a_l * abs(math.sin(gam))) / (v * math.cos(gam))  # |gamma'(0)|, (3.4c)
    m_lo = m - ts * eta * t_max
    a_abs = max(abs(alpha_lo), abs(alpha_hi))
    fp, gp = 0.0, 0.0  # sup|F'|, sup|G'|
    for _ in range(100):
        f_b = a_l + ts * fp
        g_b = g_0 + ts * gp
        v_lo, v_hi = v - ts * f_b, v + ts * f_b
        if v_lo <= 0:
            raise ValueError(f"hold margin: the speed bound reaches 0 (V = {v:.1f} m/s)")
        gam_b = min(abs(gam) + ts * g_b, math.pi / 2)
        zdot = v_hi * math.sin(gam_b) + w_z_max
        rho_hi = float(isa_density(max(z - ts * zdot, 0.0)))
        rho_lo = float(isa_density(z + ts * zdot))
        q_hi = 0.5 * rho_hi * p.wing_area_m2 * v_hi**2
        if complex_model:
            poly = max(1 + p.b1 * a + p.b2 * a * a for a in (alpha_lo, alpha_hi))
            d_max = q_hi * p.cd * poly
            d_mass = 0.0
            lift = q_hi * p.cl * (1 + p.a * a_abs)  # |L|; T sin(alpha) is held
        else:
            cl = 2 * m * G0 / (rho_lo * p.wing_area_m2 * v_lo**2 * math.cos(p.phi_max_rad))
            d_max = q_hi * (p.cd0 + p.cd2 * cl * cl)
            d_mass = 2 * d_max / m_lo * eta * t_max  # induced drag grows as m^2
            lift = 0.0
        fp_new = (
            (2 * d_max / v_lo * f_b + d_max * KAPPA * zdot + d_mass) / m_lo
            + (f_b + G0 * math.sin(gam_b)) * eta * t_max / m_lo
            + G0 * g_b
        )
        if complex_model:
            n_b = v_hi * g_b + G0
            np_b = (2 * lift / v_lo * f_b + lift * KAPPA * zdot) / m_lo + n_b * eta * t_max / m_lo
            gp_new = (
                np_b / v_lo
                + n_b * f_b / v_lo**2
                + G0 * math.sin(gam_b) * g_b / v_lo
                + G0 * f_b / v_lo**2
            )
        else:
            gp_new = 0.0
        done = abs(fp_new - fp) <= 1e-12 * fp_new and abs(gp_new - gp) <= 1e-12 * max(gp_new, 1e-30)
        fp, gp = fp_new, gp_new
        if done:
            break
    else:
        raise ValueError("hold margin: the drift bounds do not converge (Ts too long)")
    f_b, g_b = a_l + ts * fp, g_0 + ts * gp
    v_hi = v + ts * f_b
    gam_b = min(abs(gam) + ts * g_b, math.pi / 2)
    x6pp = fp * math.sin(gam_b) + 2 * f_b * g_b + v_hi * math.sin(gam_b) * g_b**2 + v_hi * gp
    return HoldMargin(0.5 * ts**2 * fp, 0.5 * ts**2 * x6pp)
