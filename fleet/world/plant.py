"""The world: K aircraft plants (2.2)/(2.3) with mass dynamics, flown under the truth wind.

``World.step(inputs, dt)`` holds every aircraft's original inputs constant over ``dt`` (zero-order
hold; ``step_linearized(u, dt)`` holds u instead, see there) and integrates all
plants at once with classic RK4 on ``substeps`` equal sub-steps (at least 10, i.e. sub-steps of
at most Ts/10), querying the shared truth wind at every stage. For simple-model aircraft the
commanded path angle is applied at the start of the interval and ramps at the commanded rate
(see agents.models). It returns the measured states (true state plus optional Gaussian noise
on position and air-relative velocity, from the world's own random stream).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from agents.linearization import inverse, inverse_one
from agents.models import GAMMA, MASS, N_INPUT, N_STATE, PSI, linear_state, rhs
from agents.models import speed_heading_path_angle as from_linear
from agents.params import AircraftParams, stack
from agents.units import MS_PER_KMH
from fleet.scenario import AircraftConfig, Scenario
from fleet.scenario.seeding import stream
from fleet.world.wind.build import build_truth_wind
from fleet.world.wind.truth import TruthWind

Array = NDArray[np.float64]
MIN_SUBSTEPS = 10
FEW_AIRCRAFT = 4  # up to this many, the inverse FL runs aircraft by aircraft in scalars
HOLDS = ("inputs", "linearized")


class World:
    def __init__(
        self,
        params: Sequence[AircraftParams],
        initial_states: Array,
        wind: TruthWind,
        *,
        substeps: int = MIN_SUBSTEPS,
        hold: str = "inputs",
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
        if hold not in HOLDS:
            raise ValueError(f"hold must be one of {HOLDS}, got {hold!r}")
        if (position_noise_m > 0 or velocity_noise_ms > 0) and rng is None:
            raise ValueError("measurement noise needs a random generator")
        self.params = list(params)
        self.wind = wind
        self.substeps = int(substeps)
        self.hold = hold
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

    def advance(self, commands: Array, dt: float) -> Array:
        """One control step with this world's hold: original inputs (K, 4) or u (K, 3)."""
        if self.hold == "linearized":
            return self.step_linearized(commands, dt)
        return self.step(commands, dt)

    def fl_inputs(self, state: Array, u: Array) -> Array:
        """Original inputs realizing the accelerations u at ``state`` (inverse FL, Sec. 3.1-3.2)."""
        out = np.zeros((len(state), N_INPUT))
        if len(state) <= FEW_AIRCRAFT:  # numpy's per-call cost was most of a small fleet's
            for i, p in enumerate(self.params):
                out[i] = inverse_one(state[i], u[i], p)[0]
            return out
        for idx, p in self._groups:
            out[idx] = inverse(state[idx], u[idx], p).inputs
        return out

    def step(self, inputs: Array, dt: float) -> Array:
        """Hold ``inputs`` (K, 4) over ``dt`` seconds, integrate, return the measured states.

        Inputs outside the models' domain (T < 0, |phi| or |alpha| >= pi/2, Sec. 2.2) are
        rejected with ValueError naming the aircraft; the limits themselves are the controller's
        business. For simple-model aircraft the path angle is set to the commanded one (an input
        of (2.2)): a controller that commands its measured gamma feeds measurement noise into
        the true path angle, as an autopilot holding a sensed gamma would."""
        inputs = self._checked(inputs, N_INPUT, dt)
        bad = (inputs[:, 0] < 0) | (np.abs(inputs[:, 1]) >= np.pi / 2)
        bad |= ~self._simple & (np.abs(inputs[:, 2]) >= np.pi / 2)
        if np.any(bad):
            i = int(np.flatnonzero(bad)[0])
            raise ValueError(
                f"aircraft {i}: inputs outside the model domain (T >= 0, |phi|, |alpha| < pi/2): "
                f"T = {inputs[i, 0]:.1f} N, phi = {inputs[i, 1]:.3f} rad, alpha/gamma = "
                f"{inputs[i, 2]:.3f} rad"
            )
        s = self.state.copy()
        s[self._simple, GAMMA] = inputs[self._simple, 2]
        return self._integrate(s, lambda st, t: self.derivative(st, inputs, t), dt)

    def step_linearized(self, u: Array, dt: float) -> Array:
        """Hold the FL inputs u (K, 3) over ``dt`` with the plant's inner loop closed
        continuously ((3.8)-(3.10) / (3.13), (3.23)-(3.27)): the plant is then exactly the
        double integrator (3.11)/(3.31) plus wind, and is integrated as such.

        The air-relative velocity is v(s) = v0 + u s in closed form (exact); the position
        p' = v0 + u s + w(p, t + s) by RK4 on ``substeps`` sub-steps (the wind is the only
        part needing numerics); the mass m' = -eta T(s) by Simpson's rule on the thrust of the
        inverse FL at s = 0, dt/2, dt (three inverses per step where RK4 on the full state
        needed 4 per sub-step; the result agrees with that to ~1e-6 m and ~1e-3 kg)."""
        u = self._checked(u, 3, dt)
        s0 = self.state.copy()
        x0 = linear_state(s0)
        v0 = x0[:, 3:6]
        t = self.time_s
        p = x0[:, 0:3].copy()

        # the point sampler is TruthWind's own: a wind that redefines sample (a gust added
        # in a test, say) is integrated through it, by the numpy RK4
        if len(p) <= FEW_AIRCRAFT and type(self.wind).sample is TruthWind.sample:
            p = self._positions_few(p, v0, u, t, dt)
        else:

            def pdot(pp: Array, tau: float) -> Array:
                return v0 + u * tau + self.wind.sample(pp, t + tau)

            p = self._rk4(pdot, p, 0.0, dt)  # tau from 0: the wind is sampled at t + tau

        def state_at(pp: Array, tau: float, m: Array) -> Array:
            out = np.empty_like(s0)
            vv = v0 + u * tau
            out[:, 0:3] = pp
            out[:, 3] = np.linalg.norm(vv, axis=1)
            out[:, PSI] = np.mod(np.arctan2(vv[:, 1], vv[:, 0]), 2 * np.pi)
            out[:, GAMMA] = np.arcsin(vv[:, 2] / out[:, 3])
            out[:, MASS] = m
            return out

        eta = np.array([q.eta_kg_per_ns for q in self.params])
        thrust = []
        p_mid = x0[:, 0:3] + 0.5 * dt * (v0 + 0.25 * u * dt)  # position at dt/2 (mass only)
        m = s0[:, MASS]
        for pp, tau in ((x0[:, 0:3], 0.0), (p_mid, 0.5 * dt), (p, dt)):
            st = state_at(pp, tau, m)
            thrust.append(self.fl_inputs(st, u)[:, 0])
        m_new = m - eta * dt / 6.0 * (thrust[0] + 4 * thrust[1] + thrust[2])
        self.state = state_at(p, dt, m_new)
        self.time_s = self.time_s + dt
        return self.measure()

    def _positions_few(self, p: Array, v0: Array, u: Array, t: float, dt: float) -> Array:
        """The RK4 of ``step_linearized`` for a few aircraft in Python floats, the same
        operations in the same order as :meth:`_rk4` on its pdot (a small fleet's world step
        was numpy's per-call cost), stage by stage for every aircraft, so that the truth wind
        is queried at non-decreasing times as by :meth:`_rk4` (it keeps only the snapshots
        around the latest): positions (K, 3) after dt."""
        sample = self.wind.sample_point
        vel = [(*vi, *ui) for vi, ui in zip(v0.tolist(), u.tolist(), strict=True)]
        pos = [tuple(pi) for pi in p.tolist()]
        h = dt / self.substeps
        hh, h6, tau = 0.5 * h, h / 6.0, 0.0

        def f(pts: list, d: float) -> list[tuple[float, float, float]]:
            out, s = [], tau + d  # the stage's time from t, as _rk4 hands it to pdot
            for (x, y, z), (a, b, c, ux, uy, uz) in zip(pts, vel, strict=True):
                wx, wy, wz = sample(x, y, z, t + s)
                out.append((a + ux * s + wx, b + uy * s + wy, c + uz * s + wz))
            return out

        def ahead(q: list, s: float) -> list:
            return [
                (x + s * k[0], y + s * k[1], z + s * k[2])
                for (x, y, z), k in zip(pos, q, strict=True)
            ]

        for _ in range(self.substeps):
            k1 = f(pos, 0.0)
            k2 = f(ahead(k1, hh), hh)
            k3 = f(ahead(k2, hh), hh)
            k4 = f(ahead(k3, h), h)
            pos = [
                tuple(pc + h6 * (a + 2 * b + 2 * c + d) for pc, a, b, c, d in zip(*q, strict=True))
                for q in zip(pos, k1, k2, k3, k4, strict=True)
            ]
            tau += h
        return np.array(pos).reshape(-1, 3)

    def _checked(self, a: Array, width: int, dt: float) -> Array:
        a = np.asarray(a, dtype=float)
        if a.shape != (self.n_aircraft, width):
            raise ValueError(f"commands must be ({self.n_aircraft}, {width}), got {a.shape}")
        if not np.all(np.isfinite(a)):
            raise ValueError("commands must be finite")
        if not dt > 0:
            raise ValueError(f"dt must be positive, got {dt}")
        return a

    def _rk4(self, f, y: Array, t: float, dt: float) -> Array:  # noqa: ANN001
        """Classic RK4 on ``substeps`` equal sub-steps of y' = f(y, t) from t over dt."""
        h = dt / self.substeps
        for _ in range(self.substeps):
            k1 = f(y, t)
            k2 = f(y + 0.5 * h * k1, t + 0.5 * h)
            k3 = f(y + 0.5 * h * k2, t + 0.5 * h)
            k4 = f(y + h * k3, t + h)
            y = y + (h / 6.0) * (k1 + 2 * k2 + 2 * k3 + k4)
            t += h
        return y

    def _integrate(self, s: Array, f, dt: float) -> Array:  # noqa: ANN001
        """RK4 of the full state under the derivative f(state, t), then measure."""
        s = self._rk4(f, s, self.time_s, dt)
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


class InitialStateError(ValueError):
    """An initial state the world cannot start from (names the field and the reason)."""


def initial_states(
    aircraft: Sequence[AircraftConfig], wind: TruthWind | None = None, t0_s: float = 0.0
) -> Array:
    """(K, 7) initial plant states from scenario aircraft (position, TAS vector, preset mass).
    An initial velocity in the "ground" frame becomes the air velocity it minus the truth wind
    at the aircraft at t0 (needs ``wind``); the TAS must then lie in [Vmin, Vmax] (2.4)."""
    out = np.empty((len(aircraft), N_STATE))
    for i, ac in enumerate(aircraft):
        ini = air = ac.initial
        if ini.frame == "ground":
            if wind is None:
                raise ValueError("a ground-frame initial velocity needs the truth wind")
            w = wind.sample(np.asarray(ini.position_m, dtype=float)[None], t0_s)[0]
            v = np.asarray(ini.velocity_ms, dtype=float) - w
            air = dataclasses.replace(ini, velocity_ms=tuple(float(c) for c in v))
            p, tas, gam = ac.params, air.speed_ms, air.path_angle_rad
            if not p.v_min_ms <= tas <= p.v_max_ms:
                raise InitialStateError(
                    f"aircraft[{i}].initial.velocity_frame: the ground velocity minus the truth "
                    f"wind gives TAS {tas / MS_PER_KMH:.1f} km/h, outside [Vmin, Vmax] = "
                    f"[{p.v_min_ms / MS_PER_KMH:g}, {p.v_max_ms / MS_PER_KMH:g}] km/h (2.4)"
                )
            if not p.gamma_min_rad <= gam <= p.gamma_max_rad:
                raise InitialStateError(
                    f"aircraft[{i}].initial.velocity_frame: the ground velocity minus the truth "
                    f"wind gives a path angle of {np.degrees(gam):.2f} deg, outside [gamma_min, "
                    f"gamma_max] = [{np.degrees(p.gamma_min_rad):g}, "
                    f"{np.degrees(p.gamma_max_rad):g}] deg (2.8)"
                )
        out[i, 0:3] = ini.position_m
        out[i, 3] = air.speed_ms
        out[i, PSI] = air.heading_rad
        out[i, GAMMA] = air.path_angle_rad
        out[i, MASS] = ac.params.mass_kg
    return out


def world_from_scenario(scenario: Scenario, wind: TruthWind | None = None) -> World:
    """The world of a scenario, with its truth wind and measurement-noise stream."""
    wind = wind if wind is not None else build_truth_wind(scenario)
    w = scenario.world
    t0 = scenario.aircraft[0].tws[0].t_s  # the lockstep's start (fleet.run.session)
    return World(
        [ac.params for ac in scenario.aircraft],
        initial_states(scenario.aircraft, wind, t0),
        wind,
        t0_s=t0,
        substeps=w.substeps,
        hold=w.hold,
        position_noise_m=w.position_noise_m,
        velocity_noise_ms=w.velocity_noise_ms,
        rng=stream(scenario.seed, "world", "measurement"),
    )
