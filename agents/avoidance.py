"""Separation assurance onboard one aircraft: conflict detection on its own traffic picture
and the separating half-spaces that the scenario program keeps (avoidance "mpc"), or BlueSky's
MVP velocity as a temporary reference (avoidance "mvp"). Pure computation, SI units, ENU.

Detection. Every step, the aircraft's plan (its reference trajectory, what it means to fly) is
compared with each other aircraft's expected path over the look-ahead, sampled every Ts: the
other's broadcast intent (its MPC's predicted positions, TWFLEET_INTENT), then a straight line
to its next TW at that TW's time, then straight on (straight on from the intent's end when
that line asks more than TW_SPEED_FACTOR times its speed: a TW it can no longer meet, late or
off its plan while it resolves, due just after the intent's end would otherwise send it there
at thousands of m/s); without an intent, its ADS-B state extrapolated (state-based, as
BlueSky's StateBased CD). A conflict is a sample where the two are closer than the minima
both horizontally and vertically. For the resolution the minima
grow by RESO_MARGIN (BlueSky's resofach 1.05) and by the other's broadcast bound h at that
time (its tracking error bound: hypot(h_L, h_l) horizontally, h_v vertically).

Resolution "mpc". One separating half-space per intruder, chosen when its conflict starts and
kept until it ends (so that the program does not jump between sides):
  * vertical, n = +-z, when the plan and the intruder's path are already VERTICAL_FRACTION
    of the vertical minimum apart at the closest approach and keep that order over the
    window and the two are in that order now (widening that gap is cheapest; in the other
    order, off their plans, it would make them swap levels through each other), unless that
    would squeeze either aircraft between one above and one below (SeparationAssurance._score);
  * otherwise horizontal (half_space_normal): along the relative position at the closest
    approach plus TURN_RIGHT_WEIGHT times the right-hand directions' difference (head-on,
    or a crossing designed to meet: "both turn right"); on one track and line the smaller
    key to the tracks' common right, the other left; the side flipped when it points
    against the half-spaces already kept.
The pair keeps one plane: the resolution that began first leads (its normal adopted, its
plane broadcast in TWFLEET_RESOLUTION); one found in an intent against this aircraft is
joined.
Both aircraft are cooperative, each taking half: every rule is antisymmetric (the intruder,
from its side, finds -n), so the two never mirror each other into a new conflict, and each
keeps to its side of the plane through the midpoint of the two unresolved paths (its own
plan, and the intruder's expected path as it was when the resolution began), half the
minimum plus the intruder's broadcast bound away: together, the minimum. At each horizon step
whose time falls in the conflict window (joined with the ADS-B states' conflict window; a
vertical half-space whose order the two keep, from now on: SeparationAssurance._window) this
holds for every wind scenario (agents.mpc.SeparationRows: the row-wise worst case of (5.29));
the part of the window beyond the horizon is asked, at up to CONTINUATION_ROWS times, of the
straight continuations of an early step (CONTINUATION_STEP: without it the program puts the
maneuver off to the end of every horizon, where its discounted inputs cost least) and of the
last, plus the plan's bend over the same time (_bend: what continues is the deviation from
the plan, along its turns and level changes).
The rows are soft (an exact-penalty slack, recorded when positive), each row's penalty the
heavier the nearer its time (slack_penalty): a squeezed aircraft gives up the far rows first.
Escapes (SeparationAssurance._escapes): a conflict of the two ADS-B states beginning within
ESCAPE_S that no resolution keeps apart (none yet, or the rows of a horizontal one short by
over ESCAPE_SHORT_M, the program's slack, for ESCAPE_SHORT_STEPS steps) is resolved from the
states: vertically in the order the two are in now, about the level plane through their
midpoint, from now on. The plans' half-spaces are chosen minutes ahead; an aircraft already
kilometres off its plan may not reach them, and under a minute ahead only a vertical
separation is within reach.
A resolution ends once the plan itself has been clear of that intruder for CLEAR_STEPS steps:
the MPC then tracks the plan again.

Resolution "mvp". BlueSky's Modified Voltage Potential (agents.mvp) on the state-based
conflicts; its velocity, flown straight from the current position, is the reference the MPC
tracks while the conflict lasts.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import KW_ONLY, dataclass, field, replace

import numpy as np
from numpy.typing import NDArray

from agents.detection import Detection, intent_based_own, state_based_own, state_pairs
from agents.mpc import SeparationRows
from agents.mvp import MVPSettings, mvp_velocity, still_active
from agents.traffic import altitude_span

Array = NDArray[np.float64]

AVOIDANCE = ("none", "mpc", "mvp")
RESO_MARGIN = 0.05  # the minima grow by 5 % for the resolution (BlueSky's resofach 1.05)
TURN_RIGHT_WEIGHT = 0.2  # the right-hand term of the normal against r_cpa / h (head-on)
# below this the normal's two terms are noise (r_cpa < 0.1 h and tracks within 30 deg: an
# overtaking on one line, where each side's r_cpa comes from its own velocity estimate)
SAME_LINE = 0.1
# a vertical half-space when the paths are this much of the vertical minimum apart at the
# closest approach (and stay in that order over the conflict window)
VERTICAL_FRACTION = 0.9
CLEAR_STEPS = 5  # steps with the plan clear of an intruder before its resolution ends
CONTINUATION_ROWS = 4  # times beyond the horizon per intruder (straight continuations)
CONTINUATION_STEP = 3  # the early step whose straight continuation is asked too (k+4)
# the candidates of the path detection: straight relative motion within h + 20 km (a plan's
# turn of 25 deg at mid look-ahead moves an aircraft 14 km off its straight line at 300 s:
# the pairs this leaves out are those whose conflict still lies beyond ~150 s, found later)
REACH_MARGIN_M = 20e3
# ... and within v + 400 m vertically on straight lines (a level change the intent does not
# show yet, one flight level of the generator, 336 m, is found once it does: 40 s ahead)
VERTICAL_REACH_MARGIN_M = 400.0
# a vertical speed under 1.5 m/s (300 ft/min) is level flight: the extrapolations take it as
# 0 (the vertical wind moves a level aircraft by ~1 m/s, which over the look-ahead of 300 s
# would invent 300 m of vertical separation, or of conflict)
VS_LEVEL_MS = 1.5
# a new horizontal half-space whose normal points against a kept one's by more than this
# (cosine) takes its other side (SeparationAssurance._compatible)
SQUEEZE_DOT = 0.2
# an expected path goes to the next TW at its time only at up to this times the speed at the
# end of the intent (agents.avoidance.reaches)
TW_SPEED_FACTOR = 1.25
# the lightest separation slack penalty, against the one at the horizon's end (slack_penalty)
PENALTY_FLOOR = 0.1
# an intruder's normal within this of -n (per component; its intent carries it as float32)
# is already the other side of the own one
ADOPT_ATOL = 1e-4
# a state-based conflict (the two ADS-B states) beginning within this [s] escapes: resolved
# vertically from the current states (SeparationAssurance._escapes), whatever the plans say
ESCAPE_S = 60.0
# ... in the order the two are in now; when closer than this [m] vertically, the smaller key
# goes up (the two views of the altitudes differ by the sensor noise)
ESCAPE_TIE_M = 15.0
# ... when it has no resolution yet, or the rows of its resolution were short by more than
# this [m] at the last step (their slack: out of the aircraft's reach; a resolution that
# keeps them apart is left alone, though the states, straight on, meet in its turns)
ESCAPE_SHORT_M = 100.0
ESCAPE_SHORT_STEPS = 3  # ... at this many steps in a row (one short solve is no trend)
# ... and in the other order when that one squeezes either aircraft and this one does not, if
# closer than this [m] vertically (swapping levels farther apart under a minute ahead would
# take them through each other)
ESCAPE_SWAP_M = 100.0


@dataclass(frozen=True)
class Minima:
    """Separation minima and look-ahead [m, m, s] (scenario [separation])."""

    h_m: float = 9260.0
    v_m: float = 304.8
    lookahead_s: float = 300.0


@dataclass(frozen=True)
class TheirResolution:
    """Another aircraft's resolution against the own one, as its intent carries it: the time
    it began [s], its unit normal (3,) (from the own aircraft to it), its conflict window
    (absolute times [s]) and the plane of the pair."""

    t_s: float
    normal: Array
    window: tuple[float, float]
    # the pair's plane it keeps to: n . p = c0 + c1 (tau - t_ref) at time tau, (c0, c1, t_ref)
    plane: tuple[float, float, float] | None = None


@dataclass(frozen=True)
class OtherAircraft:
    """One other aircraft of the picture: its ADS-B state at the own step's time t, and its
    intent if it broadcast one (positions at ``path_t``, bounds there, next TW)."""

    key: str
    position: Array  # (3,) ENU [m]
    velocity: Array  # (3,) ground [m/s]
    _: KW_ONLY
    path_t: Array | None = None  # (L,) [s]
    path: Array | None = None  # (L, 3) [m]
    bound_h: Array | None = None  # (L,) [m]
    bound_v: Array | None = None  # (L,) [m]
    next_tw: tuple[float, Array] | None = None  # (t [s], position (3,))
    # its own resolution against this aircraft, from its intent
    resolving: TheirResolution | None = None
    # the normals (k, 3) of the half-spaces it keeps against third aircraft (its intent)
    kept: Array | None = None

    def positions(self, t: Array, t_now: float) -> Array:
        """Its expected positions (T, 3) at times t: the intent, then straight to its next TW
        (at that TW's time), then straight on; without an intent, its state extrapolated."""
        t = np.asarray(t, dtype=float)
        if self.path is None or self.path_t is None or len(self.path_t) == 0:
            return self.position[None] + (t - t_now)[:, None] * level(self.velocity)[None]
        keep = self.path_t > t_now + 1e-9  # the intent's points after the ADS-B state
        pt, pp = self.path_t[keep], self.path[keep]
        if len(pt) == 0:
            return self.position[None] + (t - t_now)[:, None] * level(self.velocity)[None]
        knots_t, knots_p = [t_now, *pt], [self.position, *pp]
        v_end = (pp[-1] - pp[-2]) / (pt[-1] - pt[-2]) if len(pt) > 1 else self.velocity
        if self.next_tw is not None and self.next_tw[0] > pt[-1] + 1e-6:
            t_tw, p_tw = self.next_tw
            v_tw = (p_tw - pp[-1]) / (t_tw - pt[-1])
            if reaches(v_tw[None], v_end[None])[0]:
                v_end = v_tw
                knots_t.append(t_tw)
                knots_p.append(np.asarray(p_tw, dtype=float))
        kt, kp = np.asarray(knots_t), np.asarray(knots_p)
        out = np.column_stack([np.interp(t, kt, kp[:, c]) for c in range(3)])
        after = t > kt[-1]
        out[after] = kp[-1] + (t[after] - kt[-1])[:, None] * v_end
        before = t < kt[0]
        out[before] = kp[0] + (t[before] - kt[0])[:, None] * self.velocity
        return out

    def z_span(self) -> tuple[float, float]:
        """The altitudes [m] its intent spans (its horizon and next TW); NaN without one."""
        if self.path is None or len(self.path) == 0:
            return (np.nan, np.nan)
        tw = self.next_tw
        return altitude_span(self.path[:, 2], None if tw is None else tw[1][2])

    def bounds(self, t: Array) -> tuple[Array, Array]:
        """Its broadcast bounds (horizontal, vertical) [m] at times t (the last beyond)."""
        t = np.asarray(t, dtype=float)
        if self.bound_h is None or self.path_t is None or len(self.path_t) == 0:
            return np.zeros(len(t)), np.zeros(len(t))
        return (np.interp(t, self.path_t, self.bound_h), np.interp(t, self.path_t, self.bound_v))


@dataclass(frozen=True)
class Conflict:
    """A predicted loss of separation with one other aircraft over the look-ahead."""

    key: str
    t_in: float  # absolute times [s] of the first and last sample in conflict
    t_out: float
    t_cpa: float  # the sample of smallest horizontal distance in the window
    d_cpa: float  # that distance [m]
    method: str  # "intent" (its broadcast path) | "state" (its ADS-B state) | "held"


def expected_paths(others: list[OtherAircraft], own_t: Array, t_now: float) -> Array:
    """Every other's :meth:`OtherAircraft.positions` at own_t (T,), (n, T, 3): in one pass per
    horizon length for the intents on the own sample grid (the lockstep's: an intent of the
    last step has its positions at own_t[0..M-1]), one by one for the others. Each row is what
    it would be alone (every operation is row by row): a process may keep each aircraft's row
    for all its receivers of a step (``Picture.paths``)."""
    n, t_len = len(others), len(own_t)
    out = np.empty((n, t_len, 3))
    ts = own_t[1] - own_t[0] if t_len > 1 else 0.0
    by_m: dict[int, list[int]] = {}
    for j, o in enumerate(others):
        pt = o.path_t
        if (pt is not None and len(pt) >= 2 and len(pt) <= t_len and abs(pt[0] - t_now) < 1e-6
                and abs(pt[1] - pt[0] - ts) < 1e-9):  # fmt: skip
            by_m.setdefault(len(pt), []).append(j)
        else:
            out[j] = o.positions(own_t, t_now)
    for m, grid in by_m.items():
        out[grid] = _on_grid([others[j] for j in grid], m, own_t, ts)
    return out


def _on_grid(g: list[OtherAircraft], m: int, own_t: Array, ts: float) -> Array:
    """:func:`expected_paths` of intents of horizon m on the own grid, (k, T, 3)."""
    path = np.stack([o.path for o in g])  # (k, M, 3)
    path[:, 0] = [o.position for o in g]  # now: the ADS-B state, as positions() does
    q = np.empty((len(g), len(own_t), 3))
    q[:, :m] = path
    end_t = own_t[m - 1]
    v_end = (path[:, -1] - path[:, -2]) / ts
    after = own_t[m:] - end_t  # (T - M,)
    # toward its next TW (at that TW's time), then straight on; without one ahead, straight
    tw = [(i, o.next_tw) for i, o in enumerate(g)
          if o.next_tw is not None and o.next_tw[0] > end_t + 1e-6]  # fmt: skip
    if tw:
        rows = np.array([i for i, _ in tw])
        t_tw = np.array([nt[0] for _, nt in tw])
        p_tw = np.array([nt[1] for _, nt in tw], dtype=float)
        v_tw = (p_tw - path[rows, -1]) / (t_tw - end_t)[:, None]
        ok = reaches(v_tw, v_end[rows])
        v_end[rows[ok]] = v_tw[ok]
    q[:, m:] = path[:, -1, None] + after[None, :, None] * v_end[:, None]
    return q


def reaches(v_tw: Array, v_end: Array) -> NDArray[np.bool_]:
    """Whether the velocities v_tw (n, 3) that reach each one's next TW at its time from the
    end of its intent are within TW_SPEED_FACTOR of its speed there, v_end (n, 3): a TW it
    can no longer meet (late, or off its plan while it resolves) would ask thousands of m/s
    when its time is just after the intent's end; its expected path goes straight on then."""
    lim = TW_SPEED_FACTOR * np.maximum(np.linalg.norm(v_end, axis=1), 1.0)
    return np.linalg.norm(v_tw, axis=1) <= lim


def detect(
    t_now: float,
    own_t: Array,
    own_path: Array,
    others: list[OtherAircraft],
    h_m: float | Array,
    v_m: float | Array,
    q: Array | None = None,
) -> list[Conflict]:
    """Conflicts of the own path (positions (T, 3) at times own_t, own_t[0] = now) with each
    other aircraft's expected path (``q`` (n, T, 3) if given, else :func:`expected_paths`):
    the intent-based detection of the analysis (agents.detection.intent_based_own), with
    minima per other when arrays (n,) (one pass at their largest, then each candidate at its
    own)."""
    if not others:
        return []
    if q is None:
        q = expected_paths(others, own_t, t_now)  # (n, T, 3)
    tau = own_t - t_now
    h, v = np.broadcast_to(h_m, len(others)), np.broadcast_to(v_m, len(others))
    det = intent_based_own(own_path, q, tau, float(h.max()), float(v.max()), tau[-1])
    out = []
    for row, jj in enumerate(det.pairs[:, 1]):
        j = int(jj) - 1
        if h[j] < h.max() or v[j] < v.max():  # its own minima
            d = intent_based_own(own_path, q[j : j + 1], tau, float(h[j]), float(v[j]), tau[-1])
            if not len(d.pairs):
                continue
            i = 0
        else:
            d, i = det, row
        t_in, t_out, t_cpa, d_cpa = d.t_in[i], d.t_out[i], d.t_cpa[i], d.d_cpa[i]
        o = others[j]
        out.append(Conflict(o.key, t_now + float(t_in), t_now + float(t_out),
                            t_now + float(t_cpa), float(d_cpa),
                            "intent" if o.path is not None else "state"))  # fmt: skip
    return out


@dataclass(frozen=True)
class Picture:
    """The traffic picture as one step's detection takes it: every other aircraft's key, ENU
    position and ground velocity (n, 3), and ``make(j)`` its OtherAircraft with its intent,
    asked only of the candidates (building one is what costs, at a hundred neighbours)."""

    keys: list[str] | NDArray[np.object_]  # (n,) the callsigns
    positions: Array
    velocities: Array
    make: Callable[[int], OtherAircraft]
    # (n, 2) the altitudes [m] each one's intent spans (its horizon and next TW; NaN without
    # an intent), and which ones resolve a conflict with the own aircraft (their intents say)
    z_span: Array | None = None
    resolving: NDArray[np.intp] | None = None
    # ``paths(idx, own_t, t_now)``: expected_paths of the candidates idx, (len(idx), T, 3),
    # where the picture's source keeps each aircraft's row for all its receivers of a step
    # (None: made from ``make``)
    paths: Callable[[NDArray[np.intp], Array, float], Array] | None = None

    def expected(self, idx: NDArray[np.intp], others: list[OtherAircraft], own_t: Array,
                 t_now: float) -> Array:  # fmt: skip
        """expected_paths of the candidates idx (``others``, their OtherAircraft)."""
        if self.paths is None:
            return expected_paths(others, own_t, t_now)
        return self.paths(idx, own_t, t_now)

    @classmethod
    def of(cls, others: list[OtherAircraft]) -> Picture:
        p = np.array([o.position for o in others]).reshape(-1, 3)
        v = np.array([o.velocity for o in others]).reshape(-1, 3)
        span = np.array([o.z_span() for o in others]).reshape(-1, 2)
        mine = np.flatnonzero([o.resolving is not None for o in others])
        return cls([o.key for o in others], p, v, others.__getitem__, span, mine)


def reach_masks(
    own_p: Array,
    own_v: Array,
    p: Array,
    v: Array,
    r_m: float,
    lookahead_s: float,
    vr_m: float = np.inf,
    own_z: Array | None = None,
    z_span: Array | None = None,
) -> NDArray[np.bool_]:
    """Which of the aircraft at p, v (n, 3) come within r_m horizontally of each own aircraft
    at own_p, own_v (A, 3) in [0, lookahead] on straight lines, and within vr_m vertically at
    some time of it (level flight as level; the altitudes also span ``own_z`` (A, 2), (lo,
    hi) of each own plan, and each one's ``z_span`` (n, 2), its intent's, where not NaN):
    (A, n), the candidates of the path detection. Element by element: a pair's answer is the
    same alone or among others (a host asks it for all its agents at once)."""
    dx, dy = p[None, :, 0] - own_p[:, 0, None], p[None, :, 1] - own_p[:, 1, None]
    ux, uy = v[None, :, 0] - own_v[:, 0, None], v[None, :, 1] - own_v[:, 1, None]
    vv = ux * ux + uy * uy
    tc = np.minimum(np.maximum(-(dx * ux + dy * uy) / np.maximum(vv, 1e-12), 0.0), lookahead_s)
    near = np.hypot(dx + tc * ux, dy + tc * uy) < r_m
    if np.isfinite(vr_m):
        vz = np.where(np.abs(v[:, 2]) < VS_LEVEL_MS, 0.0, v[:, 2])
        own_vz = np.where(np.abs(own_v[:, 2]) < VS_LEVEL_MS, 0.0, own_v[:, 2])
        z1 = p[:, 2] + vz * lookahead_s
        b_lo, b_hi = np.minimum(p[:, 2], z1), np.maximum(p[:, 2], z1)
        if z_span is not None and len(z_span):
            b_lo, b_hi = np.fmin(b_lo, z_span[:, 0]), np.fmax(b_hi, z_span[:, 1])
        a0 = own_p[:, 2]
        a1 = a0 + own_vz * lookahead_s
        a_lo, a_hi = np.minimum(a0, a1), np.maximum(a0, a1)
        if own_z is not None:
            a_lo, a_hi = np.minimum(a_lo, own_z[:, 0]), np.maximum(a_hi, own_z[:, 1])
        apart = (b_lo[None] - a_hi[:, None] >= vr_m) | (a_lo[:, None] - b_hi[None] >= vr_m)
        near &= ~apart
    return near


@dataclass(frozen=True)
class OwnDetections:
    """A step's state-based detection of one own aircraft against its candidates ``idx``
    (indices into its picture): state_based_own of its state against their ADS-B states (level
    flight as level), pairs (0, 1 + j)."""

    idx: NDArray[np.intp]
    state: Detection


def own_detections(
    own_states: list[tuple[Array, Array]],
    states: list[tuple[Array, Array]],
    h_m: float,
    v_m: float,
    lookahead_s: float,
) -> list[Detection]:
    """state_based_own of each own aircraft's (ground position, velocity) own_states[a]
    against states[a] ((n_a, 3) positions and velocities), for all in one pass over all their
    pairs (the test is pair by pair: each aircraft's Detection is the same bits as its own).
    The intent-based test stays each agent's: it reads every pair's whole look-ahead, so a
    pass over all pairs costs as much as one per agent (measured)."""
    sizes = [len(p) for p, _ in states]  # (at least one own aircraft)
    pairs = np.column_stack([np.repeat(np.arange(len(sizes)), sizes),
                             np.concatenate([np.arange(1, n + 1) for n in sizes])]
                            ).astype(np.intp)  # fmt: skip
    dp = np.concatenate([p - o[0] for o, (p, _) in zip(own_states, states, strict=True)])
    dv = np.concatenate([v - o[1] for o, (_, v) in zip(own_states, states, strict=True)])
    return _split(state_pairs(pairs, dp, dv, h_m, v_m, lookahead_s), len(sizes))


def _split(det: Detection, n: int) -> list[Detection]:
    """A Detection of the pairs (a, 1 + j) of n own aircraft as n of pairs (0, 1 + j)."""
    out = []
    for a in range(n):
        sel = det.pairs[:, 0] == a
        pr = det.pairs[sel].copy()
        pr[:, 0] = 0
        out.append(Detection(pr, det.t_cpa[sel], det.d_cpa[sel], det.t_in[sel],
                             t_out=det.t_out[sel]))  # fmt: skip
    return out


def level(v: Array) -> Array:
    """The velocity (3,), or velocities (n, 3), with a vertical speed under VS_LEVEL_MS taken
    as 0 (level flight)."""
    if v.ndim > 1:
        out = v.copy()
        out[np.abs(out[:, 2]) < VS_LEVEL_MS, 2] = 0.0
        return out
    if abs(v[2]) >= VS_LEVEL_MS:
        return v
    return np.array([v[0], v[1], 0.0])


def half_space_normal(
    r: Array,
    own_v: Array,
    other_v: Array,
    own_key: str,
    other_key: str,
    h_m: float,
    v_m: float,
    level_order: bool = True,
) -> tuple[Array, bool]:
    """The separating normal (3,) against another aircraft, and whether it is vertical
    (module doc), from the predicted geometry at the closest approach: r own minus other
    there, the two ground velocities there; ``level_order`` False when one is above the other
    at some time of the conflict window and below it at another (their paths cross in
    altitude: keeping them on their sides vertically would mean swapping their levels
    first). Antisymmetric, so that the other aircraft, from its side, finds -n: vertical
    (+-z) when r is at least VERTICAL_FRACTION of the vertical minimum high and the order
    holds;
    else horizontal, along r / h + TURN_RIGHT_WEIGHT (right_own - right_other) (both terms
    change sign with the roles: head-on, where r ~ 0, both turn right), and where that is
    under SAME_LINE (one track, one line) the smaller key turns to the tracks' common right,
    the other left."""
    if abs(r[2]) >= VERTICAL_FRACTION * v_m and level_order:
        return np.array([0.0, 0.0, 1.0 if r[2] > 0 else -1.0]), True

    def right(v: Array) -> Array:
        s = np.hypot(v[0], v[1])
        return np.array([v[1], -v[0], 0.0]) / s if s > 0 else np.array([0.0, -1.0, 0.0])

    turn = right(own_v) - right(other_v)
    n = np.array([r[0], r[1], 0.0]) / h_m + TURN_RIGHT_WEIGHT * turn
    if np.hypot(n[0], n[1]) < SAME_LINE:  # one track, one line: the keys decide
        both = right(own_v) + right(other_v)  # the tracks' common right-hand side
        if np.hypot(both[0], both[1]) < 1e-9:  # opposite tracks: each to its right
            n = right(own_v)
        else:
            n = both if own_key < other_key else -both
    return n / np.hypot(n[0], n[1]), False


@dataclass(frozen=True)
class Reach:
    """One own aircraft's query of :func:`reach_masks`: its ground position and velocity (3,),
    its plan's altitudes over the look-ahead (lo, hi), the horizontal and vertical reach [m]
    and the look-ahead [s]."""

    own_p: Array
    own_v: Array
    own_z: tuple[float, float]
    r_m: float
    vr_m: float
    lookahead_s: float


@dataclass
class Resolution:
    key: str
    normal: Array
    vertical: bool
    started_s: float
    window: tuple[float, float]  # the conflict window last found (absolute times [s])
    other0: OtherAircraft | None = None  # the intruder as it was when the resolution began
    clear: int = 0  # consecutive steps with the plan clear of this intruder
    follower: bool = False  # it keeps to the other side of the intruder's plane (-n)
    plane: tuple[float, float] = (0.0, 0.0)  # n . p = c0 + c1 (tau - t) at the last step t
    # an escape (a state-based conflict under ESCAPE_S ahead): its plane, level through the
    # midpoint of the two ADS-B states when it began, n . p = c0 + c1 (tau - t0): (c0, c1, t0)
    fixed: tuple[float, float, float] | None = None


@dataclass
class AvoidanceStep:
    """What the assurance decided at one step."""

    rows: SeparationRows
    events: list[tuple[str, str]] = field(default_factory=list)
    conflicts: list[Conflict] = field(default_factory=list)
    reference: tuple[Array, Array] | None = None  # mvp: (positions (M, 3), headings (M,))
    active: list[str] = field(default_factory=list)  # intruders being resolved
    # mpc: (intruder, t began [s], window (t_in, t_out) [s], normal (3,), plane (c0 [m], c1
    # [m/s]) at t) of each, for the intent
    resolving: list[tuple[str, float, tuple[float, float], Array, tuple[float, float]]] = field(
        default_factory=list
    )


class SeparationAssurance:
    """One aircraft's detection and resolution state, step to step (module docstring)."""

    def __init__(
        self,
        mode: str,
        minima: Minima,
        own_key: str,
        horizon: int,
        ts: float,
        envelope: tuple[float, float, float] = (0.0, np.inf, np.inf),
    ) -> None:
        """``envelope``: (v_min, v_max [m/s], the largest vertical speed [m/s]) that caps the
        MVP velocity (BlueSky caps it to the performance envelope)."""
        if mode not in AVOIDANCE:
            raise ValueError(f"avoidance must be one of {AVOIDANCE}, got {mode!r}")
        self.mode, self.minima, self.key = mode, minima, own_key
        self.m, self.ts = int(horizon), float(ts)
        self.envelope = envelope
        self.mvp_settings = MVPSettings(h_m=minima.h_m, v_m=minima.v_m,
                                        lookahead_s=minima.lookahead_s)  # fmt: skip
        self._mvp_v: Array | None = None  # the resolution velocity being flown (mvp)
        self.active: dict[str, Resolution] = {}
        self._known: dict[str, int] = {}  # intruders in conflict: steps since last seen
        self._row_keys: list[str] = []  # the intruder of each row of the last step's rows
        # the steps in a row each intruder's rows were short by over ESCAPE_SHORT_M
        self._short: dict[str, int] = {}

    def reach(self, t: float, own_p: Array, own_v: Array, plan: Callable[[Array], Array]) -> Reach:
        """What :meth:`step` at t asks of :func:`reach_masks` for the own aircraft: a host
        asks it for all its agents at once and hands each its mask (``near``)."""
        return self._reach(own_p, own_v, plan(self.times(t)))

    def _reach(self, own_p: Array, own_v: Array, own_path: Array) -> Reach:
        mn, z = self.minima, own_path[:, 2]
        return Reach(np.asarray(own_p, dtype=float), np.asarray(own_v, dtype=float),
                     (float(z.min()), float(z.max())), mn.h_m + REACH_MARGIN_M,
                     mn.v_m + VERTICAL_REACH_MARGIN_M, mn.lookahead_s)  # fmt: skip

    def times(self, t: float) -> Array:
        """The look-ahead's sample times from t, every Ts."""
        return t + self.ts * np.arange(int(np.floor(self.minima.lookahead_s / self.ts)) + 1)

    def step(
        self,
        t: float,
        own_p: Array,
        own_v: Array,
        plan: Callable[[Array], Array],
        picture: Picture | list[OtherAircraft],
        near: NDArray[np.bool_] | None = None,
        found: OwnDetections | None = None,
    ) -> AvoidanceStep:
        """Detection and resolution at time t: own ground position and velocity, ``plan``
        (times -> positions (T, 3)) its reference. ``near``: the picture's reach mask if the
        host made it (:meth:`reach`, :func:`reach_masks`); ``found``: its state-based detection
        on those candidates (:func:`own_detections`), taken when they are this step's."""
        if not len(picture.keys if isinstance(picture, Picture) else picture) and not (
            self.active or self._known or self.mode == "mvp"
        ):  # nothing in range, nothing to clear: what the full pass would find, at once
            return AvoidanceStep(SeparationRows.none(), conflicts=[])
        mn = self.minima
        times = self.times(t)
        if not isinstance(picture, Picture):
            picture = Picture.of(picture)
        own_path = plan(times)
        if near is None:
            r = self._reach(own_p, own_v, own_path)
            near = reach_masks(r.own_p[None], r.own_v[None], picture.positions,
                               picture.velocities, r.r_m, r.lookahead_s, r.vr_m,
                               np.array([r.own_z]), picture.z_span)[0]  # fmt: skip
        else:
            near = near.copy()
        if picture.resolving is not None:  # those resolving with this one stay candidates
            near[picture.resolving] = True
        if self.active:  # ... and those it resolves with
            near |= np.isin(picture.keys, list(self.active))
        idx = np.flatnonzero(near)
        if found is not None and not np.array_equal(found.idx, idx):
            found = None  # more candidates (resolutions): its own detections
        others = [picture.make(int(j)) for j in idx]
        pos, vel = picture.positions[idx], picture.velocities[idx]
        q = picture.expected(idx, others, times, t) if others else None
        plain = detect(t, times, own_path, others, mn.h_m, mn.v_m, q)
        by_state: dict[str, Conflict] = {}  # the state-based detection on the ADS-B states
        if others:
            st = (state_based_own(own_p, level(own_v), pos, level(vel), mn.h_m, mn.v_m,
                                  mn.lookahead_s)
                  if found is None else found.state)  # fmt: skip
            for (_, j), t_in, t_out, t_cpa, d_cpa in zip(st.pairs, st.t_in, st.t_out, st.t_cpa,
                                                        st.d_cpa, strict=True):  # fmt: skip
                key = others[j - 1].key
                by_state[key] = Conflict(key, t + max(float(t_in), 0.0), t + float(t_out),
                                         t + float(t_cpa), float(d_cpa), "state")  # fmt: skip
            seen = {c.key for c in plain}
            plain += [c for k, c in by_state.items() if k not in seen]
        out = AvoidanceStep(SeparationRows.none(), conflicts=plain)
        for c in plain:  # an event when new, or back after CLEAR_STEPS steps without
            if c.key not in self._known:
                out.events.append(("conflict_detected", _describe(c, t)))
            self._known[c.key] = 0
        for key in [k for k in self._known if k not in {c.key for c in plain}]:
            self._known[key] += 1
            if self._known[key] >= CLEAR_STEPS:
                del self._known[key]
        if self.mode == "mvp":
            return self._mvp(t, own_p, own_v, others, pos, vel, out)
        if self.mode == "none" or not others:
            return out
        by_key = {o.key: o for o in others}
        # the minima grown by the margin and by each other's largest broadcast bound
        bh, bv = np.array([[b.max() for b in o.bounds(times)] for o in others]).T
        grown = detect(t, times, own_path, others, mn.h_m * (1 + RESO_MARGIN) + bh,
                       mn.v_m * (1 + RESO_MARGIN) + bv, q)  # fmt: skip
        conflicts = {c.key: c for c in grown}
        for key, c in conflicts.items():
            o = by_key[key]
            if key not in self.active:  # the geometry at the closest approach predicted
                t_cpa, t_end = self._closest(t, c, plan, o)
                at = np.array([t_cpa - self.ts, t_cpa, *np.linspace(c.t_in, t_end, 5)])
                p_own, p_other = plan(at), o.positions(at, t)
                dz = p_own[1:, 2] - p_other[1:, 2]
                geometry = (p_own[1] - p_other[1], (p_own[1] - p_own[0]) / self.ts,
                            (p_other[1] - p_other[0]) / self.ts, self.key, key, mn.h_m,
                            mn.v_m)  # fmt: skip
                # the order kept over the window, and the one the two are in now (off their
                # plans vertically, a vertical half-space in the plans' order would swap them)
                dz_now = own_p[2] - o.position[2]
                keeps = bool(np.all(dz * dz[0] > 0) and dz_now * dz[0] > 0)
                n, vert = half_space_normal(*geometry, keeps)
                if vert and self._score(n, o) < -SQUEEZE_DOT:  # a vertical squeeze: horizontal
                    n, vert = half_space_normal(*geometry, level_order=False)
                if not vert:
                    n = self._compatible(n, o)
                self.active[key] = Resolution(key, n, vert, t, (c.t_in, c.t_out), o)
                side = "vertical" if vert else "horizontal"
                out.events.append(("resolution_started", f"{key} {self.mode} {side} n = "
                                   f"({n[0]:.3f}, {n[1]:.3f}, {n[2]:.3f})"))  # fmt: skip
            r = self.active[key]  # the window only grows: a resolution ends past all of it
            r.clear, r.window = 0, (min(r.window[0], c.t_in), max(r.window[1], c.t_out))
        for o in others:  # resolve with those resolving against this one (cooperative)
            their = o.resolving
            if their is None or o.key in self.active or t > their.window[1]:
                continue
            n = -np.asarray(their.normal, dtype=float)
            self.active[o.key] = Resolution(o.key, n, bool(abs(n[2]) > 0.5), t, their.window, o,
                                            follower=True)  # fmt: skip
            out.events.append(("resolution_started", f"{o.key} {self.mode} joined: n = "
                               f"({n[0]:.3f}, {n[1]:.3f}, {n[2]:.3f})"))  # fmt: skip
        for key, r in self.active.items():  # keep to the other side of a leading resolution
            o = by_key.get(key)
            if o is not None and o.resolving is not None:  # the pair's window: both of theirs
                w = o.resolving.window
                r.window = (min(r.window[0], w[0]), max(r.window[1], w[1]))
            n = self._leader(r, o) if o is not None else None
            if n is not None:
                r.normal, r.vertical, r.follower = n, bool(abs(n[2]) > 0.5), True
                out.events.append(("resolution_adopted", f"{key} n = ({n[0]:.3f}, {n[1]:.3f}, "
                                   f"{n[2]:.3f}): the other side of its half-space"))  # fmt: skip
        self._escapes(t, own_p, own_v, by_key, by_state, out)
        for key in list(self.active):
            if key in conflicts:
                continue
            r = self.active[key]
            c = by_state.get(key)
            if c is not None:  # the plan is clear, the aircraft is not (it lags its plan)
                r.clear, r.window = 0, (min(r.window[0], c.t_in), max(r.window[1], c.t_out))
                continue
            # the plan and the state are clear of it (it may be the intruder's own
            # resolution): keep the half-space over the last window until that window is
            # past, then end
            r.clear += 1
            if (r.clear >= CLEAR_STEPS and t > r.window[1]) or key not in by_key:
                del self.active[key]
                out.events.append(("resolution_ended", f"{key} after {t - r.started_s:.0f} s"))
        out.active = sorted(self.active)
        live = [self._window(conflicts.get(k) or self._held(k, by_key[k], t), by_state.get(k),
                             t, own_p[2] - by_key[k].position[2]) for k in out.active]  # fmt: skip
        out.rows = self._rows(t, live, by_key, plan)
        out.resolving = [(k, (r := self.active[k]).started_s, r.window, r.normal, r.plane)
                         for k in out.active]  # fmt: skip
        return out

    def note_slack(self, slack: Array | None) -> None:
        """The slack [m] of each of the last step's rows as the program left it (None: no
        rows, or no solution): the steps in a row each intruder's rows were short by over
        ESCAPE_SHORT_M, what ``_escapes`` asks."""
        if slack is None or len(slack) != len(self._row_keys):
            self._short = {}
            return
        short = {k for k, s in zip(self._row_keys, slack, strict=True) if s > ESCAPE_SHORT_M}
        self._short = {k: self._short.get(k, 0) + 1 for k in short}

    def _mvp(
        self, t: float, own_p: Array, own_v: Array, others: list[OtherAircraft], pos: Array,
        vel: Array, out: AvoidanceStep,
    ) -> AvoidanceStep:  # fmt: skip
        """BlueSky's loop: MVP on its state-based conflicts; a resolved intruder stays active
        until ``still_active`` (resumenav) lets it go; while any is, the aircraft flies the
        last resolution velocity, as a straight reference from where it is."""
        by_key = {o.key: o for o in others}
        new_v, dv = own_v, np.zeros((0, 3))
        if others:
            new_v, dv = mvp_velocity(own_p, own_v, pos, vel, self.mvp_settings, *self.envelope)
        for o, d in zip(others, dv, strict=True):
            if np.any(d) and o.key not in self.active:
                self.active[o.key] = Resolution(o.key, np.zeros(3), False, t, (t, t))
                out.events.append(("resolution_started", f"{o.key} mvp"))
        for key in list(self.active):
            o = by_key.get(key)
            s = self.mvp_settings
            keep = o is not None and bool(
                still_active(own_p, own_v, o.position[None], o.velocity[None], s)[0]
            )
            if not keep:
                r = self.active.pop(key)
                out.events.append(("resolution_ended", f"{key} after {t - r.started_s:.0f} s"))
        if np.any(dv):
            self._mvp_v = new_v
        if not self.active:
            self._mvp_v = None
        out.active = sorted(self.active)
        if self._mvp_v is not None:
            v = self._mvp_v
            tt = self.ts * np.arange(1, self.m + 1)
            out.reference = (own_p[None] + tt[:, None] * v[None],
                             np.full(self.m, np.arctan2(v[1], v[0])))  # fmt: skip
        return out

    def _escapes(
        self, t: float, own_p: Array, own_v: Array, by_key: dict[str, OtherAircraft],
        by_state: dict[str, Conflict], out: AvoidanceStep,
    ) -> None:  # fmt: skip
        """Resolve from the current states each state-based conflict beginning within
        ESCAPE_S that no resolution keeps apart (none, one begun this step, or a horizontal
        one whose rows were short by over ESCAPE_SHORT_M at the last ESCAPE_SHORT_STEPS
        steps: the plans' half-spaces out of reach): vertically (``_escape``), a new
        resolution or the horizontal one turned vertical; an intruder's vertical half-space
        against this aircraft is taken on its other side (-n), so that the pair keeps one
        plane."""
        for key, c in by_state.items():
            if c.t_in - t > ESCAPE_S:
                continue
            o, r = by_key[key], self.active.get(key)
            if r is not None and r.vertical:
                continue  # vertical already (escaping, or its order kept: _window)
            their = o.resolving
            if their is not None and abs(their.normal[2]) > 0.5:  # its vertical escape
                n = -np.asarray(their.normal, dtype=float)
            elif r is None or r.started_s >= t or self._short.get(key, 0) >= ESCAPE_SHORT_STEPS:
                n = self._escape(own_p, o)
            else:
                continue  # its half-spaces are met: they keep the two apart
            fixed = (float(0.5 * (own_p[2] + o.position[2]) * n[2]), 0.0, t)  # level, midway
            detail = f"({n[0]:.3f}, {n[1]:.3f}, {n[2]:.3f})"
            if r is None:
                self.active[key] = Resolution(key, n, True, t, (c.t_in, c.t_out), o,
                                              fixed=fixed)  # fmt: skip
                out.events.append(("resolution_started", f"{key} {self.mode} vertical n = "
                                   f"{detail} escape, in {c.t_in - t:.0f} s"))  # fmt: skip
            else:
                r.normal, r.vertical, r.fixed, r.follower = n, True, fixed, False
                r.window = (min(r.window[0], c.t_in), max(r.window[1], c.t_out))
                out.events.append(("resolution_adopted", f"{key} n = {detail}: escape, "
                                   f"vertical, in {c.t_in - t:.0f} s"))  # fmt: skip

    def _escape(self, own_p: Array, o: OtherAircraft) -> Array:
        """The normal of an escape from the two ADS-B states: vertical in the order they are
        in now (under a minute ahead, the one separation in reach: a horizontal one asks
        kilometres; when a climb or descent makes the conflict, stopping it), the smaller key
        up when within ESCAPE_TIE_M of each other; the other order when within ESCAPE_SWAP_M
        and only that one squeezes neither aircraft between two intruders (_score: the
        pair's, the intruder finds the same). Antisymmetric as the other rules."""
        dz = float(own_p[2] - o.position[2])
        up = dz > 0 if abs(dz) >= ESCAPE_TIE_M else self.key < o.key
        n = np.array([0.0, 0.0, 1.0 if up else -1.0])
        if (self._score(n, o) < -SQUEEZE_DOT and abs(dz) < ESCAPE_SWAP_M
                and self._score(-n, o) >= -SQUEEZE_DOT):  # fmt: skip
            n = -n
        return n

    def _score(self, n: Array, o: OtherAircraft) -> float:
        """How well a new normal n against ``o`` agrees with the half-spaces already kept:
        the smallest cosine of n with this aircraft's, and of -n (o's side) with o's (its
        intent's); 1 when none are kept. Below -SQUEEZE_DOT one of the two would be squeezed
        between two intruders."""
        dots = [float(n @ r.normal) for r in self.active.values()]
        if o.kept is not None and len(o.kept):
            dots += (-(np.asarray(o.kept) @ n)).tolist()
        return min(dots, default=1.0)

    def _compatible(self, n: Array, o: OtherAircraft) -> Array:
        """The side of a new horizontal half-space that the ones already kept allow (this
        aircraft's, and o's from its intent): -n when n scores below -SQUEEZE_DOT and -n
        scores better. The intruder takes the other side either way (it adopts the normal of
        the resolution that began first)."""
        score = self._score(n, o)
        return -n if score < -SQUEEZE_DOT and self._score(-n, o) > score else n

    def _closest(
        self, t: float, c: Conflict, plan: Callable[[Array], Array], o: OtherAircraft
    ) -> tuple[float, float]:
        """The time of the closest approach of the plan and the other's expected path after
        the conflict begins, and the time the conflict ends, searched over one more
        look-ahead beyond the detection's when its window reaches the end of it (a crossing
        300 s ahead: the relative position at the look-ahead's end is not the geometry of
        the encounter)."""
        horizon_end = t + self.minima.lookahead_s
        if c.t_out < horizon_end - self.ts:
            return c.t_cpa, c.t_out
        tt = c.t_in + self.ts * np.arange(int(np.ceil(self.minima.lookahead_s / self.ts)) + 1)
        rel = plan(tt) - o.positions(tt, t)
        d = np.hypot(rel[:, 0], rel[:, 1])
        i = int(np.argmin(d))
        out = np.flatnonzero((d[i:] >= self.minima.h_m) | (np.abs(rel[i:, 2]) >= self.minima.v_m))
        return float(tt[i]), float(tt[i + out[0]] if len(out) else tt[-1])

    def _leader(self, r: Resolution, other: OtherAircraft) -> Array | None:
        """The normal to take against ``other`` when its intent shows a resolution against
        this aircraft that leads (began first, or at the same time with the smaller key) and
        is not already the other side of this one's: its -n. None to keep this one's."""
        if other.resolving is None:
            return None
        t0, n = other.resolving.t_s, other.resolving.normal
        leads = t0 < r.started_s - 1e-9 or (abs(t0 - r.started_s) <= 1e-9 and other.key < self.key)
        if not leads or np.allclose(r.normal, -np.asarray(n), atol=ADOPT_ATOL):
            return None
        if r.fixed is not None and r.vertical and abs(n[2]) <= 0.5:  # an escape stays vertical
            return None
        return -np.asarray(n, dtype=float)

    def _plane(
        self, t: float, r: Resolution, o: OtherAircraft, at_t: Array, plan: Callable[[Array], Array]
    ) -> Array:
        """The pair's plane n . p at the times at_t (the rows'), and r.plane set to it: the
        leader's broadcast one, on its other side (-c), when this aircraft follows it; else
        the line c0 + c1 (tau - t) fitted to n . the midpoint of the two unresolved paths
        (its plan, the intruder's expected path when the resolution began), which it
        broadcasts. One plane for both, whatever either path did since."""
        their = o.resolving
        if (r.follower and their is not None and their.plane is not None
                and np.allclose(r.normal, -their.normal, atol=ADOPT_ATOL)):  # fmt: skip
            c0, c1, t_ref = their.plane
            r.plane = (-(c0 + c1 * (t - t_ref)), -c1)
            return -(c0 + c1 * (at_t - t_ref))
        if r.fixed is not None:  # an escape: through the two states' midpoint when it began
            c0, c1, t0 = r.fixed
            r.plane = (c0 + c1 * (t - t0), c1)
            return c0 + c1 * (at_t - t0)
        o0 = r.other0 if r.other0 is not None else o
        raw = 0.5 * (plan(at_t) + o0.positions(at_t, r.started_s)) @ r.normal
        dt = at_t - t
        if np.ptp(dt) > 1e-6:
            c1, c0 = np.polyfit(dt, raw, 1)
        else:
            c1, c0 = 0.0, float(raw.mean())
        r.plane = (float(c0), float(c1))
        return c0 + c1 * dt

    def _window(self, c: Conflict, state: Conflict | None, t: float, dz: float) -> Conflict:
        """The times its rows hold: the conflict's window joined with the state-based one's
        (the aircraft off their plans may meet before their plans would), and for a vertical
        half-space whose order the two keep now (dz own altitude minus the intruder's), from
        now on (keeping a level costs little; the plans' window is late when either is off its
        plan vertically), as for a vertical escape in either order (under a minute ahead)."""
        lo, hi = c.t_in, c.t_out
        if state is not None:
            lo, hi = min(lo, state.t_in), max(hi, state.t_out)
        r = self.active[c.key]
        if r.vertical and (dz * r.normal[2] > 0 or r.fixed is not None):  # or an escape's
            lo = min(lo, t)
        return replace(c, t_in=lo, t_out=hi)

    def _held(self, key: str, other: OtherAircraft, t: float) -> Conflict:
        """The conflict of a resolution whose plan is clear now: its last window."""
        lo, hi = self.active[key].window
        return Conflict(key, lo, hi, max(lo, t), float("nan"), "held")

    def _rows(
        self,
        t: float,
        conflicts: list[Conflict],
        by_key: dict[str, OtherAircraft],
        plan: Callable[[Array], Array],
    ) -> SeparationRows:
        """The half-space rows of the conflicts being resolved (module docstring): the own
        side of the plane through the midpoint of the two unresolved paths (the own plan, the
        intruder's expected path when the resolution began), S/2 + its bound away."""
        mn, ts, m = self.minima, self.ts, self.m
        t_steps = t + ts * np.arange(1, m + 1)
        steps, taus, normals, offsets, penalty = [], [], [], [], []
        keys: list[str] = []
        self._row_keys = keys
        for c in conflicts:
            r, o = self.active[c.key], by_key[c.key]
            lo, hi = c.t_in - ts, c.t_out + ts
            inside = np.flatnonzero((t_steps >= lo) & (t_steps <= hi))
            beyond = []
            if hi > t_steps[-1]:
                start = max(lo, t_steps[-1] + ts)
                beyond = np.linspace(start, hi, CONTINUATION_ROWS) if hi > start else [hi]
            beyond = np.asarray(beyond, dtype=float)
            # the times asked, each at its step: the window's steps inside the horizon as
            # they are; the part beyond it from the straight continuation of an early step
            # (the maneuver must begin now: from the last step alone the program would put
            # it off to the end of every horizon, its inputs' cost being discounted there)
            # and of the last step
            at = [t_steps[inside]]
            st = [inside]
            for s0 in {min(CONTINUATION_STEP, m - 1), m - 1} if len(beyond) else ():
                at.append(beyond)
                st.append(np.full(len(beyond), s0))
            at_t, st_i = np.concatenate(at), np.concatenate(st).astype(np.intp)
            if not len(at_t):
                continue
            base = self._plane(t, r, o, at_t, plan)
            bh, bv = o.bounds(at_t)
            need = (0.5 * mn.v_m * (1 + RESO_MARGIN) + bv if r.vertical
                    else 0.5 * mn.h_m * (1 + RESO_MARGIN) + bh)  # fmt: skip
            tau = np.maximum(at_t - t_steps[st_i], 0.0)
            steps += st_i.tolist()
            keys += [c.key] * len(at_t)
            taus += tau.tolist()
            penalty += slack_penalty(at_t - t, m * ts, ts).tolist()
            normals += [r.normal] * len(at_t)
            offsets += (base + need - _bend(plan, t_steps[st_i], tau, ts) @ r.normal).tolist()
        if not steps:
            return SeparationRows.none()
        return SeparationRows(np.asarray(steps, np.intp), np.asarray(taus), np.asarray(normals),
                              np.asarray(offsets), np.asarray(penalty))  # fmt: skip


def slack_penalty(ahead_s: Array, horizon_s: float, ts: float) -> Array:
    """Each separation row's slack penalty, in agents.statespace_mpc.SEPARATION_PENALTY, for
    rows ``ahead_s`` [s] ahead of now: horizon_s / ahead (ahead at least one step ts, and the
    penalty at most 1 / PENALTY_FLOOR times lighter than at the horizon's end). A metre short
    of a row t seconds ahead takes ~1/t m/s of velocity to make up, so this prices the
    shortfalls alike in velocity; where the half-spaces cannot all be met (one aircraft
    among several intruders), the program gives up the far rows, re-asked at later steps,
    before the near ones. Exact still: the lightest, PENALTY_FLOOR x 1e4 per metre, is above
    any multiplier a feasible row has (29 per metre)."""
    return np.maximum(horizon_s / np.maximum(np.asarray(ahead_s, dtype=float), ts),
                      PENALTY_FLOOR)  # fmt: skip


def _bend(plan: Callable[[Array], Array], t_s: Array, tau: Array, ts: float) -> Array:
    """How far the plan bends off the straight continuation of step times t_s over tau
    (R,) [s], (R, 3): p_R(t_s + tau) - p_R(t_s) - tau v_R(t_s) (0 where tau is 0; the
    plan's velocity the central difference over ts). A row beyond the horizon asks the
    step's straight continuation plus this, so that the own deviation from the plan at
    that step is what continues, along the plan's turns and level changes."""
    out = np.zeros((len(tau), 3))
    far = np.flatnonzero(tau > 0)
    if len(far):
        t0 = t_s[far]
        p = plan(np.concatenate([t0 + tau[far], t0, t0 - ts, t0 + ts])).reshape(4, len(far), 3)
        v = (p[3] - p[2]) / (2 * ts)
        out[far] = p[0] - p[1] - tau[far, None] * v
    return out


def _describe(c: Conflict, t: float) -> str:
    return (f"{c.key} {c.method}: in {c.t_in - t:.0f} s, closest {c.d_cpa:.0f} m at "
            f"{c.t_cpa - t:.0f} s")  # fmt: skip
