"""Modified Voltage Potential (MVP) conflict resolution as BlueSky implements it (pure computation).

Source followed, TUDelft-CNS-ATM/bluesky (GitHub):

- ``bluesky/traffic/asas/mvp.py`` at commit 142c1381d4e8eb2ac56e6c675c02399cb0e0250b
  (``MVP.resolve``, ``MVP.MVP``, ``MVP.applyprio``, ``RMETHH`` / ``RMETHV``); its MVP core is
  the same line for line at commit 01739941070b847f877a7ef440faa7cd3962cdfb;
- ``bluesky/traffic/asas/statebased.py`` at e646718e063e580f66450c08588ffae631db00a8
  (``StateBased.detect``: the t_cpa, d_cpa and tLOS MVP is fed with);
- ``bluesky/traffic/asas/resolution.py`` at e646718e063e580f66450c08588ffae631db00a8
  (``resofach`` / ``resofacv``, ``resumenav``);
- ``bluesky/resources/default.cfg`` at 27d2842582a65db78f447e4b90241319b177d480
  (asas_pzr = 5 NM, asas_pzh = 1000 ft, asas_dtlookahead = 300 s, asas_marh = asas_marv = 1.05;
  the code's own fallback in resolution.py is 1.01).

BlueSky works in SI internally too (m, m/s, s; NM, ft and kt only at its command line) but
places aircraft by lat/lon and gets the relative position from a bearing and a distance
(``kwikqdrdist``); here the positions are ENU [m] (x east, y north, z up) and the relative
position is p_intruder - p_own, which is the same vector in the local tangent plane. BlueSky's
track is atan2(v_east, v_north), as here.

The algorithm, per ordered conflict pair (own, intruder), with drel = p_int - p_own,
vrel = v_int - v_own, R = h resofach, H = v resofacv (the resolution zone, larger than the
detection zone h, v by the margins):

- horizontal: d_cpa = drel + vrel t_cpa (the intruder's place at the horizontal CPA, relative to
  the own aircraft) and |d_cpa|_h its horizontal length; the intrusion is iH = R - |d_cpa|_h.
  Head-on (|d_cpa|_h <= 10 m) the CPA direction is replaced by drel turned by -90 degrees,
  (drel_y, -drel_x) 10 m / |drel|_h, so that the own aircraft turns to its left (every aircraft
  of a head-on pair turns left, whichever it is; the rules of the air would turn both right).
  If the intruder is outside the resolution zone (R < |drel|_h) the push is enlarged by
  1/erratum, erratum = cos(asin(R/|drel|) - asin(|d_cpa|/|drel|)), which makes the new
  relative track exactly tangent to the circle R (instead of moving the old CPA point by iH,
  which falls short); inside, the push is iH.
  dv_mvp_h = push d_cpa_h / (|t_cpa| |d_cpa|_h). Head-on the push is computed as if d_cpa were
  10 m, so the own aircraft's change alone reaches R less about 10 m.
- vertical: tsolV = |drel_z / vrel_z| (the time to co-altitude, not to the zone's edge) and
  iV = H; level pairs (vrel_z == 0) use tsolV = tLOS (the time the conflict starts) and
  iV = H - |drel_z|; if tsolV > look-ahead, tsolV = tLOS and iV = H.
  dv_mvp_z = -sign(vrel_z) iV / tsolV (the faster climber/descender slows down), iV / tsolV for
  vrel_z == 0. Flown straight, the new relative motion has |dz| = H exactly at the old tsolV,
  but keeps closing after it if it was closing: BlueSky stops that with the altitude target
  ``asas_altitude`` (alt + vz tsolV), which is part of the resolution.
- each aircraft subtracts dv_mvp for each of its conflicts (BlueSky reports every pair twice,
  (a, b) and (b, a), and each aircraft resolves its own record): the full horizontal part and
  half the vertical part ("since cooperative, the vertical resolution component can be
  halved"). The intruder's record gives the opposite vector, so the pair's two changes are
  equal and opposite: the relative velocity changes by 2 dv_mvp_h horizontally (each aircraft
  alone would reach R; together they clear it with room) and by dv_mvp_z vertically (together
  |dz| = H at the old tsolV). A level pair is the exception: see the quirks below.
  Priority rules (``PRIORULES`` FF1/FF2/FF3/LAY1/LAY2) decide, from who is cruising
  (|vz| < 0.1 m/s), which of the two resolves and whether the vertical part is halved or
  dropped. With several intruders the shares simply add up: that is no pairwise guarantee
  in one shot (an urgent conflict's share, ~1/t_cpa, can push the aircraft into another);
  BlueSky relies on detecting and resolving again every asas_dt (1 s).
- the summed dv gives v_new = v + dv, limited to the resolution directions (``RMETHH`` /
  ``RMETHV``): "horizontal" (BlueSky's default: new track and new ground speed, vz kept),
  "speed" (own track, the speed |v_new|_h: its length, not its projection on the track),
  "heading" (new track, own ground speed), "vertical" (own track and speed, new vz), "both"
  (new track, speed and vz). Then the ground speed is clipped to [v_min, v_max] and vz to
  [vs_min, vs_max], the aircraft's envelope (BlueSky: perf.vmin/vmax, vsmin/vsmax), applied to
  every aircraft whether in conflict or not.

Deviations from BlueSky (all deliberate):

1. One protected zone and one look-ahead for all aircraft (``MVPSettings``); BlueSky takes the
   larger of the pair's per-aircraft zones and the ownship's look-ahead.
2. Guards against BlueSky's unguarded divisions: |t_cpa| and |tsolV| are floored at 1e-3 s and
   |drel|_h at 1e-3 m (BlueSky returns inf or NaN there: co-located aircraft, a pair exactly at
   its CPA, a climber exactly at the other's level). Away from those points nothing changes.
3. ``cooperative=False`` (no BlueSky switch): the own aircraft takes the full vertical part as
   well (the horizontal part is already the full one); it applies without priority rules.
4. No NORESO / RESOOFF aircraft lists (nobody avoids / does not avoid): a caller drops those
   pairs or zeroes those rows.
5. BlueSky hands the clipped ground speed to its autopilot as the TAS command (no wind
   correction); here the result is the ground-velocity vector, and v_min/v_max are whatever
   bounds the caller gives for the ground speed.
6. The "keep resolving until past CPA" logic (``resumenav``) and the altitude target are
   functions the caller calls (``still_active``, ``asas_altitude``); BlueSky does them inside
   its step. The conflict detection (``detect``) is BlueSky's StateBased; ``mvp_fleet`` can
   instead take the pairs, t_cpa and t_in of the project's own state-based detection.

Quirks of BlueSky kept as they are (documented so nobody "fixes" them by accident):
a level pair (vrel_z == 0 exactly) gets the same vertical change on both aircraft, so no
relative vertical resolution; vrel_z of any non-zero size, however small, decides the
direction of the vertical resolution; a pair whose CPA lies between h and R is not a conflict
(detection uses h) and is not resolved.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from agents.units import M_PER_FT, M_PER_NM

Array = NDArray[np.float64]

MODES = ("horizontal", "speed", "heading", "vertical", "both")
PRIORITIES = (None, "FF1", "FF2", "FF3", "LAY1", "LAY2")
HEAD_ON_M = 10.0  # BlueSky's floor on |d_cpa|_h, below which a pair counts as head-on [m]
CRUISE_VS = 0.1  # |vz| below which the priority rules call an aircraft cruising [m/s]
NO_SOLVE_S = 1e9  # BlueSky's timesolveV of an aircraft without conflicts [s]
T_FLOOR_S = 1e-3  # deviation 2: floor on |t_cpa| and |tsolV| [s]
D_FLOOR_M = 1e-3  # deviation 2: floor on |drel|_h [m]


@dataclass(frozen=True)
class MVPSettings:
    """Zone, look-ahead, margins and switches. h_m is the protected zone's radius, v_m its
    half-height (|dz| < v_m is vertical intrusion), both BlueSky's defaults (5 NM, 1000 ft).
    mode defaults to BlueSky's own default, "horizontal" (swresohoriz on, SPD + HDG)."""

    h_m: float = 5.0 * M_PER_NM
    v_m: float = 1000.0 * M_PER_FT
    lookahead_s: float = 300.0
    resofach: float = 1.05
    resofacv: float = 1.05
    mode: str = "horizontal"  # "horizontal" | "speed" | "heading" | "vertical" | "both"
    cooperative: bool = True
    priority: str | None = None  # None | "FF1" | "FF2" | "FF3" | "LAY1" | "LAY2"

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ValueError(f"mode {self.mode!r} is not one of {MODES}")
        if self.priority not in PRIORITIES:
            raise ValueError(f"priority {self.priority!r} is not one of {PRIORITIES}")
        if min(self.h_m, self.v_m, self.lookahead_s, self.resofach, self.resofacv) <= 0:
            raise ValueError("h_m, v_m, lookahead_s, resofach and resofacv must be > 0")


@dataclass(frozen=True)
class Conflicts:
    """BlueSky's state-based detection of P ordered pairs, arrays (P,)."""

    in_conflict: NDArray[np.bool_]
    t_cpa: Array  # time to the horizontal CPA [s]
    d_cpa: Array  # horizontal distance at the CPA [m]
    t_los: Array  # time the predicted loss of separation starts (BlueSky's tLOS, tinconf) [s]


@dataclass(frozen=True)
class FleetResolution:
    """MVP for a fleet of N aircraft: per aircraft (N, ...) and per ordered pair (P, ...)."""

    new_v: Array  # (N, 3) resolution velocity, limited and clipped
    dv: Array  # (N, 3) summed velocity change, before the mode limitation and the clipping
    t_solve_v: Array  # (N,) smallest tsolV of each aircraft's conflicts, 1e9 without [s]
    in_conflict: NDArray[np.bool_]  # (N,)
    pairs: NDArray[np.intp]  # (P, 2) ordered (own, intruder): each conflict appears twice
    dv_pairs: Array  # (P, 3) the own aircraft's share of each ordered pair


def _pairs3(a: ArrayLike) -> Array:
    return np.atleast_2d(np.asarray(a, dtype=float)).reshape(-1, 3)


def _detect(drel: Array, vrel: Array, s: MVPSettings) -> Conflicts:
    """StateBased.detect on (P, 3) relative positions and velocities (intruder - own)."""
    dist2 = drel[:, 0] ** 2 + drel[:, 1] ** 2
    dv2 = vrel[:, 0] ** 2 + vrel[:, 1] ** 2
    dv2 = np.where(np.abs(dv2) < 1e-6, 1e-6, dv2)
    t_cpa = -(vrel[:, 0] * drel[:, 0] + vrel[:, 1] * drel[:, 1]) / dv2
    dcpa2 = np.abs(dist2 - t_cpa * t_cpa * dv2)
    r2 = s.h_m * s.h_m
    hor = dcpa2 < r2
    dt_in = np.sqrt(np.maximum(0.0, r2 - dcpa2)) / np.sqrt(dv2)
    t_in_h = np.where(hor, t_cpa - dt_in, 1e8)
    t_out_h = np.where(hor, t_cpa + dt_in, -1e8)
    dvs = np.where(np.abs(vrel[:, 2]) < 1e-6, 1e-6, vrel[:, 2])
    hi = (drel[:, 2] + s.v_m) / -dvs
    lo = (drel[:, 2] - s.v_m) / -dvs
    t_in = np.maximum(np.minimum(hi, lo), t_in_h)
    t_out = np.minimum(np.maximum(hi, lo), t_out_h)
    conf = hor & (t_in <= t_out) & (t_out > 0.0) & (t_in < s.lookahead_s)
    return Conflicts(conf, t_cpa, np.sqrt(dcpa2), t_in)


def detect(
    own_p: ArrayLike, own_v: ArrayLike, intr_p: ArrayLike, intr_v: ArrayLike, settings: MVPSettings
) -> Conflicts:
    """BlueSky's state-based conflict detection of the own aircraft (3,) against n intruders
    (n, 3): straight-line extrapolation, the cylinder h_m x +-v_m, look-ahead lookahead_s."""
    drel = _pairs3(intr_p) - np.asarray(own_p, dtype=float)
    vrel = _pairs3(intr_v) - np.asarray(own_v, dtype=float)
    return _detect(drel, vrel, settings)


def _floor(t: Array, eps: float) -> Array:
    """|t| floored at eps, sign kept (+ for 0)."""
    return np.where(np.abs(t) < eps, np.where(t < 0, -eps, eps), t)


def mvp_dv(
    drel: ArrayLike, vrel: ArrayLike, t_cpa: ArrayLike, t_los: ArrayLike, settings: MVPSettings
) -> tuple[Array, Array]:
    """BlueSky's ``MVP.MVP`` for P pairs: the relative-velocity change dv_mvp (P, 3) that moves
    the intruder's CPA out of the resolution zone, and tsolV (P,) [s]. drel, vrel (P, 3) are
    intruder minus own; t_cpa, t_los from the detection. The own aircraft subtracts dv_mvp."""
    s = settings
    drel, vrel = _pairs3(drel), _pairs3(vrel)
    t_cpa = np.asarray(t_cpa, dtype=float).reshape(-1)
    t_los = np.asarray(t_los, dtype=float).reshape(-1)
    r_m = s.h_m * s.resofach
    h_m = s.v_m * s.resofacv

    # horizontal
    dist = np.maximum(np.hypot(drel[:, 0], drel[:, 1]), D_FLOOR_M)
    dcpa = drel[:, :2] + vrel[:, :2] * t_cpa[:, None]
    dabs = np.hypot(dcpa[:, 0], dcpa[:, 1])
    i_h = r_m - dabs
    head_on = dabs <= HEAD_ON_M
    dabs = np.where(head_on, HEAD_ON_M, dabs)
    turned = np.column_stack([drel[:, 1], -drel[:, 0]]) / dist[:, None] * HEAD_ON_M
    dcpa = np.where(head_on[:, None], turned, dcpa)
    outside = (r_m < dist) & (dabs < dist)
    a = np.arcsin(np.minimum(r_m / dist, 1.0))
    b = np.arcsin(np.minimum(dabs / dist, 1.0))
    erratum = np.where(outside, np.cos(a - b), 1.0)
    push = np.where(outside, r_m / erratum - dabs, i_h)
    t_abs = np.maximum(np.abs(t_cpa), T_FLOOR_S)
    dv_h = push[:, None] * dcpa / (t_abs * dabs)[:, None]

    # vertical
    dz, vz = drel[:, 2], vrel[:, 2]
    moving = np.abs(vz) > 0.0
    i_v = np.where(moving, h_m, h_m - np.abs(dz))
    t_sol = np.where(moving, np.abs(dz / np.where(moving, vz, 1.0)), t_los)
    late = t_sol > s.lookahead_s
    t_sol = np.where(late, t_los, t_sol)
    i_v = np.where(late, h_m, i_v)
    t_div = _floor(t_sol, T_FLOOR_S)
    dv_z = np.where(moving, -np.sign(vz) * i_v / t_div, i_v / t_div)
    return np.column_stack([dv_h, dv_z]), t_sol


def own_share(
    dv_mvp: ArrayLike, own_vz: ArrayLike, intr_vz: ArrayLike, settings: MVPSettings
) -> Array:
    """The own aircraft's velocity change (P, 3) from each pair's dv_mvp (P, 3): -dv_mvp with
    the vertical part halved (cooperative), whole (not cooperative), or as the priority rule
    says (``MVP.applyprio``, only its ownship row, as ``MVP.resolve`` uses it)."""
    dv = -_pairs3(dv_mvp)
    vs1 = np.abs(np.asarray(own_vz, dtype=float).reshape(-1))
    vs2 = np.abs(np.asarray(intr_vz, dtype=float).reshape(-1))
    own_cruise_intr_climb = (vs1 < CRUISE_VS) & (vs2 > CRUISE_VS)
    intr_cruise_own_climb = (vs2 < CRUISE_VS) & (vs1 > CRUISE_VS)
    take = np.ones(len(dv), dtype=bool)
    vfac = np.full(len(dv), 0.5)
    match settings.priority:
        case None:
            vfac[:] = 0.5 if settings.cooperative else 1.0
        case "FF1":
            pass
        case "FF2":
            take = ~own_cruise_intr_climb
        case "FF3":
            vfac = np.where(own_cruise_intr_climb, 0.0, 0.5)
            take = ~intr_cruise_own_climb
        case "LAY1":
            vfac[:] = 0.0
            take = ~own_cruise_intr_climb
        case "LAY2":
            vfac[:] = 0.0
            take = ~intr_cruise_own_climb
    dv[:, 2] *= vfac
    return np.where(take[:, None], dv, 0.0)


def limit_velocity(
    v: ArrayLike,
    dv: ArrayLike,
    settings: MVPSettings,
    v_min: ArrayLike,
    v_max: ArrayLike,
    vs_max: ArrayLike,
    vs_min: ArrayLike | None = None,
) -> Array:
    """v + dv limited to the mode's directions, its ground speed clipped to [v_min, v_max] and
    its vz to [vs_min, vs_max] (vs_min defaults to -vs_max). v, dv (3,) or (N, 3)."""
    v = np.asarray(v, dtype=float)
    new = v + np.asarray(dv, dtype=float)
    trk_old = np.arctan2(v[..., 0], v[..., 1])
    gs_old = np.hypot(v[..., 0], v[..., 1])
    trk_new = np.arctan2(new[..., 0], new[..., 1])
    gs_new = np.hypot(new[..., 0], new[..., 1])
    mode = settings.mode
    trk = trk_old if mode in ("speed", "vertical") else trk_new
    gs = gs_old if mode in ("heading", "vertical") else gs_new
    vs = new[..., 2] if mode in ("vertical", "both") else v[..., 2]
    vs_max = np.asarray(vs_max, dtype=float)
    lo_vs = -vs_max if vs_min is None else np.asarray(vs_min, dtype=float)
    gs = np.clip(gs, v_min, v_max)
    vs = np.clip(vs, lo_vs, vs_max)
    return np.stack([gs * np.sin(trk), gs * np.cos(trk), vs], axis=-1)


def mvp_velocity(
    own_p: ArrayLike,
    own_v: ArrayLike,
    intr_p: ArrayLike,
    intr_v: ArrayLike,
    settings: MVPSettings,
    v_min: float,
    v_max: float,
    vs_max: float,
    vs_min: float | None = None,
) -> tuple[Array, Array]:
    """The own aircraft's resolution velocity (3,) against n intruders (positions and velocities
    (n, 3), ENU), and its velocity change from each intruder (n, 3): zero for an intruder not in
    conflict (BlueSky's detection), else its share of that pair's MVP, before the mode's
    limitation. The velocity is own_v + the summed changes, limited to settings.mode and
    clipped to the envelope (ground speed in [v_min, v_max], vz in [vs_min, vs_max])."""
    own_v = np.asarray(own_v, dtype=float)
    intr_v = _pairs3(intr_v)
    drel = _pairs3(intr_p) - np.asarray(own_p, dtype=float)
    vrel = intr_v - own_v
    conf = _detect(drel, vrel, settings)
    dv_mvp, _ = mvp_dv(drel, vrel, conf.t_cpa, conf.t_los, settings)
    dv = own_share(dv_mvp, np.full(len(drel), own_v[2]), intr_v[:, 2], settings)
    dv = np.where(conf.in_conflict[:, None], dv, 0.0)
    new_v = limit_velocity(own_v, dv.sum(axis=0), settings, v_min, v_max, vs_max, vs_min)
    return new_v, dv


def mvp_fleet(
    p: ArrayLike,
    vel: ArrayLike,
    settings: MVPSettings,
    v_min: ArrayLike,
    v_max: ArrayLike,
    vs_max: ArrayLike,
    vs_min: ArrayLike | None = None,
    *,
    pairs: ArrayLike | None = None,
    t_cpa: ArrayLike | None = None,
    t_los: ArrayLike | None = None,
) -> FleetResolution:
    """MVP for all N aircraft at once (p, vel (N, 3) ENU; limits scalars or (N,)). Without
    ``pairs`` the conflicts are BlueSky's detection over every pair; with them, the unordered
    conflict pairs (P, 2) and their t_cpa, t_los (P,) of a state-based detection (the project's
    ``state_based``: pairs, t_cpa, t_in) are resolved as given. Each pair is resolved from both
    sides, as BlueSky's (a, b) and (b, a) records."""
    p, vel = _pairs3(p), _pairs3(vel)
    n = len(p)
    if pairs is None:
        i, j = np.triu_indices(n, k=1)
        conf = _detect(p[j] - p[i], vel[j] - vel[i], settings)
        hit = conf.in_conflict
        und = np.column_stack([i[hit], j[hit]]).astype(np.intp)
        tc, tl = conf.t_cpa[hit], conf.t_los[hit]
    else:
        if t_cpa is None or t_los is None:
            raise ValueError("pairs need their t_cpa and t_los")
        und = np.asarray(pairs, dtype=np.intp).reshape(-1, 2)
        tc = np.asarray(t_cpa, dtype=float).reshape(-1)
        tl = np.asarray(t_los, dtype=float).reshape(-1)
    own = np.concatenate([und[:, 0], und[:, 1]])
    intr = np.concatenate([und[:, 1], und[:, 0]])
    tc, tl = np.concatenate([tc, tc]), np.concatenate([tl, tl])
    dv_mvp, t_sol = mvp_dv(p[intr] - p[own], vel[intr] - vel[own], tc, tl, settings)
    share = own_share(dv_mvp, vel[own, 2], vel[intr, 2], settings)
    dv = np.zeros((n, 3))
    np.add.at(dv, own, share)
    t_solve_v = np.full(n, NO_SOLVE_S)
    np.minimum.at(t_solve_v, own, t_sol)
    in_conf = np.zeros(n, dtype=bool)
    in_conf[own] = True
    new_v = limit_velocity(vel, dv, settings, v_min, v_max, vs_max, vs_min)
    return FleetResolution(
        new_v, dv, t_solve_v, in_conf, np.column_stack([own, intr]).astype(np.intp), share
    )


def asas_altitude(
    alt: ArrayLike,
    vz: ArrayLike,
    t_solve_v: ArrayLike,
    sel_alt: ArrayLike,
    ap_vs: ArrayLike,
    dv_z: ArrayLike,
    settings: MVPSettings,
) -> Array:
    """BlueSky's altitude target after a resolution (end of ``MVP.resolve``): alt + vz tsolV,
    unless the autopilot's selected altitude sel_alt, flown at the autopilot's vertical-speed
    magnitude ap_vs, already solves it; sel_alt itself in the horizontal modes. vz is the
    resolved (clipped) vertical speed, dv_z the summed vertical change [m, m/s, s]."""
    alt, vz = np.asarray(alt, dtype=float), np.asarray(vz, dtype=float)
    sel_alt = np.asarray(sel_alt, dtype=float)
    t_solve_v = np.asarray(t_solve_v, dtype=float)
    target = vz * t_solve_v + alt
    sign_dvs = np.sign(vz - np.asarray(ap_vs, dtype=float) * np.sign(sel_alt - alt))
    sign_alt = np.sign(target - sel_alt)
    out = np.where((sign_dvs == 0) | (sign_dvs == sign_alt), target, sel_alt)
    solving = (t_solve_v < settings.lookahead_s) & (np.abs(np.asarray(dv_z, dtype=float)) > 0.0)
    out = np.where(solving, target, out)
    if settings.mode in ("horizontal", "speed", "heading"):
        out = np.broadcast_to(sel_alt, out.shape).astype(float)
    return out


def still_active(
    own_p: ArrayLike, own_v: ArrayLike, intr_p: ArrayLike, intr_v: ArrayLike, settings: MVPSettings
) -> NDArray[np.bool_]:
    """BlueSky's ``resumenav`` test for resolved pairs (n,): the own aircraft keeps its
    resolution while the pair is before its horizontal CPA, in horizontal LoS (< h_m), or
    "bouncing" (tracks within 30 degrees and closer than h_m resofach)."""
    own_v = np.asarray(own_v, dtype=float)
    intr_v = _pairs3(intr_v)
    d = (_pairs3(intr_p) - np.asarray(own_p, dtype=float))[:, :2]
    vr = (intr_v - own_v)[:, :2]
    past_cpa = np.einsum("ij,ij->i", d, vr) > 0.0
    hdist = np.hypot(d[:, 0], d[:, 1])
    hor_los = hdist < settings.h_m
    diff = np.degrees(np.arctan2(own_v[0], own_v[1]) - np.arctan2(intr_v[:, 0], intr_v[:, 1]))
    diff = (diff + 180.0) % 360.0 - 180.0
    bouncing = (np.abs(diff) < 30.0) & (hdist < settings.h_m * settings.resofach)
    return ~past_cpa | hor_los | bouncing
