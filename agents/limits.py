"""The aircraft limits (2.4)-(2.10), evaluated on a state/input trajectory.

For each limit the report gives the worst value reached and that value divided by its bound.
``ratio = worst / bound``; for an upper bound (or a negative lower bound such as gamma_min) the
limit holds when ratio <= 1, for a positive lower bound (V_min, T_min) when ratio >= 1.
``satisfied`` states it without that case split; ``ratio`` is NaN for a zero bound.
"""

from __future__ import annotations

from dataclasses import KW_ONLY, dataclass

import numpy as np
from numpy.typing import NDArray

from agents.models import GAMMA, V, rates
from agents.params import AircraftParams

Array = NDArray[np.float64]


@dataclass(frozen=True)
class LimitCheck:
    name: str
    equation: str
    side: str  # "upper" | "lower"
    worst: float
    _: KW_ONLY
    bound: float
    ratio: float
    satisfied: bool


def _check(name: str, eq: str, side: str, values: Array, bound: float, rtol: float) -> LimitCheck:
    worst = float(np.max(values)) if side == "upper" else float(np.min(values))
    slack = rtol * abs(bound)
    ok = worst <= bound + slack if side == "upper" else worst >= bound - slack
    ratio = worst / bound if bound != 0 else float("nan")
    return LimitCheck(name, eq, side, worst, bound=float(bound), ratio=ratio, satisfied=bool(ok))


@dataclass(frozen=True)
class Limits:
    """Bounds (2.4)-(2.10) of one aircraft, taken from its parameters."""

    params: AircraftParams
    rtol: float = 1e-9

    def report(self, states: Array, inputs: Array) -> list[LimitCheck]:
        """Check a trajectory: ``states`` (..., 7) and ``inputs`` (..., 4) (agents.models layout).

        V' and the vertical acceleration z'' = V' sin gamma + V cos gamma gamma' (air-relative,
        the quantity bounded by (2.10)) are evaluated from the model at every sample.
        """
        p = self.params
        states, inputs = np.asarray(states, float), np.asarray(inputs, float)
        vdot, _, gamdot = rates(states, inputs, p)
        v, gam = states[..., V], states[..., GAMMA]
        zdd = vdot * np.sin(gam) + v * np.cos(gam) * gamdot
        thrust, phi = inputs[..., 0], inputs[..., 1]
        gamma = gam if p.model == "complex" else inputs[..., 2]
        az = p.a_z_ms2
        return [
            _check("tas_min", "(2.4)", "lower", v, p.v_min_ms, self.rtol),
            _check("tas_max", "(2.4)", "upper", v, p.v_max_ms, self.rtol),
            _check("long_accel", "(2.5)", "upper", np.abs(vdot), p.a_l_ms2, self.rtol),
            _check("thrust_min", "(2.6)", "lower", thrust, p.thrust_min_n, self.rtol),
            _check("thrust_max", "(2.6)", "upper", thrust, p.thrust_max_n, self.rtol),
            _check("bank", "(2.7)", "upper", np.abs(phi), p.phi_max_rad, self.rtol),
            _check("path_angle_min", "(2.8)", "lower", gamma, p.gamma_min_rad, self.rtol),
            _check("path_angle_max", "(2.8)", "upper", gamma, p.gamma_max_rad, self.rtol),
            _check("vertical_accel", "(2.10)", "upper", np.abs(zdd), az, self.rtol),
        ]

    def satisfied(self, states: Array, inputs: Array) -> bool:
        return all(c.satisfied for c in self.report(states, inputs))
