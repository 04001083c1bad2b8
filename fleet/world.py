"""The world: K aircraft plants (2.2)/(2.3) with mass dynamics, flown under the truth wind.

``World.step(inputs, dt)`` holds every aircraft's inputs constant over ``dt`` and integrates all
plants at once with classic RK4 on ``substeps`` equal sub-steps (at least 10, i.e. sub-steps of
at most Ts/10), querying the shared truth wind at every stage. For simple-model aircraft the
commanded path angle is applied at the start of the interval and ramps at the commanded rate
(see agents.models). It returns the measured states (true state plus optional Gaussian noise
on position and air-relative velocity, from the world's own random stream).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from agents.models import GAMMA, MASS, N_INPUT, N_STATE, PSI, linear_state, rhs
from agents.models import speed_heading_path_angle as from_linear
from agents.params import AircraftParams, stack
from fleet.scenario import AircraftConfig, Scenario
from fleet.seeding import stream
from fleet.wind.build import build_truth_wind
from fleet.wind.truth import TruthWind

Array = NDArray[np.float64]
MIN_SUBSTEPS = 10


class World:
    def __init__(
        self,
        params: Sequence[AircraftParams],
        initial_states: Array,
        wind: TruthWind,
        *,
        substeps: int = MIN_SUBSTEPS,
        t0_s: float = 0.0,
        position_noise_m: float = 0.0,
        velocity_noise_ms: float = 0.0,
        rng: np.random.Generator | None = None,
    ) -> None:
        states = np.array(initial_states, dtype=float)
        if states.shape != (len(params), N_STATE):
            raise ValueError(
                f"initial_states must be ({len(params)}, {N_STATE}), got {states.shape}"
            )
        if substeps < MIN_SUBSTEPS:
            raise ValueError(f"substeps must be >= {MIN_SUBSTEPS} (sub-steps of at most Ts/10)")
        if (position_noise_m > 0 or velocity_noise_ms > 0) and rng is None:
            raise ValueError("measurement noise needs a random generator")
        self.params = list(params)
        self.wind = wind
        self.substeps = int(substeps)
        self.time_s = float(t0_s)
        self.state = states
        self.position_noise_m = float(position_noise_m)
        self.velocity_noise_ms = float(velocity_noise_ms)
        self._rng = rng
        self._groups: list[tuple[NDArray[np.intp], AircraftParams]] = []
        for kind in ("simple", "complex"):
            idx = np.array([i for i, p in enumerate(self.params) if p.model == kind], dtype=np.intp)
            if idx.size:
                self._groups.append((idx, stack([self.params[i] for i in idx])))
        self._simple = np.array([p.model == "simple" for p in self.params], dtype=bool)

    @property
    def n_aircraft(self) -> int:
        return len(self.params)

    def derivative(self, state: Array, inputs: Array, t: float) -> Array:
        """d(state)/dt of every aircraft at time t under the truth wind."""
        wind = self.wind.sample(state[:, 0:3], t)
        out = np.empty_like(state)
        for idx, p in self._groups:
            out[idx] = rhs(state[idx], inputs[idx], wind[idx], p)
        return out

    def step(self, inputs: Array, dt: float) -> Array:
        """Hold ``inputs`` (K, 4) over ``dt`` seconds, integrate, return the measured states."""
        inputs = np.asarray(inputs, dtype=float)
        if inputs.shape != (self.n_aircraft, N_INPUT):
            raise ValueError(f"inputs must be ({self.n_aircraft}, {N_INPUT}), got {inputs.shape}")
        if not np.all(np.isfinite(inputs)):
            raise ValueError("inputs must be finite")
        if not dt > 0:
            raise ValueError(f"dt must be positive, got {dt}")
        s = self.state.copy()
        s[self._simple, GAMMA] = inputs[self._simple, 2]
        h = dt / self.substeps
        t = self.time_s
        for _ in range(self.substeps):
            k1 = self.derivative(s, inputs, t)
            k2 = self.derivative(s + 0.5 * h * k1, inputs, t + 0.5 * h)
            k3 = self.derivative(s + 0.5 * h * k2, inputs, t + 0.5 * h)
            k4 = self.derivative(s + h * k3, inputs, t + h)
            s = s + (h / 6.0) * (k1 + 2 * k2 + 2 * k3 + k4)
            t += h
        s[:, PSI] = np.mod(s[:, PSI], 2 * np.pi)
        self.state = s
        self.time_s = self.time_s + dt
        return self.measure()

    def measure(self) -> Array:
        """Measured states (K, 7): truth plus noise on position and air-relative velocity."""
        if self.position_noise_m == 0 and self.velocity_noise_ms == 0:
            return self.state.copy()
        assert self._rng is not None
        x = linear_state(self.state)
        x[:, 0:3] += self.position_noise_m * self._rng.standard_normal((self.n_aircraft, 3))
        x[:, 3:6] += self.velocity_noise_ms * self._rng.standard_normal((self.n_aircraft, 3))
        out = np.empty_like(self.state)
        out[:, 0:3] = x[:, 0:3]
        out[:, 3], out[:, PSI], out[:, GAMMA] = from_linear(x)
        out[:, MASS] = self.state[:, MASS]
        return out

    def wind_at_aircraft(self) -> Array:
        """Truth wind (K, 3) [m/s] at every aircraft now."""
        return self.wind.sample(self.state[:, 0:3], self.time_s)


def initial_states(aircraft: Sequence[AircraftConfig]) -> Array:
    """(K, 7) initial plant states from scenario aircraft (position, TAS vector, preset mass)."""
    out = np.empty((len(aircraft), N_STATE))
    for i, ac in enumerate(aircraft):
        ini = ac.initial
        out[i, 0:3] = ini.position_m
        out[i, 3] = ini.speed_ms
        out[i, PSI] = ini.heading_rad
        out[i, GAMMA] = ini.path_angle_rad
        out[i, MASS] = ac.params.mass_kg
    return out


def world_from_scenario(scenario: Scenario, wind: TruthWind | None = None) -> World:
    """The world of a scenario, with its truth wind and measurement-noise stream."""
    wind = wind if wind is not None else build_truth_wind(scenario)
    w = scenario.world
    return World(
        [ac.params for ac in scenario.aircraft],
        initial_states(scenario.aircraft),
        wind,
        substeps=w.substeps,
        position_noise_m=w.position_noise_m,
        velocity_noise_ms=w.velocity_noise_ms,
        rng=stream(scenario.seed, "world", "measurement"),
    )
