"""Separation analysis of a whole run (pure computation): intent-based detection at every step
of a run, conflict events (runs of detections) and the LoS they warned of, alert quality, the
pairwise minimum separation.

The detection itself (losses of separation, state- and intent-based detection on sampled
trajectories) is agents.detection, the code each agent runs on its own picture; its public
names are re-exported here. Positions ENU [m], times [s], as there.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import KW_ONLY, dataclass, field

import numpy as np
from numpy.typing import NDArray

from agents.detection import (
    Array,
    Detection,
    LoSEvent,
    intent_based,
    intent_pairs,
    key_pairs,
    los_events,
    pairs_near,
    state_based,
    union_keys,
)

# --------------------------------------------------------------------------------------------
# intent-based detection over a run


def _near_keys(p: Array, h_m: float, v_m: float) -> NDArray[np.int64]:
    """Keys i * n + j (i < j) of the pairs of positions p (N, 3) within h horizontally
    (< h) and v vertically (< v)."""
    pr = pairs_near(p, h_m)
    if not len(pr):
        return np.zeros(0, np.int64)
    d = p[pr[:, 1]] - p[pr[:, 0]]
    ok = (np.hypot(d[:, 0], d[:, 1]) < h_m) & (np.abs(d[:, 2]) < v_m)
    return (pr[ok, 0].astype(np.int64) * len(p) + pr[ok, 1]).astype(np.int64)


NEAR_BLOCK = 5  # offsets per KD-tree in the near part of the intent-based search


def intent_based_run(
    near: Callable[[int], Array],
    ref: Array,
    n_steps: int,
    tau: Array,
    h_m: float,
    v_m: float,
) -> list[Detection]:
    """intent_based at every step k = 0..n_steps-1 of a run on a uniform time grid, without
    building every step's intents: each aircraft's intent at step k is ``near(k)`` (N, Ln, 3)
    for the offsets tau[:Ln] (its position, then the MPC horizon) and its reference beyond,
    ``ref[:, k + l]`` for l >= Ln (ref (N, G, 3) on the grid, G >= n_steps + len(tau) - 1).

    The reference part does not depend on k but through k + l, so the pairs in LoS there come
    from one KD-tree per grid time (as the state-based search: one per sample), each valid
    for the steps whose look-ahead reaches it; the near part's candidates from a KD-tree per
    block of NEAR_BLOCK offsets on each aircraft's swept box there (radius h + twice the
    largest half-diagonal). The result equals intent_based on the stacked intents (the tests
    compare them with a brute-force search)."""
    n, n_tau = ref.shape[0], len(tau)
    out: list[Detection] = []
    z = np.zeros(0)
    first_near = near(0) if n_steps else np.zeros((n, 1, 3))
    ln = first_near.shape[1]
    if ref.shape[1] < n_steps + n_tau - 1:
        raise ValueError(f"ref covers {ref.shape[1]} grid times, not {n_steps + n_tau - 1}")
    far_keys, far_at = _far_pairs(ref, n_steps, ln, n_tau, h_m, v_m)
    w = n_tau - ln  # the reference part's offsets
    block = max(1, min(INTENT_BLOCK, w))
    for k0 in range(0, n_steps, block):
        ks = range(k0, min(k0 + block, n_steps))
        curs, step_keys = [], []
        for k in ks:
            cur = first_near if k == 0 else near(k)
            keys = [far_keys[far_at[k] : far_at[k + 1]]]
            for b in range(0, ln, NEAR_BLOCK):  # the near offsets in blocks, a KD-tree each
                blk = cur[:, b : b + NEAR_BLOCK]
                lo, hi = blk[:, :, 0:2].min(axis=1), blk[:, :, 0:2].max(axis=1)
                half = 0.5 * np.hypot(*(hi - lo).T)
                cand = pairs_near(0.5 * (lo + hi), h_m + 2 * float(half.max(initial=0.0)))
                if len(cand):
                    d = blk[cand[:, 1]] - blk[cand[:, 0]]
                    los = (np.hypot(d[..., 0], d[..., 1]) < h_m) & (np.abs(d[..., 2]) < v_m)
                    hit = cand[los.any(axis=1)]
                    keys.append(hit[:, 0].astype(np.int64) * n + hit[:, 1])
            curs.append(cur)
            step_keys.append(union_keys(keys, n))
        every = union_keys(step_keys, n)
        far = _FarWindows(ref, key_pairs(every, n), k0 + ln, len(ks), w, h_m, v_m) if w else None
        for s, (cur, key) in enumerate(zip(curs, step_keys, strict=True)):
            pairs = key_pairs(key, n)
            if not len(pairs):
                out.append(Detection(pairs, z, z, z, t_out=z))
                continue
            i, j = pairs[:, 0], pairs[:, 1]
            dn = cur[j] - cur[i]
            if far is None:
                out.append(intent_pairs(pairs, dn, tau, h_m, v_m))
            else:
                u = np.searchsorted(every, key)
                out.append(_intent_split(pairs, dn, far, u, s, tau, h_m, v_m))
    return out


INTENT_BLOCK = 32  # steps whose reference parts share one (pairs, grid times) array


class _FarWindows:
    """The reference part of the intents of pairs over a block of nb steps: the horizontal
    distance and LoS of each pair at the grid times g0 .. g0 + nb + w - 2, once, and per step
    s < nb of the block its window g0 + s .. g0 + s + w - 1 (the offsets ln .. ln + w - 1):
    the first and last LoS and the first horizontal minimum, from running minima and maxima
    (each window is a suffix of [0, w - 1] and a prefix of [w, nb + w - 2]; nb <= w). The
    values equal those of the window's own arrays (the same differences, the first minimum)."""

    def __init__(
        self, ref: Array, pairs: NDArray[np.intp], g0: int, nb: int, w: int, h_m: float, v_m: float
    ) -> None:
        g = np.arange(g0, g0 + nb + w - 1)
        i, j = pairs[:, 0:1], pairs[:, 1:2]
        d = ref[j, g] - ref[i, g]  # (U, S, 3)
        dh = np.hypot(d[..., 0], d[..., 1])
        los = (dh < h_m) & (np.abs(d[..., 2]) < v_m)
        idx = np.arange(dh.shape[1])
        big = dh.shape[1]
        # the first LoS at or after each index, the last at or before it
        self.nxt = np.minimum.accumulate(np.where(los, idx, big)[:, ::-1], axis=1)[:, ::-1]
        self.prv = np.maximum.accumulate(np.where(los, idx, -1), axis=1)
        c = w - 1
        left = dh[:, : c + 1]
        sufmin = np.minimum.accumulate(left[:, ::-1], axis=1)[:, ::-1]
        first = np.where(left == sufmin, idx[: c + 1], big)
        self.sufmin = sufmin[:, :nb]
        self.sufarg = np.minimum.accumulate(first[:, ::-1], axis=1)[:, ::-1][:, :nb]
        right = dh[:, c + 1 : c + nb]
        premin = np.minimum.accumulate(right, axis=1)
        rec = np.ones(right.shape, dtype=bool)
        rec[:, 1:] = right[:, 1:] < premin[:, :-1]
        self.premin = premin
        self.prearg = np.maximum.accumulate(np.where(rec, idx[: right.shape[1]], -1), axis=1)
        self.prearg += c + 1
        self.w = w

    def window(self, u: NDArray[np.intp], s: int) -> tuple[Array, Array, Array, Array]:
        """For the pairs u at step s: the first LoS, the last LoS (offsets from the window's
        start; w if none, -1 if none) and the first horizontal minimum's offset and value."""
        w = self.w
        first = self.nxt[u, s] - s
        last = self.prv[u, s + w - 1] - s
        last = np.where(last >= 0, last, -1)
        vmin, amin = self.sufmin[u, s], self.sufarg[u, s]
        if s:
            pm, pa = self.premin[u, s - 1], self.prearg[u, s - 1]
            take = pm < vmin  # ties to the earlier offset
            vmin, amin = np.where(take, pm, vmin), np.where(take, pa, amin)
        return first, last, amin - s, vmin


def _intent_split(
    pairs: NDArray[np.intp],
    dn: Array,
    far: _FarWindows,
    u: NDArray[np.intp],
    s: int,
    tt: Array,
    h_m: float,
    v_m: float,
) -> Detection:
    """intent_pairs' result from the near part's relative intents dn (P, Ln, 3) and the
    reference part's windows (far, the pairs' rows u, the block's step s)."""
    ln, w = dn.shape[1], far.w
    dh = np.hypot(dn[..., 0], dn[..., 1])
    los = (dh < h_m) & (np.abs(dn[..., 2]) < v_m)
    n_hit = los.any(axis=1)
    n_first = np.argmax(los, axis=1)
    n_last = ln - 1 - np.argmax(los[:, ::-1], axis=1)
    n_arg = np.argmin(dh, axis=1)
    n_min = dh[np.arange(len(dh)), n_arg]
    f_first, f_last, f_arg, f_min = far.window(u, s)
    f_hit = f_first < w
    hit = n_hit | f_hit
    first = np.where(n_hit, n_first, ln + f_first)
    last = np.where(f_hit, ln + f_last, n_last)
    use_near = n_min <= f_min  # np.argmin over the whole intent: the first minimum
    kmin = np.where(use_near, n_arg, ln + f_arg)
    dmin = np.where(use_near, n_min, f_min)
    sel = np.flatnonzero(hit)
    return Detection(pairs[sel], tt[kmin[sel]], dmin[sel], tt[first[sel]], t_out=tt[last[sel]])


def _runs(key: NDArray[np.int64], seq: NDArray[np.int64]) -> tuple[Array, Array, Array]:
    """Runs of consecutive ``seq`` values of each key: the order sorting by (key, seq), and
    in that order each run's first and last position."""
    order = np.lexsort((seq, key))
    key, seq = key[order], seq[order]
    new = np.ones(len(key), dtype=bool)
    new[1:] = (key[1:] != key[:-1]) | (seq[1:] != seq[:-1] + 1)
    start = np.flatnonzero(new)
    return order, start, np.append(start[1:], len(key)) - 1


def _far_pairs(
    ref: Array, n_steps: int, ln: int, n_tau: int, h_m: float, v_m: float
) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """The pairs in LoS on the reference part of the intents, per step: keys (i * n + j) of
    step k at [at[k], at[k + 1]). A pair in LoS at grid time g is so at the offset g - k of
    the steps k = g - n_tau + 1 .. g - ln; consecutive grid times of a pair merge first."""
    keys, gs = [np.zeros(0, np.int64)], [np.zeros(0, np.int64)]
    if n_tau > ln:
        for g in range(ln, n_steps + n_tau - 1):
            kg = _near_keys(ref[:, g], h_m, v_m)
            keys.append(kg)
            gs.append(np.full(len(kg), g, dtype=np.int64))
    key, g = np.concatenate(keys), np.concatenate(gs)
    if not len(key):
        return key, np.zeros(n_steps + 1, dtype=np.int64)
    order, start, end = _runs(key, g)
    key, g = key[order], g[order]
    lo = np.maximum(g[start] - n_tau + 1, 0)
    hi = np.minimum(g[end] - ln, n_steps - 1)
    size = np.maximum(hi - lo + 1, 0)
    total = int(size.sum())
    first = np.cumsum(size) - size
    steps = np.repeat(lo, size) + (np.arange(total) - np.repeat(first, size))
    rows = np.repeat(key[start], size)
    by = np.argsort(steps, kind="stable")
    at = np.searchsorted(steps[by], np.arange(n_steps + 1))
    return rows[by], at.astype(np.int64)


# --------------------------------------------------------------------------------------------
# conflict events and alert quality


@dataclass
class ConflictEvent:
    i: int
    j: int
    method: str
    first_detected_s: float
    _: KW_ONLY
    last_detected_s: float
    los_start_s: float | None = None
    warning_s: float | None = None
    # the prediction at the first detection: time to and distance at the closest point of
    # approach, and the times of entry into and exit from the protected zone (from then)
    t_cpa_s: float = float("nan")
    d_cpa_m: float = float("nan")
    t_in_s: float = float("nan")
    t_out_s: float = float("nan")


def _detection_runs(t: Array, detections: list[Detection], method: str) -> list[ConflictEvent]:
    """The runs of consecutive samples in which a pair is detected, found on all detections at
    once (sorted by pair, then sample), with the prediction of each run's first sample."""
    sizes = np.array([len(d.pairs) for d in detections], dtype=np.int64)
    if not sizes.sum():
        return []
    pairs = np.concatenate([d.pairs.reshape(-1, 2) for d in detections]).astype(np.int64)
    step = np.repeat(np.arange(len(detections)), sizes)
    n = int(pairs.max()) + 1
    key = pairs[:, 0] * n + pairs[:, 1]
    order, start, end = _runs(key, step)
    key, step = key[order], step[order]
    cols = [np.concatenate([getattr(d, f) for d in detections])[order][start]
            for f in ("t_cpa", "d_cpa", "t_in", "t_out")]  # fmt: skip
    tt = np.asarray(t, dtype=float)
    rows = zip(
        (key[start] // n).tolist(),
        (key[start] % n).tolist(),
        tt[step[start]].tolist(),
        tt[step[end]].tolist(),
        *(c.tolist() for c in cols),
        strict=True,
    )
    return [
        ConflictEvent(
            i, j, method, t0, last_detected_s=t1, t_cpa_s=a, d_cpa_m=b, t_in_s=c, t_out_s=d
        )  # fmt: skip
        for i, j, t0, t1, a, b, c, d in rows
    ]


def conflict_events(
    t: Array, detections: list[Detection], los: list[LoSEvent], method: str, lookahead_s: float
) -> list[ConflictEvent]:
    """Runs of consecutive samples in which a pair is detected; each gets the LoS it warned of
    (the first LoS of the pair starting between its first detection and its last detection
    plus the look-ahead), or none."""
    out = _detection_runs(t, detections, method)
    by_pair: dict[tuple[int, int], list[LoSEvent]] = {}
    for e in los:
        by_pair.setdefault((e.i, e.j), []).append(e)
    for ev in out:
        for e in by_pair.get((ev.i, ev.j), []):
            if ev.first_detected_s - 1e-9 <= e.start_s <= ev.last_detected_s + lookahead_s:
                ev.los_start_s = e.start_s
                ev.warning_s = e.start_s - ev.first_detected_s
                break
            if e.start_s < ev.first_detected_s <= e.end_s:  # detected during the LoS itself
                ev.los_start_s, ev.warning_s = e.start_s, 0.0
                break
    return sorted(out, key=lambda e: (e.first_detected_s, e.i, e.j))


def alert_quality(conflicts: list[ConflictEvent], los: list[LoSEvent]) -> dict[str, float | int]:
    """Alerts, false alerts (no LoS followed), missed alerts (a LoS no alert announced) and the
    warning times of one method."""
    true = [c for c in conflicts if c.los_start_s is not None]
    warned = {(c.i, c.j, c.los_start_s) for c in true}
    missed = [e for e in los if (e.i, e.j, e.start_s) not in warned]
    w = np.array([c.warning_s for c in true], dtype=float)
    return {
        "alerts": len(conflicts),
        "true_alerts": len(true),
        "false_alerts": len(conflicts) - len(true),
        "missed_alerts": len(missed),
        "mean_warning_s": float(w.mean()) if len(w) else None,
        "min_warning_s": float(w.min()) if len(w) else None,
    }


# --------------------------------------------------------------------------------------------
# minimum separation


@dataclass
class MinSeparation:
    i: int
    j: int
    min_h_m: float
    v_m: float  # vertical distance at that instant
    _: KW_ONLY
    t_s: float


def min_separation(t: Array, pos: Array, range_m: float) -> list[MinSeparation]:
    """Per pair that ever comes within ``range_m`` horizontally: the smallest sampled horizontal
    distance, the vertical distance then and the time (a running minimum over the pairs'
    condensed index, vectorized per sample)."""
    n = pos.shape[1]
    size = n * (n - 1) // 2
    best = np.full(size, np.inf)
    vert = np.zeros(size)
    when = np.zeros(size)
    for k in range(len(t)):
        cand = pairs_near(pos[k], range_m)
        if not len(cand):
            continue
        i, j = cand[:, 0], cand[:, 1]
        key = i * n - i * (i + 1) // 2 + (j - i - 1)  # condensed index of (i < j)
        d = pos[k, j] - pos[k, i]
        dh = np.hypot(d[:, 0], d[:, 1])
        better = dh < best[key]
        kb = key[better]
        best[kb], vert[kb], when[kb] = dh[better], np.abs(d[better, 2]), t[k]
    seen = np.flatnonzero(np.isfinite(best))
    ii, jj = np.triu_indices(n, 1)
    out = [
        MinSeparation(int(ii[q]), int(jj[q]), float(best[q]), float(vert[q]), t_s=float(when[q]))
        for q in seen
    ]
    return sorted(out, key=lambda m: (m.min_h_m, m.i, m.j))


@dataclass
class Analysis:
    los: list[LoSEvent]
    conflicts: list[ConflictEvent] = field(default_factory=list)
    min_sep: list[MinSeparation] = field(default_factory=list)
    quality: dict[str, dict] = field(default_factory=dict)


__all__ = [
    "Analysis",
    "ConflictEvent",
    "Detection",
    "LoSEvent",
    "MinSeparation",
    "alert_quality",
    "conflict_events",
    "intent_based",
    "intent_based_run",
    "los_events",
    "min_separation",
    "state_based",
]
