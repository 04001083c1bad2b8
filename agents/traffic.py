"""What an aircraft knows of the others beyond their ADS-B state: their intent, as each one's
agent broadcasts it every step (the TWFLEET_INTENT messages of the twfleet MAVLink dialect,
forwarded by the world to the aircraft within ADS-B range). Pure values, no transport: the
agents may consume them without the comms package.

An intent made at step k holds the sender's predicted positions at t_k + i Ts, i = 1..M
((3.32) with its MPC's u and the mean scenario wind, ``AgentStep.predicted``), the bounds h
of its position error there (``AgentStep.mpc.h``: component-wise (h_L, h_l, h_v), or the
2-norm's sqrt(h) in all three columns), the next TW of its plan, and the separating
half-spaces it keeps against the aircraft it is resolving conflicts with (avoidance "mpc"), so
that each of those keeps to the other side (agents.avoidance).
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple, Protocol

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]


class NextTW(NamedTuple):
    """A TW of a plan: its 1-based index, the time its centre is to be crossed [s] and the
    centre, ENU [m]."""

    index: int
    t_s: float
    x: float
    y: float
    z: float


class Resolving(NamedTuple):
    """A conflict the sender is resolving: the intruder's ICAO address, the time the
    resolution began [s], the conflict window [s] and the unit normal (ENU) of the half-space
    it keeps, pointing from the intruder to the sender's side, and the pair's plane: n . p =
    offset + offset_rate (tau - t) at time tau, t the intent's time."""

    icao: int
    t_s: float
    t_in: float
    t_out: float
    nx: float
    ny: float
    nz: float
    offset: float = 0.0
    offset_rate: float = 0.0


class _TWLike(Protocol):
    position: Array
    t_s: float


def next_tw(tws: Sequence[_TWLike], t: float) -> NextTW | None:
    """The first TW of ``tws`` whose time is after ``t``; None once the last one's time has
    come."""
    for i, tw in enumerate(tws):
        if tw.t_s > t:
            x, y, z = (float(v) for v in tw.position[:3])
            return NextTW(i + 1, float(tw.t_s), x, y, z)
    return None


def altitude_span(z: Array, tw_z: float | None) -> tuple[float, float]:
    """The altitudes [m] a path spans: its points' z and its next TW's (None: none)."""
    lo, hi = float(np.min(z)), float(np.max(z))
    if tw_z is not None:
        lo, hi = min(lo, float(tw_z)), max(hi, float(tw_z))
    return (lo, hi)


def horizon_bounds(h: Array, m: int) -> tuple[Array, bool]:
    """The bounds of an intent, (M, 3) [m], from an MPC's h: component-wise (M, 3) as they
    are; a 2-norm program's (M, 1) squared distance [m^2] as sqrt(h) in all three columns
    (NaN stays NaN). Returns them and whether they are the 2-norm's; NaN without h."""
    h = np.asarray(h, dtype=float)
    if h.ndim != 2 or h.shape[0] != m or h.shape[1] not in (1, 3):
        return np.full((m, 3), np.nan), False
    if h.shape[1] == 3:
        return h.copy(), False
    r = np.sqrt(np.maximum(h[:, 0], 0.0))  # np.maximum keeps NaN
    return np.repeat(r[:, None], 3, axis=1), True


def _frozen(a: Array, shape: tuple[int, ...]) -> Array:
    out = np.array(a, dtype=float).reshape(shape)
    out.flags.writeable = False  # one Intent is shared by every receiver of a process
    return out


@dataclass(frozen=True, eq=False)
class Intent:
    """One aircraft's intent made at control step ``step`` (time ``t_s``): ``positions``
    (M, 3) ENU [m] at t_s + i ``ts_s``, i = 1..M, and ``bounds`` (M, 3) [m] on its position
    error there (along-track L, lateral l, vertical v; with ``two_norm`` the 2-norm's
    sqrt(h) in all three); ``next_tw`` None once its plan has none left; ``resolutions`` the
    conflicts it is resolving. ``icao`` is the aircraft's ICAO address, as in its ADS-B
    reports. Arrays are read-only."""

    icao: int
    step: int
    t_s: float
    ts_s: float
    positions: Array
    bounds: Array
    two_norm: bool = False
    next_tw: NextTW | None = None
    resolutions: tuple[Resolving, ...] = ()

    def __post_init__(self) -> None:
        p = np.asarray(self.positions, dtype=float)
        if p.ndim != 2 or p.shape[1] != 3 or len(p) == 0:
            raise ValueError(f"an intent's positions are (M, 3), M >= 1; got {p.shape}")
        object.__setattr__(self, "positions", _frozen(p, p.shape))
        b = np.asarray(self.bounds, dtype=float)
        if b.shape != p.shape:
            raise ValueError(f"an intent's bounds are (M, 3) as its positions; got {b.shape}")
        object.__setattr__(self, "bounds", _frozen(b, b.shape))
        if self.next_tw is not None and not isinstance(self.next_tw, NextTW):
            object.__setattr__(self, "next_tw", NextTW(*self.next_tw))
        res = sorted((Resolving(*r) for r in self.resolutions), key=lambda r: r.icao)
        object.__setattr__(self, "resolutions", tuple(res))  # by intruder: one order

    @property
    def horizon(self) -> int:
        """M."""
        return len(self.positions)

    @functools.cached_property
    def times(self) -> Array:
        """The times of the positions, t_s + i ts_s, i = 1..M [s] (computed once: an intent is
        shared by every receiver of a process)."""
        out = self.t_s + self.ts_s * np.arange(1, self.horizon + 1)
        out.flags.writeable = False
        return out

    @functools.cached_property
    def separation_bounds(self) -> tuple[Array, Array]:
        """The bounds as separation takes them, (M,) each [m]: horizontal hypot(L, l) (the
        2-norm's as it is), vertical v; NaN (no bound) as 0."""
        b = np.where(np.isnan(self.bounds), 0.0, self.bounds)
        bh = b[:, 0] if self.two_norm else np.hypot(b[:, 0], b[:, 1])
        return bh, b[:, 2]

    @functools.cached_property
    def z_span(self) -> tuple[float, float]:
        """The altitudes [m] the intent spans: its positions' and its next TW's."""
        return altitude_span(self.positions[:, 2], None if self.next_tw is None else self.next_tw.z)

    @property
    def first_bound(self) -> Array:
        """The step-1 bounds (3,) [m]."""
        return self.bounds[0]

    def resolving(self, icao: int) -> Resolving | None:
        """Its resolution against the aircraft ``icao``, if it is resolving one."""
        for r in self.resolutions:
            if r.icao == icao:
                return r
        return None

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Intent):
            return NotImplemented
        return (
            (
                self.icao,
                self.step,
                self.t_s,
                self.ts_s,
                self.two_norm,
                self.next_tw,
                self.resolutions,
            )
            == (
                other.icao,
                other.step,
                other.t_s,
                other.ts_s,
                other.two_norm,
                other.next_tw,
                other.resolutions,
            )
            and np.array_equal(self.positions, other.positions)
            and np.array_equal(self.bounds, other.bounds, equal_nan=True)
        )

    __hash__ = None  # type: ignore[assignment]


__all__ = ["Intent", "NextTW", "Resolving", "altitude_span", "horizon_bounds", "next_tw"]
