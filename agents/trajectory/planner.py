"""A 4-D reference trajectory through a TW sequence: Algorithm 2 (boundary velocities),
Algorithm 1 per leg (agents.trajectory.leg), Algorithm 3 and the time laws
(agents.trajectory.timelaw), and the exact time <-> arc length conversion (4.71)-(4.72).
"""

from __future__ import annotations

from dataclasses import KW_ONLY, dataclass

import numpy as np
from numpy.typing import NDArray

from agents.atmosphere import G0
from agents.params import AircraftParams
from agents.trajectory.leg import LegEnds, LegInfeasible, LegPath, PathLimits, design_leg
from agents.trajectory.primitives import (
    PATH_ANGLE,
    Array,
    Evaluation,
    PrimitiveArrays,
    evaluate,
)
from agents.trajectory.timelaw import (
    SpeedProfile,
    TimeLawInfeasible,
    boundary_speeds,
    constant_profile,
    pwa_profile,
)
from agents.units import MS_PER_KMH


class PlanError(ValueError):
    """A TW sequence that cannot be planned. ``from_tw``/``to_tw`` are 1-based (Table 4.1)."""

    def __init__(self, from_tw: int, to_tw: int, reason: str) -> None:
        self.from_tw, self.to_tw, self.reason = from_tw, to_tw, reason
        super().__init__(f"TW {from_tw} -> TW {to_tw}: {reason}")

    def __reduce__(self) -> tuple[type, tuple[int, int, str]]:
        return PlanError, (self.from_tw, self.to_tw, self.reason)  # picklable (worker processes)


@dataclass(frozen=True)
class DesignLimits:
    """What the generator must respect, SI."""

    speed_ms: float  # nominal V
    v_min_ms: float
    v_max_ms: float  # Vmax, lowered if needed so that every turn of radius R keeps phi_max
    accel_ms2: float  # preferred |alpha1| = |alpha2| of the PWA profile (aL / 2)
    _: KW_ONLY
    path: PathLimits
    phi_max_rad: float
    a_z_ms2: float
    a_l_ms2: float


PWA_ACCEL_FRACTION = 0.5  # |alpha| = aL / 2 (half of (2.5) left to the MPC); aL if needed


def design_limits(
    p: AircraftParams,
    speed_ms: float,
    turn_radius_m: float | None = None,
    vertical_radius_m: float | None = None,
) -> DesignLimits:
    """Radii and speed bounds for the generator.

    Derived from the limits unless given: R = Vmax^2 / (g tan phi_max) (4.9) (equal to (4.8) in
    a coordinated turn, where L + T sin(alpha) = m g cos(gamma)/cos(phi)), and
    R_gamma = Vmax^2 / (aZ - aL sin(gamma_max)), i.e. (4.14) strengthened by the vertical share
    |alpha| sin(gamma) <= aL sin(gamma_max) of a PWA acceleration. With given radii (Table 4.1)
    the time law's speed cap is lowered instead, so that turns and pull-ups stay within phi_max
    and aZ (see :func:`leg_speed_cap`).
    """
    acc = PWA_ACCEL_FRACTION * p.a_l_ms2
    gmax = max(abs(p.gamma_min_rad), abs(p.gamma_max_rad))
    az_eff = p.a_z_ms2 - p.a_l_ms2 * np.sin(gmax)
    r = turn_radius_m if turn_radius_m is not None else p.v_max_ms**2 / (G0 * np.tan(p.phi_max_rad))
    rg = vertical_radius_m if vertical_radius_m is not None else p.v_max_ms**2 / az_eff
    v_cap = min(p.v_max_ms, np.sqrt(G0 * r * np.tan(p.phi_max_rad)))
    return DesignLimits(
        speed_ms=speed_ms,
        v_min_ms=p.v_min_ms,
        v_max_ms=float(v_cap),
        accel_ms2=acc,
        path=PathLimits(float(r), float(rg), p.gamma_min_rad, p.gamma_max_rad),
        phi_max_rad=p.phi_max_rad,
        a_z_ms2=p.a_z_ms2,
        a_l_ms2=p.a_l_ms2,
    )


def leg_speed_cap(path: LegPath, limits: DesignLimits) -> float:
    """Highest speed at which the leg's path-angle arcs keep |z''| <= aZ (2.10) under a PWA
    acceleration: on a Cz arc z'' = V' sin(gamma) + V^2 cos(gamma)/R_gamma (from (4.10)), so
    V^2 <= (aZ - aL sin|gamma|max) R_gamma."""
    arcs = [p for p in path.primitives if p.kind == PATH_ANGLE]
    if not arcs:
        return limits.v_max_ms
    g = max(max(abs(a.gamma0), abs(a.gamma0 + a.turn * a.length / a.radius)) for a in arcs)
    az_eff = limits.a_z_ms2 - limits.a_l_ms2 * np.sin(g)
    return float(min(limits.v_max_ms, np.sqrt(az_eff * limits.path.vertical_radius_m)))


@dataclass(frozen=True)
class TW:
    """A TW centre (position [m], time [s])."""

    position: Array
    t_s: float


@dataclass
class Leg:
    from_tw: int  # 1-based
    to_tw: int
    t0: float
    t1: float
    _: KW_ONLY
    path: LegPath
    profile: SpeedProfile
    ends: LegEnds  # what Algorithm 1 designed the path for (Algorithm 2's boundary directions)


def boundary_direction(tws: list[TW], j: int, speed: float) -> tuple[float, float | None]:
    """Algorithm 2, lines 2-21: heading at TW j+1 and its vertical rule (None: vzF undefined)."""
    i, f = tws[j], tws[j + 1]
    if j + 2 < len(tws):
        n = tws[j + 2]
    else:
        n = TW(2 * f.position - i.position, 2 * f.t_s - i.t_s)
    vsl = np.linalg.norm(f.position - i.position) / (f.t_s - i.t_s) - speed
    vsl_next = np.linalg.norm(n.position - f.position) / (n.t_s - f.t_s) - speed
    if vsl * vsl_next >= 0:
        alpha = vsl_next / (vsl + vsl_next) if (vsl + vsl_next) != 0 else 0.5
    else:
        alpha = 0.0 if vsl < vsl_next else 1.0
    d1 = (f.position - i.position)[:2]
    d2 = (n.position - f.position)[:2]
    u1 = d1 / np.linalg.norm(d1) if np.linalg.norm(d1) > 0 else np.zeros(2)
    u2 = d2 / np.linalg.norm(d2) if np.linalg.norm(d2) > 0 else np.zeros(2)
    v = alpha * u1 + (1 - alpha) * u2
    if np.linalg.norm(v) < 1e-9:
        v = u1 if np.linalg.norm(u1) > 0 else u2
    psi_f = float(np.arctan2(v[1], v[0]))
    same = abs(i.position[2] - f.position[2]) < 1e-6 or abs(f.position[2] - n.position[2]) < 1e-6
    return psi_f, (0.0 if same else None)


class Trajectory:
    """The planned reference: legs between consecutive TWs, sampled by :meth:`reference`."""

    def __init__(self, tws: list[TW], legs: list[Leg], limits: DesignLimits) -> None:
        self.tws, self.legs, self.limits = tws, legs, limits
        prims = [p for leg in legs for p in leg.path.primitives]
        self._prims = PrimitiveArrays.of(prims)
        self.primitives = prims
        self._prim_start = np.concatenate([[0.0], np.cumsum(self._prims.length)])
        # global speed pieces: start time, start distance, start speed, acceleration; each leg
        # starts exactly at the cumulative length of the paths before it (no round-off drift)
        starts, dists, speeds, accs = [], [], [], []
        leg_start = 0.0
        for leg in legs:
            t, d = leg.t0, leg_start
            pr = leg.profile
            for dur, v, a in zip(pr.durations, pr.speeds, pr.accels, strict=True):
                starts.append(t)
                dists.append(d)
                speeds.append(v)
                accs.append(a)
                d += v * dur + 0.5 * a * dur * dur
                t += dur
            leg_start += leg.path.length_m
        self._t = np.array(starts)
        self._d = np.array(dists)
        self._v = np.array(speeds)
        self._a = np.array(accs)
        self.t_start, self.t_end = tws[0].t_s, tws[-1].t_s
        self.total_length = float(self._prim_start[-1])

    def distance(self, t: Array) -> tuple[Array, Array, Array]:
        """(arc length, speed, acceleration) at times t, by (4.71); held beyond the ends."""
        t = np.asarray(t, dtype=float)
        mn, mx = np.minimum, np.maximum  # ufuncs: np.clip's wrapper dominated small calls
        tc = mn(mx(t, self.t_start), self.t_end)
        k = mn(mx(np.searchsorted(self._t, tc, side="right") - 1, 0), len(self._t) - 1)
        tau = tc - self._t[k]
        v = self._v[k] + self._a[k] * tau
        d = self._d[k] + self._v[k] * tau + 0.5 * self._a[k] * tau**2
        acc = np.where((t >= self.t_start) & (t <= self.t_end), self._a[k], 0.0)
        # beyond the ends: straight at the boundary velocity
        d = d + np.where(t > self.t_end, (t - self.t_end) * v, 0.0)
        d = d + np.where(t < self.t_start, (t - self.t_start) * v, 0.0)
        return d, v, acc

    def _at(self, t: Array) -> tuple[Array, Array, Array, Evaluation, NDArray[np.intp], Array]:
        """At times t: arc length, speed, acceleration (4.71), the primitives evaluated at the
        arc length clipped to the path (4.72), their indices, and the length past either end
        (flown straight)."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        d, v, acc = self.distance(t)
        mn, mx = np.minimum, np.maximum
        dc = mn(mx(d, 0.0), self.total_length)
        idx = mn(
            mx(np.searchsorted(self._prim_start, dc, side="right") - 1, 0),
            len(self._prims.length) - 1,
        )
        sigma = mn(mx(dc - self._prim_start[idx], 0.0), self._prims.length[idx])
        return d, v, acc, evaluate(self._prims, idx, sigma), idx, d - dc

    def reference(self, t: Array) -> dict[str, Array]:
        """Position, velocity, acceleration (n, 3), heading, path angle and speed (n,) at t [s].

        Exact: distance from the speed profile (4.71), arc length -> primitive and local
        parameter (4.72), primitive evaluated in closed form. Outside [t_first, t_last] the
        reference continues straight at its boundary velocity.
        """
        d, v, acc, ev, idx, beyond = self._at(t)
        pos = ev.position + beyond[:, None] * ev.tangent
        vel = v[:, None] * ev.tangent
        inside = ((d >= 0) & (d <= self.total_length))[:, None]
        accel = acc[:, None] * ev.tangent + np.where(inside, (v**2)[:, None] * ev.curvature, 0.0)
        return {
            "position": pos,
            "velocity": vel,
            "acceleration": accel,
            "psi": np.mod(ev.psi, 2 * np.pi),
            "gamma": ev.gamma,
            "speed": v,
            "primitive": idx,
        }

    def track(self, t: Array) -> tuple[Array, Array]:
        """The position (n, 3) and heading (n,) of :meth:`reference` alone (what the MPC
        tracks, every step)."""
        _, _, _, ev, _, beyond = self._at(t)
        return ev.position + beyond[:, None] * ev.tangent, ev.psi


def plan(
    tws: list[TW],
    limits: DesignLimits,
    psi0: float,
    gamma0: float = 0.0,
    shortest: bool = False,
) -> Trajectory:
    """Plan through ``tws`` starting at TW 1 with heading psi0 and path angle gamma0."""
    if len(tws) < 2:
        raise PlanError(1, 1, "need at least two TWs")
    for j in range(len(tws) - 1):
        if not tws[j + 1].t_s > tws[j].t_s:
            raise PlanError(j + 1, j + 2, "TW times must increase")
    v = limits.speed_ms
    last = len(tws)
    if not limits.v_min_ms <= v <= limits.v_max_ms:
        raise PlanError(
            1,
            last,
            f"nominal speed {v / MS_PER_KMH:.0f} km/h outside [{limits.v_min_ms / MS_PER_KMH:.0f}, "
            f"{limits.v_max_ms / MS_PER_KMH:.0f}] km/h (Vmin, and Vmax or the speed at which "
            f"turns of R = {limits.path.turn_radius_m / 1e3:.1f} km keep phi_max)",
        )
    v_pull = np.sqrt(limits.a_z_ms2 * limits.path.vertical_radius_m)
    if v > v_pull:
        raise PlanError(
            1,
            last,
            f"nominal speed {v / MS_PER_KMH:.0f} km/h: path-angle arcs of R_gamma = "
            f"{limits.path.vertical_radius_m / 1e3:.1f} km exceed aZ above "
            f"{v_pull / MS_PER_KMH:.0f} km/h (4.14)",
        )
    if not limits.path.gamma_min_rad <= gamma0 <= limits.path.gamma_max_rad:
        raise PlanError(1, 2, f"initial path angle {np.degrees(gamma0):.2f} deg outside the limits")
    paths: list[LegPath] = []
    leg_ends: list[LegEnds] = []
    psi_i, gam_i = psi0, gamma0
    for j in range(len(tws) - 1):
        psi_f, gam_rule = boundary_direction(tws, j, v)
        ends = LegEnds(
            tws[j].position, psi_i, gam_i, tws[j + 1].position, psi_f=psi_f, gamma_f=gam_rule
        )
        dref = 0.0 if shortest else v * (tws[j + 1].t_s - tws[j].t_s)
        try:
            path = design_leg(ends, limits.path, dref)
        except LegInfeasible as exc:
            raise PlanError(j + 1, j + 2, str(exc)) from None
        paths.append(path)
        leg_ends.append(ends)
        psi_i, gam_i = psi_f, path.gamma_f  # Algorithm 2 lines 24-27
    durations = [tws[j + 1].t_s - tws[j].t_s for j in range(len(tws) - 1)]
    caps = [leg_speed_cap(p, limits) for p in paths]
    speeds = boundary_speeds(
        [p.length_m for p in paths], durations, v, limits.v_min_ms, caps, tol=1e-3
    )
    legs = []
    for j, (path, dt, (v1, v2, const)) in enumerate(zip(paths, durations, speeds, strict=True)):
        if const:
            prof = constant_profile(v, dt)
        else:
            prof = None
            for acc in (limits.accel_ms2, limits.a_l_ms2):  # gentle first, then (2.5)'s bound
                try:
                    prof = pwa_profile(path.length_m, dt, v1, v2, limits.v_min_ms, caps[j], acc)
                    break
                except TimeLawInfeasible as exc:
                    reason = str(exc)
            if prof is None:
                raise PlanError(j + 1, j + 2, reason)
        legs.append(
            Leg(j + 1, j + 2, tws[j].t_s, tws[j + 1].t_s, path=path, profile=prof, ends=leg_ends[j])
        )
    return Trajectory(tws, legs, limits)
