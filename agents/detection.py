"""Conflict detection on sampled trajectories (pure computation, what each agent runs on its
own picture and what `fleet analyze` runs on a whole log): losses of separation, state-based
and intent-based conflict detection.

Positions are ENU [m] at the sample times t (T,), for N aircraft: (T, N, 3). Between samples
the motion is taken as linear (exact for straight, constant-velocity flight), so a loss of
separation (LoS: horizontal distance < h and vertical < v at the same instant) is found with
its start, end and closest approach to well below a sample period. Candidate pairs come from a
KD-tree (scipy.spatial.cKDTree) per sample, never a dense N x N check.

State-based detection follows BlueSky's StateBased CD: at each sample, each pair's current
positions and velocities are extrapolated linearly; the closest point of approach (CPA) gives
t_cpa and d_cpa, and the protected zone (a cylinder of radius h and half-height v) the times of
entry and exit; a conflict is a predicted LoS (t_in < t_out, t_in <= look-ahead, t_out > 0).
Intent-based detection does the same along each aircraft's intent: its recorded MPC horizon,
then its reference trajectory, sampled over the look-ahead.

An agent tests only its own pairs: state_based_own and intent_based_own take its state or
intent and its neighbours' (a few aircraft: every pair is tested, no candidate search) and
apply the same pair tests, state_pairs and intent_pairs, as the fleet-wide functions.
"""

from __future__ import annotations

from dataclasses import KW_ONLY, dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

Array = NDArray[np.float64]


# --------------------------------------------------------------------------------------------
# losses of separation


def _interval_below(a: Array, b: Array, r: float) -> tuple[Array, Array]:
    """Where |a + b s| < r for s in [0, 1], (P, d) vectors: the interval (lo, hi), NaN if
    empty (a quadratic in s)."""
    qa = np.einsum("pd,pd->p", b, b)
    qb = 2 * np.einsum("pd,pd->p", a, b)
    qc = np.einsum("pd,pd->p", a, a) - r * r
    lo = np.full(len(a), np.nan)
    hi = np.full(len(a), np.nan)
    still = qa < 1e-12
    inside = still & (qc < 0)
    lo[inside], hi[inside] = 0.0, 1.0
    mv = ~still
    disc = qb[mv] ** 2 - 4 * qa[mv] * qc[mv]
    ok = disc > 0
    s = np.sqrt(np.where(ok, disc, 0.0))
    l1 = (-qb[mv] - s) / (2 * qa[mv])
    h1 = (-qb[mv] + s) / (2 * qa[mv])
    l1, h1 = np.maximum(l1, 0.0), np.minimum(h1, 1.0)
    good = ok & (l1 < h1)
    idx = np.flatnonzero(mv)
    lo[idx[good]], hi[idx[good]] = l1[good], h1[good]
    return lo, hi


def segment_los(d0: Array, d1: Array, h: float, v: float) -> tuple[Array, Array]:
    """For relative positions d0 -> d1 (P, 3) over one sample period: the fraction interval
    of LoS (NaN if none)."""
    lo_h, hi_h = _interval_below(d0[:, 0:2], d1[:, 0:2] - d0[:, 0:2], h)
    lo_v, hi_v = _interval_below(d0[:, 2:3], d1[:, 2:3] - d0[:, 2:3], v)
    lo, hi = np.maximum(lo_h, lo_v), np.minimum(hi_h, hi_v)  # NaN (empty) propagates
    bad = ~(lo < hi)
    lo[bad], hi[bad] = np.nan, np.nan
    return lo, hi


def pairs_near(p: Array, r: float) -> NDArray[np.intp]:
    """Pairs (i < j) whose horizontal positions are within r: (P, 2)."""
    if len(p) < 2:
        return np.zeros((0, 2), dtype=np.intp)
    return cKDTree(p[:, 0:2]).query_pairs(r, output_type="ndarray").astype(np.intp)


def key_pairs(keys: NDArray[np.int64], n: int) -> NDArray[np.intp]:
    """Pair keys i * n + j as (P, 2) pairs."""
    return np.column_stack([keys // n, keys % n]).astype(np.intp).reshape(-1, 2)


def union_keys(keys: list[NDArray[np.int64]], n: int) -> NDArray[np.int64]:
    """The sorted union of pair keys (< n * n): by marking an n x n table while it is small
    (np.unique's hashing took most of the time of a dense fleet's search)."""
    if n * n > 1 << 25:
        return np.unique(np.concatenate(keys))
    mark = np.zeros(n * n, dtype=bool)
    for k in keys:
        mark[k] = True
    return np.flatnonzero(mark).astype(np.int64)


SWEEP_PARTS = 10  # the look-ahead's parts in the state-based candidate search


def _pairs_swept(p: Array, vel: Array, h_m: float, lookahead_s: float) -> NDArray[np.intp]:
    """Pairs (i < j, sorted) whose linear extrapolations may come within h horizontally at
    some time in [0, look-ahead]: the look-ahead in SWEEP_PARTS parts, in each the pairs whose
    mid-part positions are within h + v_max x part (each aircraft is within |v| part / 2 of
    its mid-part position throughout the part). A radius of h + 2 v_max look-ahead around
    the current positions (~160 km for 300 s) made nearly every pair of a dense fleet a
    candidate."""
    n = len(p)
    if n < 2:
        return np.zeros((0, 2), dtype=np.intp)
    vmax = float(np.max(np.linalg.norm(vel[:, 0:2], axis=1), initial=0.0))
    part = lookahead_s / SWEEP_PARTS
    keys = []
    for b in range(SWEEP_PARTS):
        pr = pairs_near(p + (b + 0.5) * part * vel, h_m + vmax * part)
        keys.append(pr[:, 0].astype(np.int64) * n + pr[:, 1])
    return key_pairs(union_keys(keys, n), n)


@dataclass
class LoSEvent:
    i: int
    j: int
    start_s: float
    end_s: float
    _: KW_ONLY
    min_h_m: float
    min_v_m: float
    t_min_s: float


def los_events(t: Array, pos: Array, h_m: float, v_m: float) -> list[LoSEvent]:
    """Every LoS of every pair, with its start, end, minimum horizontal and vertical distance
    and the time of the horizontal minimum. A pair whose LoS spans consecutive sample periods
    gives one event."""
    n_t = len(t)
    open_ev: dict[tuple[int, int], LoSEvent] = {}
    done: list[LoSEvent] = []
    for k in range(n_t - 1):
        dt = t[k + 1] - t[k]
        reach = np.max(np.linalg.norm(pos[k + 1, :, 0:2] - pos[k, :, 0:2], axis=1), initial=0.0)
        cand = pairs_near(pos[k], h_m + 2 * reach)
        if len(cand):
            d0 = pos[k, cand[:, 1]] - pos[k, cand[:, 0]]
            d1 = pos[k + 1, cand[:, 1]] - pos[k + 1, cand[:, 0]]
            lo, hi = segment_los(d0, d1, h_m, v_m)
            hit = np.flatnonzero(np.isfinite(lo))
        else:
            hit = np.zeros(0, dtype=np.intp)
        seen = set()
        if len(hit):  # the hits' closest approaches, all at once
            la, ha = lo[hit], hi[hit]
            a, b = d0[hit], d1[hit] - d0[hit]
            # the horizontal closest approach within the LoS part of the segment
            bb = b[:, 0] ** 2 + b[:, 1] ** 2
            safe = np.where(bb > 0, bb, 1.0)
            sa = np.where(bb > 0, -(a[:, 0] * b[:, 0] + a[:, 1] * b[:, 1]) / safe, la)
            sa = np.clip(sa, la, ha)
            dha = np.hypot(a[:, 0] + b[:, 0] * sa, a[:, 1] + b[:, 1] * sa)
            zl, zh = a[:, 2] + b[:, 2] * la, a[:, 2] + b[:, 2] * ha
            dva = np.where(np.sign(zl) == np.sign(zh), np.minimum(np.abs(zl), np.abs(zh)), 0.0)
            rows = zip(
                cand[hit, 0].tolist(),
                cand[hit, 1].tolist(),
                (t[k] + la * dt).tolist(),
                (t[k] + ha * dt).tolist(),
                dha.tolist(),
                dva.tolist(),
                (t[k] + sa * dt).tolist(),
                strict=True,
            )
        else:
            rows = zip()
        for i, j, t_lo, t_hi, dh, dv, t_min in rows:
            seen.add((i, j))
            ev = open_ev.get((i, j))
            if ev is None or ev.end_s < t_lo - 1e-9:
                if ev is not None:
                    done.append(ev)
                ev = LoSEvent(i, j, t_lo, t_hi, min_h_m=dh, min_v_m=dv, t_min_s=t_min)
                open_ev[(i, j)] = ev
            else:
                ev.end_s = t_hi
                if dh < ev.min_h_m:
                    ev.min_h_m, ev.t_min_s = dh, t_min
                ev.min_v_m = min(ev.min_v_m, dv)
        for key in [kk for kk, ev in open_ev.items() if kk not in seen]:
            done.append(open_ev.pop(key))  # the LoS ended within or at the end of the segment
    done += open_ev.values()
    return sorted(done, key=lambda e: (e.start_s, e.i, e.j))


# --------------------------------------------------------------------------------------------
# conflict detection


@dataclass
class Detection:
    """Predicted LoS of the pairs at one sample: arrays over the detected pairs."""

    pairs: NDArray[np.intp]  # (P, 2)
    t_cpa: Array
    d_cpa: Array  # horizontal distance at CPA [m]
    t_in: Array
    _: KW_ONLY
    t_out: Array


def state_based(p: Array, vel: Array, h_m: float, v_m: float, lookahead_s: float) -> Detection:
    """BlueSky-style state-based detection at one instant: p, vel (N, 3) ground positions and
    velocities."""
    cand = _pairs_swept(p, vel, h_m, lookahead_s)
    if len(cand) == 0:
        z = np.zeros(0)
        return Detection(cand, z, z, z, t_out=z)
    i, j = cand[:, 0], cand[:, 1]
    return state_pairs(cand, p[j] - p[i], vel[j] - vel[i], h_m, v_m, lookahead_s)


def state_pairs(
    pairs: NDArray[np.intp], dp: Array, dv: Array, h_m: float, v_m: float, lookahead_s: float
) -> Detection:
    """state_based's test of the given pairs from their relative positions dp and velocities
    dv (P, 3) (the second aircraft's minus the first's; the result is the same either way):
    the CPA, then the entry into and exit from the protected zone, horizontal and vertical."""
    vv = dv[:, 0] ** 2 + dv[:, 1] ** 2
    pv = dp[:, 0] * dv[:, 0] + dp[:, 1] * dv[:, 1]
    pp = dp[:, 0] ** 2 + dp[:, 1] ** 2
    safe = np.where(vv > 1e-12, vv, 1.0)
    t_cpa = np.where(vv > 1e-12, -pv / safe, 0.0)
    d2 = np.maximum(pp - np.where(vv > 1e-12, pv * pv / safe, 0.0), 0.0)
    d_cpa = np.sqrt(d2)
    half = np.sqrt(np.maximum(h_m * h_m - d2, 0.0)) / np.sqrt(safe)
    inside_h = d2 < h_m * h_m
    t_in_h = np.where(vv > 1e-12, t_cpa - half, np.where(inside_h, -np.inf, np.inf))
    t_out_h = np.where(vv > 1e-12, t_cpa + half, np.where(inside_h, np.inf, -np.inf))
    t_in_h = np.where(inside_h, t_in_h, np.inf)
    t_out_h = np.where(inside_h, t_out_h, -np.inf)
    dz, dvz = dp[:, 2], dv[:, 2]
    moving = np.abs(dvz) > 1e-9
    dvz_safe = np.where(moving, dvz, 1.0)
    a = (-v_m - dz) / dvz_safe
    b = (v_m - dz) / dvz_safe
    in_v = np.abs(dz) < v_m
    t_in_v = np.where(moving, np.minimum(a, b), np.where(in_v, -np.inf, np.inf))
    t_out_v = np.where(moving, np.maximum(a, b), np.where(in_v, np.inf, -np.inf))
    t_in = np.maximum(t_in_h, t_in_v)
    t_out = np.minimum(t_out_h, t_out_v)
    hit = (t_in < t_out) & (t_in <= lookahead_s) & (t_out > 0)
    return Detection(pairs[hit], t_cpa[hit], d_cpa[hit], t_in[hit], t_out=t_out[hit])


def intent_based(
    intent: Array, tau: Array, h_m: float, v_m: float, lookahead_s: float
) -> Detection:
    """Detection along intents (N, L, 3): each aircraft's predicted positions at the offsets
    tau (L,) [s] (tau[0] = 0, the current position). A pair conflicts if at some offset within
    the look-ahead it is within h horizontally and v vertically; t_in/t_out are the first and
    last such offsets, t_cpa/d_cpa the horizontal closest approach among them."""
    use = tau <= lookahead_s + 1e-9
    traj = intent[:, use]
    tt = tau[use]
    # candidates: the pairs within h of each other at some common offset (what a conflict
    # needs), one KD-tree per offset. A radius h + 2 x reach around the current positions
    # (~160 km for 300 s) made nearly every pair of a dense fleet a candidate: 2 s per sample
    # at 1000 aircraft, the (pairs, offsets) arrays being the cost.
    n = len(traj)
    keys = [np.zeros(0, np.intp)]
    for k in range(len(tt)):
        pr = pairs_near(traj[:, k], h_m)
        keys.append(pr[:, 0] * n + pr[:, 1])
    cand = key_pairs(np.unique(np.concatenate(keys)), n)  # a pair once, in (i, j) order
    if len(cand) == 0:
        z = np.zeros(0)
        return Detection(cand, z, z, z, t_out=z)
    return intent_pairs(cand, traj[cand[:, 1]] - traj[cand[:, 0]], tt, h_m, v_m)


def intent_pairs(pairs: NDArray[np.intp], d: Array, tt: Array, h_m: float, v_m: float) -> Detection:
    """intent_based's test of the given pairs from their relative intents d (P, L, 3) at the
    offsets tt (L,): LoS at some offset; t_in/t_out the first and last such offsets, t_cpa and
    d_cpa the first horizontal minimum."""
    dh = np.hypot(d[..., 0], d[..., 1])
    los = (dh < h_m) & (np.abs(d[..., 2]) < v_m)
    hit = los.any(axis=1)
    first = np.argmax(los, axis=1)
    last = len(tt) - 1 - np.argmax(los[:, ::-1], axis=1)
    kmin = np.argmin(dh, axis=1)
    sel = np.flatnonzero(hit)
    return Detection(
        pairs[sel], tt[kmin[sel]], dh[sel, kmin[sel]], tt[first[sel]], t_out=tt[last[sel]]
    )


# --------------------------------------------------------------------------------------------
# an agent's own pairs


def _own_pairs(m: int) -> NDArray[np.intp]:
    """The pairs (0, 1 + j) of the own aircraft with its m neighbours, as indices into the
    picture [own, *others]."""
    return np.column_stack([np.zeros(m, np.intp), np.arange(1, m + 1, dtype=np.intp)])


def state_based_own(
    own_p: Array,
    own_v: Array,
    others_p: Array,
    others_v: Array,
    h_m: float,
    v_m: float,
    lookahead_s: float,
) -> Detection:
    """state_based for one aircraft's pairs only: its ground position and velocity own_p,
    own_v (3,) against its neighbours' others_p, others_v (M, 3). The pairs are (0, 1 + j)
    (neighbour j is 1 + j in the picture [own, *others]); t_cpa, d_cpa, t_in and t_out are
    those state_based gives these pairs. Every neighbour is tested (no candidate search)."""
    own_p, own_v = np.asarray(own_p, dtype=float), np.asarray(own_v, dtype=float)
    others_p = np.asarray(others_p, dtype=float).reshape(-1, 3)
    others_v = np.asarray(others_v, dtype=float).reshape(-1, 3)
    pairs = _own_pairs(len(others_p))
    return state_pairs(pairs, others_p - own_p, others_v - own_v, h_m, v_m, lookahead_s)


def intent_based_own(
    own_intent: Array,
    others_intents: Array,
    tau: Array,
    h_m: float,
    v_m: float,
    lookahead_s: float,
) -> Detection:
    """intent_based for one aircraft's pairs only: its intent own_intent (L, 3) against its
    neighbours' others_intents (M, L, 3), at the offsets tau (L,) [s]. The pairs are
    (0, 1 + j), as state_based_own's; every neighbour is tested."""
    tau = np.asarray(tau, dtype=float)
    own = np.asarray(own_intent, dtype=float)
    others = np.asarray(others_intents, dtype=float).reshape(-1, *own.shape)
    use = tau <= lookahead_s + 1e-9
    d = others[:, use] - own[None, use]
    return intent_pairs(_own_pairs(len(others)), d, tau[use], h_m, v_m)


__all__ = [
    "Detection",
    "LoSEvent",
    "intent_based",
    "intent_based_own",
    "intent_pairs",
    "key_pairs",
    "los_events",
    "pairs_near",
    "segment_los",
    "state_based",
    "state_based_own",
    "state_pairs",
    "union_keys",
]
