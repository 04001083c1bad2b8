"""Can the reference be flown in the forecast wind? The true airspeed it needs, |v_ref - w_f|.

The Chapter 4 generator plans in the ground frame at the nominal speed V (Sec. 4.5); the TW
times fix each leg's mean ground speed, so no controller can track the reference where the
forecast wind makes the needed TAS leave [Vmin, Vmax] (2.4): the MPC saturates at Vmax (3.34)
and the error grows until the wind turns. This check finds where, before the run.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import KW_ONLY, dataclass

import numpy as np

from agents.trajectory import Trajectory
from agents.trajectory.export import sample_times
from agents.units import MS_PER_KMH
from fleet.scenario import AircraftConfig
from fleet.world.wind.forecast import Forecast

EVENT = "reference_exceeds_limits"  # the event kind of an unflyable reference


@dataclass(frozen=True)
class AirspeedCheck:
    """The TAS [m/s] the reference needs in the forecast: its extremes and when [s]."""

    tas_min_ms: float
    tas_max_ms: float
    t_min_s: float
    t_max_s: float
    _: KW_ONLY
    v_min_ms: float
    v_max_ms: float

    @property
    def ok(self) -> bool:
        return self.v_min_ms <= self.tas_min_ms and self.tas_max_ms <= self.v_max_ms

    def describe(self) -> str:
        """One line in km/h: the range needed against [Vmin, Vmax], and where it leaves it."""
        text = (
            f"forecast TAS {self.tas_min_ms / MS_PER_KMH:.0f}-"
            f"{self.tas_max_ms / MS_PER_KMH:.0f} km/h "
            f"(limits {self.v_min_ms / MS_PER_KMH:.0f}-{self.v_max_ms / MS_PER_KMH:.0f})"
        )
        if self.tas_max_ms > self.v_max_ms:
            text += f"; above Vmax at t = {self.t_max_s:.0f} s"
        if self.tas_min_ms < self.v_min_ms:
            text += f"; below Vmin at t = {self.t_min_s:.0f} s"
        return text

    def as_dict(self) -> dict[str, float | bool]:
        return {
            "min": self.tas_min_ms,
            "max": self.tas_max_ms,
            "t_min_s": self.t_min_s,
            "t_max_s": self.t_max_s,
            "within_limits": self.ok,
        }


def planned_air_velocity(
    plan: Trajectory, forecast: Forecast | None, times: np.ndarray
) -> np.ndarray:
    """The air velocity (n, 3) [m/s] the reference asks at ``times``: its (ground) velocity
    minus the forecast wind at its position and time (None: still air)."""
    ref = plan.reference(times)
    v = ref["velocity"]
    if forecast is None:
        return v
    return v - forecast.sample_along(ref["position"], times)


def reference_airspeed(
    plan: Trajectory,
    forecast: Forecast | None,
    v_min_ms: float,
    v_max_ms: float,
    step_s: float = 1.0,
) -> AirspeedCheck:
    """TAS = |v_ref(t) - w_f(p_ref(t), t)| along the reference, every ``step_s`` (whole
    seconds) from the first TW time to the last; no forecast means still air."""
    t = sample_times(plan, step_s)
    tas = np.linalg.norm(planned_air_velocity(plan, forecast, t), axis=1)
    i_min, i_max = int(np.argmin(tas)), int(np.argmax(tas))
    return AirspeedCheck(
        float(tas[i_min]),
        float(tas[i_max]),
        float(t[i_min]),
        float(t[i_max]),
        v_min_ms=v_min_ms,
        v_max_ms=v_max_ms,
    )


def unflyable(
    aircraft: Sequence[AircraftConfig], plans: Sequence[Trajectory], forecast: Forecast | None
) -> list[tuple[str, AirspeedCheck]]:
    """(id, check) of every aircraft whose reference needs a TAS outside its limits."""
    out = []
    for ac, pl in zip(aircraft, plans, strict=True):
        chk = reference_airspeed(pl, forecast, ac.params.v_min_ms, ac.params.v_max_ms)
        if not chk.ok:
            out.append((ac.id, chk))
    return out
