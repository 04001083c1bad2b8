"""The seven-primitive path between two TW centres, (4.15)-(4.39), solved as in Algorithm 1.

Composition: Cxy1 (turn at the initial path angle) - Cz2 (path angle to gamma2) - R3 (straight)
- Cxy4 (turn) - R5 (straight) - Cz6 (path angle to the final one) - Cxy7 (turn to the final
heading). R3, Cxy4 and R5 share the path angle gamma2.

Given the direction parameters and (s1, s2, sVII) -- here the turn of Cxy1 ``dpsi1``, the path
angle ``gamma2`` after Cz2 and the turn of Cxy7 ``dpsi7`` -- everything else follows in closed
form (Sec. 4.2.4): the horizontal lengths of R3 and R5 from the 2x2 linear system (4.60), the
turn of Cxy4 as the shortest one from the heading of R3 to that of R5 (4.55), and the path
length (4.39). Two equations remain: the altitude continuity between Cxy4 and R5 (4.31)/(4.63)
and the length D = Dref (4.39).

Departures from the thesis' procedure (same primitives, same feasibility, same outputs):

- (4.31) is solved for gamma2 on [gamma_min, gamma_max] instead of by a MATLAB minimization
  of |eps_Z| over S2: in closed form (cos(gamma2) eps_Z is a cos + b sin - c on each interval
  between gamma_i and gamma_F), and by a bracketed root finder (Chandrupatla) where the bracket
  holds several roots; the thesis' choice of lu1 (Sec. 4.2.3: the sign of eps_Z with Cz2
  skipped) is exactly which half of that bracket holds the root.
- The bounds of Sec. 4.2.5 on s1 (s3, s5 >= 0), which the thesis derives analytically for a
  guessed lr4 and then checks (the guess-and-check on lr4, Sec. 4.2.5), are found here by
  evaluating the closed-form solution on a 1 deg grid of dpsi1 over a whole turn with lr4 taken
  from (4.55) at every point, so no guess is needed and every admissible interval is seen, on
  both sides of the singular points where R3 and R5 are parallel (Delta = 0 in (4.64)-(4.65);
  excluded). (4.39) is then solved by a bracketed root finder inside each sign change of
  D - Dref (cells at an admissibility edge are first resolved on a finer sub-grid), and the
  smallest admissible dpsi1 is kept (the least initial turning).
- Grid points whose length bound (_length_bound, no gamma2 needed) already exceeds Dref by
  more than the best |D - Dref| found are not evaluated: they could be neither the closest
  candidate nor the end of a bracket of D = Dref, so the outcome is that of the whole grid.
- lr1 follows Sec. 4.2.3; when that gives no exact path and every path found is too short,
  the opposite first turn is tried too (it lengthens the path where the rule cannot).
- When no exact solution exists, the admissible candidate with the smallest |D - Dref| is
  refined on a fine local grid; the leg then needs a PWA speed profile (Sec. 4.4).

As in Algorithm 1, sVII is gridded starting from Cxy7 skipped and growing in both turning
directions up to a whole circle, and the first grid value giving an exact solution wins.
"""

from __future__ import annotations

from dataclasses import KW_ONLY, dataclass, field, replace
from typing import NamedTuple

import numpy as np

from agents.trajectory.primitives import (
    HEADING,
    PATH_ANGLE,
    STRAIGHT,
    Array,
    Primitive,
    PrimitiveArrays,
    evaluate,
)
from agents.trajectory.roots import find_root

DPSI1_STEP = np.radians(1.0)  # grid of the root search on (4.39)
DPSI1_STEP_MIN = np.radians(3.0)  # grid of the minimization when Dref = 0 (no root exists)
DPSI7_STEP = np.radians(5.0)
DPSI7_STEP_MIN = np.radians(10.0)  # sVII grid when Dref = 0 (the minimum is then refined)
CHUNK7 = 12  # sVII grid values evaluated at once (a cost trade-off only: see _search)
EDGE_SUB = 32  # sub-cells of a grid cell at an admissibility edge
DET_MIN = 1e-9  # |sin| of the R3-R5 angle below which (4.60) is singular
LENGTH_TOL_M = 1e-6  # |D - Dref| below this is an exact solution
Z_TOL = {"xatol": 1e-15, "xrtol": 1e-15, "fatol": 1e-9}  # (4.31) to 1 nm
D_TOL = {"xatol": 1e-15, "xrtol": 1e-15, "fatol": 1e-7}
MIN_LENGTH_M = 1e-9
ROOT_DEDUP = 1e-12  # closed-form roots of (4.31) closer than this [rad] are one root
PRUNE_MARGIN_M = 1.0  # slack on the length bound of the pruned search (_search)
CLOSE_TOL_M = 1e-3  # the assembled path must end within this of the final TW centre


class LegInfeasible(ValueError):
    """No admissible path between two TW centres."""


@dataclass(frozen=True)
class PathLimits:
    """Turn radius R (4.8)/(4.9), vertical radius R_gamma (4.14), path-angle bounds (4.13)."""

    turn_radius_m: float
    vertical_radius_m: float
    gamma_min_rad: float
    gamma_max_rad: float


@dataclass(frozen=True)
class LegEnds:
    p_i: Array  # (3,)
    psi_i: float
    gamma_i: float
    p_f: Array
    _: KW_ONLY
    psi_f: float
    gamma_f: float | None  # None: vzF not defined (Cz6 skipped), Algorithm 2


@dataclass
class LegPath:
    primitives: list[Primitive]
    length_m: float
    dref_m: float
    exact: bool
    _: KW_ONLY
    gamma2: float
    gamma_f: float
    detail: dict[str, float] = field(default_factory=dict)


def _wrap(a: Array) -> Array:
    """Angle in (-pi, pi]."""
    return np.pi - np.mod(np.pi - a, 2 * np.pi)


class _Horizontal(NamedTuple):
    """The gamma2-independent part of the resolution (Sec. 4.2.4), elementwise."""

    d4: Array  # turn of Cxy4 (4.55)
    h30: Array  # horizontal lengths of R3, R5 from (4.60) with Cz2, Cz6 skipped (h2 = h6 = 0)
    h50: Array
    par: Array  # R3 and R5 on one line with the same direction: one straight, all in R3
    m: Array  # eps_Z = e0 + m tan(gamma2) + the Cz terms (_ez)
    e0: Array


def _chord(
    ends: LegEnds,
    lim: PathLimits,
    lr1: float,
    dpsi1: Array,
    c3: Array,
    s3: Array,
    lr7: Array,
    dpsi7: Array,
    c5: Array,
    s5: Array,
) -> tuple[Array, Array]:
    """Horizontal vector from the end of Cxy1 to the start of Cxy7 (heading_arc_displacement
    with the sines and cosines of the headings of R3 and R5 given)."""
    r = lim.turn_radius_m
    t1, t7 = np.sign(lr1 * dpsi1) * r, np.sign(lr7 * dpsi7) * r
    dx = ends.p_f[0] - t7 * (np.sin(ends.psi_f) - s5) - ends.p_i[0] - t1 * (s3 - np.sin(ends.psi_i))
    dy = ends.p_f[1] + t7 * (np.cos(ends.psi_f) - c5) - ends.p_i[1] + t1 * (c3 - np.cos(ends.psi_i))
    return dx, dy


def _horizontal(
    ends: LegEnds, lim: PathLimits, lr1: float, dpsi1: Array, lr7: Array, dpsi7: Array
) -> _Horizontal:
    """Headings of R3 and R5, the turn of Cxy4 (4.55), the heading arcs' displacements and the
    solution of (4.60) at h2 = h6 = 0.

    Cz2 lies along R3 and Cz6 along R5, so with them (4.60) gives h3 = h30 - h2 and
    h5 = h50 - h6: the horizontal length of R3 + Cxy4 + R5 is m0 - h2 - h6 with
    m0 = h30 + R |dpsi4| + h50, and the altitude error (4.31)/(4.63) is
    eps_Z = e0 + m tan(gamma2) + (dz2 - h2 tan(gamma2)) + (dz6 - h6 tan(gamma2)), where
    m = m0 (+ R dpsi7 when Cxy7 flies at gamma2) and e0 holds the rest of (4.31)."""
    r = lim.turn_radius_m
    psi3 = ends.psi_i + lr1 * dpsi1
    psi5 = ends.psi_f - lr7 * dpsi7
    d4 = _wrap(psi5 - psi3)  # (4.55): the shortest turn from R3 to R5
    c3, s3, c5, s5 = np.cos(psi3), np.sin(psi3), np.cos(psi5), np.sin(psi5)
    t4 = np.sign(d4) * r  # Cxy4's displacement as in heading_arc_displacement
    cx, cy = _chord(ends, lim, lr1, dpsi1, c3, s3, lr7, dpsi7, c5, s5)
    bx0 = cx - t4 * (s5 - s3)
    by0 = cy + t4 * (c5 - c3)
    det = c3 * s5 - s3 * c5  # (4.60); zero when R3 and R5 are parallel
    sing = np.abs(det) < DET_MIN
    with np.errstate(divide="ignore", invalid="ignore"):
        h30 = (bx0 * s5 - by0 * c5) / det
        h50 = (c3 * by0 - s3 * bx0) / det
    par = sing & (np.cos(d4) > 0)
    h30[sing] = np.nan
    h50[sing] = np.nan
    if np.any(par):
        ok = np.abs(-bx0 * s3 + by0 * c3) < 1e-6
        h30 = np.where(par & ok, bx0 * c3 + by0 * s3, h30)
        h50 = np.where(par & ok, 0.0, h50)
    m = h30 + r * np.abs(d4) + h50
    e0 = ends.p_i[2] + r * dpsi1 * np.tan(ends.gamma_i) - ends.p_f[2]
    if ends.gamma_f is None:  # Cxy7 at gamma2: its rise joins the middle's
        m = m + r * dpsi7
    else:
        e0 = e0 + r * dpsi7 * np.tan(ends.gamma_f)
    return _Horizontal(d4, h30, h50, par, m, e0)


def _ez(gam2: Array, e0: Array, m: Array, ends: LegEnds, lim: PathLimits) -> Array:
    """eps_Z of (4.31)/(4.63) as a function of gamma2: with (4.10) for Cz2 and Cz6,
    dz2 - h2 tan(gamma2) = -sign(gamma2 - gamma_i) R_gamma (1 - cos(gamma2 - gamma_i)) / cos(gamma2)
    and likewise for Cz6 (to the final path angle)."""
    rg = lim.vertical_radius_m
    cg = np.cos(gam2)
    di = gam2 - ends.gamma_i
    z = e0 + m * np.tan(gam2) - np.sign(di) * (2 * rg) * np.sin(0.5 * di) ** 2 / cg
    if ends.gamma_f is not None:
        df = ends.gamma_f - gam2
        z = z + np.sign(df) * (2 * rg) * np.sin(0.5 * df) ** 2 / cg
    return z


def _straights(
    ends: LegEnds, lim: PathLimits, hz: _Horizontal, gam2: Array
) -> tuple[Array, Array, Array]:
    """h3, h5 of (4.60) and gamma_F at the path angle gamma2 (h2, h6 of Cz2, Cz6 by (4.10))."""
    rg = lim.vertical_radius_m
    sg = np.sin(gam2)
    # Cz2: gamma_i -> gamma2; sin is increasing on the path-angle range, so the horizontal
    # length is R_gamma |sin g2 - sin gi| (cf. (4.10))
    h2 = rg * np.abs(sg - np.sin(ends.gamma_i))
    if ends.gamma_f is None:  # vzF not defined: Cz6 skipped, gamma_F = gamma2
        gam_f, h6 = gam2, 0.0
    else:
        gam_f = np.full_like(gam2, ends.gamma_f)
        h6 = rg * np.abs(np.sin(ends.gamma_f) - sg)
    h3 = np.where(hz.par, hz.h30 - h2 - h6, hz.h30 - h2)  # one straight: Cz2 and Cz6 on it
    h5 = np.where(hz.par, 0.0, hz.h50 - h6)
    return h3, h5, gam_f


def _admissible(lim: PathLimits, h3: Array, h5: Array, gam_f: Array) -> Array:
    """s3, s5 >= 0 and gamma_F within the path-angle bounds (4.13)."""
    with np.errstate(invalid="ignore"):  # NaN h3/h5 (no straight solution) are not admissible
        return (
            (h3 >= -1e-6)
            & (h5 >= -1e-6)
            & (gam_f >= lim.gamma_min_rad - 1e-12)
            & (gam_f <= lim.gamma_max_rad + 1e-12)
        )


def _solve_gamma2(ends: LegEnds, lim: PathLimits, hz: _Horizontal) -> Array:
    """gamma2 in [gamma_min, gamma_max] satisfying (4.31); NaN where the bracket holds no root.

    cos(gamma2) eps_Z is a cos(gamma2) + b sin(gamma2) - c on each interval between gamma_i and
    gamma_F (see _ez), so its roots there are closed-form. Where the bracket holds exactly one,
    that is the root. Where it holds several and one of them gives an admissible path, or
    rounding hid the root, the bracket is solved by Chandrupatla's method, which picks among
    them as the whole-bracket search always did; where none is admissible, the smallest is
    returned (the candidate is discarded whichever root it has)."""
    gmin, gmax = lim.gamma_min_rad, lim.gamma_max_rad
    e0, m = hz.e0, hz.m
    f_lo = _ez(np.full_like(e0, gmin), e0, m, ends, lim)
    f_hi = _ez(np.full_like(e0, gmax), e0, m, ends, lim)
    ok = np.isfinite(f_lo) & np.isfinite(f_hi) & (np.sign(f_lo) * np.sign(f_hi) <= 0)
    gam2 = np.full_like(e0, np.nan)
    if not np.any(ok):
        return gam2
    e0, m = e0[ok], m[ok]
    rg, gi, gf = lim.vertical_radius_m, ends.gamma_i, ends.gamma_f
    cuts = sorted({gmin, gmax} | {g for g in (gi, gf) if g is not None and gmin < g < gmax})
    cgf, sgf = (0.0, 0.0) if gf is None else (np.cos(gf), np.sin(gf))
    roots = []  # per interval and sign: the root there, NaN if none
    for u, v in zip(cuts[:-1], cuts[1:], strict=True):
        s1 = float(np.sign(0.5 * (u + v) - gi))  # the signs of _ez's Cz terms on (u, v)
        s6 = 0.0 if gf is None else float(np.sign(gf - 0.5 * (u + v)))
        a = e0 + rg * (s1 * np.cos(gi) - s6 * cgf)
        b = m + rg * (s1 * np.sin(gi) - s6 * sgf)
        phi = np.arctan2(b, a)
        with np.errstate(invalid="ignore"):
            w = np.arccos(rg * (s1 - s6) / np.hypot(a, b))  # NaN: no root on this interval
        for g in (phi - w, phi + w):
            g = _wrap(g)
            # a root on a cut (e.g. gamma2 = gamma_i on a level leg) is found on both sides
            with np.errstate(invalid="ignore"):
                roots.append(np.where((g >= u - ROOT_DEDUP) & (g <= v + ROOT_DEDUP), g, np.nan))
    found = np.array(roots)
    lo = np.min(np.where(np.isnan(found), np.inf, found), axis=0)
    hi = np.max(np.where(np.isnan(found), -np.inf, found), axis=0)
    sol = lo  # the root if it is the only one (lo = hi); inf if none was found
    several = hi - lo > ROOT_DEDUP
    if np.any(several):
        sub = _Horizontal(*(f[ok][several] for f in hz))
        adm = [_admissible(lim, *_straights(ends, lim, sub, g)) for g in found[:, several]]
        several[several] = np.any(adm, axis=0)
    redo = several | np.isinf(lo)
    if np.any(redo):
        res = find_root(
            lambda g, e, mm: _ez(g, e, mm, ends, lim),
            np.full(int(redo.sum()), gmin),
            np.full(int(redo.sum()), gmax),
            (e0[redo], m[redo]),
            **Z_TOL,
        )
        sol[redo] = np.where(res.success, res.x, np.nan)
    gam2[ok] = sol
    return gam2


def _candidates(
    ends: LegEnds,
    lim: PathLimits,
    lr1: float,
    dpsi1: Array,
    lr7: Array,
    dpsi7: Array,
) -> dict[str, Array]:
    """The resolution of Sec. 4.2.4, elementwise in (dpsi1, lr7, dpsi7): gamma2 from (4.31),
    h3, h5 from (4.60), the length D (4.39), gamma_F, and admissibility (s3, s5 >= 0 and the
    path-angle bounds)."""
    dpsi1, lr7, dpsi7 = np.broadcast_arrays(dpsi1, lr7, dpsi7)
    hz = _horizontal(ends, lim, lr1, dpsi1, lr7, dpsi7)
    gam2 = _solve_gamma2(ends, lim, hz)
    ok = np.isfinite(gam2)
    g = np.where(ok, gam2, 0.0)
    r, rg, gi = lim.turn_radius_m, lim.vertical_radius_m, ends.gamma_i
    h3, h5, gam_f = _straights(ends, lim, hz, g)
    l6 = 0.0 if ends.gamma_f is None else rg * np.abs(ends.gamma_f - g)
    mid = h3 + r * np.abs(hz.d4) + h5  # horizontal length of R3 + Cxy4 + R5, all at gamma2
    length = (
        r * dpsi1 / np.cos(gi)
        + rg * np.abs(g - gi)
        + mid / np.cos(g)
        + l6
        + r * dpsi7 / np.cos(gam_f)
    )
    admissible = ok & _admissible(lim, h3, h5, gam_f)
    return {
        "h3": h3,
        "h5": h5,
        "d4": hz.d4,
        "length": length,
        "gamma_f": gam_f,
        "gamma2": gam2,
        "admissible": admissible,
    }


def turn_direction_1(ends: LegEnds) -> float:
    """lr1 of Sec. 4.2.3: turn toward the final point; if it is straight ahead, away from the
    final velocity; +1 (counter-clockwise) if that is aligned too."""
    bearing = np.arctan2(ends.p_f[1] - ends.p_i[1], ends.p_f[0] - ends.p_i[0])
    d = float(_wrap(np.asarray(bearing - ends.psi_i)))
    if abs(d) > 1e-12:
        return float(np.sign(d))
    d = float(_wrap(np.asarray(ends.psi_i - ends.psi_f)))
    return float(np.sign(d)) if abs(d) > 1e-12 else 1.0


def _assemble(
    ends: LegEnds,
    lim: PathLimits,
    lr1: float,
    dpsi1: float,
    lr7: float,
    dpsi7: float,
    dref: float,
) -> LegPath | None:
    """The primitives of one solution; None if it is not admissible or does not close."""
    c = _candidates(ends, lim, lr1, np.array([dpsi1]), np.array([lr7]), np.array([dpsi7]))
    if not c["admissible"][0]:
        return None
    gam2 = float(c["gamma2"][0])
    h3, h5 = max(float(c["h3"][0]), 0.0), max(float(c["h5"][0]), 0.0)
    d4 = float(c["d4"][0])
    gam_f = float(c["gamma_f"][0])
    r, rg = lim.turn_radius_m, lim.vertical_radius_m
    psi3, psi5 = ends.psi_i + lr1 * dpsi1, ends.psi_f - lr7 * dpsi7
    specs = [
        (HEADING, ends.psi_i, ends.gamma_i, r * dpsi1 / np.cos(ends.gamma_i), r, int(lr1)),
        (
            PATH_ANGLE,
            psi3,
            ends.gamma_i,
            rg * abs(gam2 - ends.gamma_i),
            rg,
            int(np.sign(gam2 - ends.gamma_i)),
        ),
        (STRAIGHT, psi3, gam2, h3 / np.cos(gam2), 0.0, 0),
        (HEADING, psi3, gam2, r * abs(d4) / np.cos(gam2), r, int(np.sign(d4))),
        (STRAIGHT, psi5, gam2, h5 / np.cos(gam2), 0.0, 0),
        (PATH_ANGLE, psi5, gam2, rg * abs(gam_f - gam2), rg, int(np.sign(gam_f - gam2))),
        (HEADING, psi5, gam_f, r * dpsi7 / np.cos(gam_f), r, int(lr7)),
    ]
    kept = [
        Primitive(
            kind,
            (0.0, 0.0, 0.0),
            float(psi0),
            float(gam0),
            length=float(length),
            radius=float(rad),
            turn=turn,
        )
        for kind, psi0, gam0, length, rad, turn in specs
        if length > MIN_LENGTH_M
    ]
    # each primitive's displacement from its start, all at once; the starts follow in order
    arr = PrimitiveArrays.of(kept)
    disp = evaluate(arr, np.arange(len(kept)), arr.length).position
    starts = np.cumsum(np.vstack([np.asarray(ends.p_i, dtype=float), disp]), axis=0)
    prims = [
        replace(prim, p0=(float(q[0]), float(q[1]), float(q[2])))
        for prim, q in zip(kept, starts[:-1], strict=True)
    ]
    p = starts[-1]
    length = float(sum(pr.length for pr in prims))
    if np.linalg.norm(p - ends.p_f) > CLOSE_TOL_M:
        return None
    return LegPath(
        primitives=prims,
        length_m=length,
        dref_m=dref,
        exact=abs(length - dref) <= LENGTH_TOL_M,
        gamma2=float(gam2),
        gamma_f=gam_f,
        detail={
            "lr1": lr1,
            "dpsi1": dpsi1,
            "lr7": lr7,
            "dpsi7": dpsi7,
            "d4": d4,
            "h3": h3,
            "h5": h5,
            "end_error_m": float(np.linalg.norm(p - ends.p_f)),
        },
    )


def _length_roots(
    ends: LegEnds,
    lim: PathLimits,
    lr1: float,
    a: Array,
    b: Array,
    lr7: Array,
    dpsi7: Array,
    dref: float,
) -> tuple[Array, Array]:
    """dpsi1 in each [a, b] with D = Dref (4.39), by Chandrupatla's method; NaN if none."""

    def err(d1, l7, d7):  # noqa: ANN001, ANN202
        c = _candidates(ends, lim, lr1, d1, l7, d7)
        return np.where(c["admissible"], c["length"] - dref, np.nan)

    res = find_root(err, a, b, (lr7, dpsi7), **D_TOL)
    ok = res.success & (np.abs(res.f_x) <= LENGTH_TOL_M / 2)
    return np.where(ok, res.x, np.nan), ok


@dataclass
class _Search:
    exact: LegPath | None = None
    best: tuple[float, float, float, float] | None = None  # (|D - Dref|, dpsi1, lr7, dpsi7)
    best_length: float = np.nan
    z_solvable: bool = False


def _grid7(step: float) -> list[tuple[float, float]]:
    """sVII in Algorithm 1's order: Cxy7 skipped, then growing in both directions."""
    n = int(round(2 * np.pi / step))
    return [(1.0, 0.0)] + [(lr7, k * step) for k in range(1, n) for lr7 in (1.0, -1.0)]


def _length_bound(
    ends: LegEnds, lim: PathLimits, lr1: float, dpsi1: Array, lr7: Array, dpsi7: Array
) -> Array:
    """A lower bound of the path length D (4.39) that needs no gamma2: with P1 the end of Cxy1
    and P7 the start of Cxy7, the horizontal projection is at least R dpsi1 + R dpsi7 + |P7 - P1|
    and, by the triangle inequality applied piece by piece to (horizontal, vertical) steps,
    D >= sqrt(H^2 + (zF - zI)^2). Non-decreasing in dpsi1 (P1 moves at speed R)."""
    r = lim.turn_radius_m
    psi3, psi5 = ends.psi_i + lr1 * dpsi1, ends.psi_f - lr7 * dpsi7
    c3, s3, c5, s5 = np.cos(psi3), np.sin(psi3), np.cos(psi5), np.sin(psi5)
    dx, dy = _chord(ends, lim, lr1, dpsi1, c3, s3, lr7, dpsi7, c5, s5)
    h = r * dpsi1 + r * dpsi7 + np.hypot(dx, dy)
    return np.hypot(h, ends.p_f[2] - ends.p_i[2])


def _evaluate(
    ends: LegEnds, lim: PathLimits, lr1: float, d1: Array, lr7: Array, d7: Array, need: Array
) -> dict[str, Array]:
    """_candidates on the grid (rows: sVII values, columns: dpsi1) where ``need`` holds;
    elsewhere not admissible, gamma2 and the length NaN."""
    shape = need.shape
    if need.all():
        return _candidates(ends, lim, lr1, *np.broadcast_arrays(d1, lr7, d7))
    ri, ci = np.nonzero(need)
    d1b, l7b, d7b = np.broadcast_arrays(d1, lr7, d7)
    c = _candidates(ends, lim, lr1, d1b[ri, ci], l7b[ri, ci], d7b[ri, ci])
    out: dict[str, Array] = {}
    for k in ("gamma2", "length"):
        out[k] = np.full(shape, np.nan)
        out[k][ri, ci] = c[k]
    out["admissible"] = np.zeros(shape, dtype=bool)
    out["admissible"][ri, ci] = c["admissible"]
    return out


def _search(ends: LegEnds, lim: PathLimits, lr1: float, dref: float, prune: bool = True) -> _Search:
    """Algorithm 1 for one first-turn direction lr1 (see design_leg).

    Once a best candidate is known, grid points whose length bound (_length_bound) exceeds
    Dref by more than the best |D - Dref| can neither be the closest candidate nor bound a root
    of D = Dref, and since the bound grows with dpsi1 neither can the fine sub-grid of a cell
    whose left end is such a point: only the others and their neighbours are evaluated. The
    outcome is the same as evaluating the whole grid (``prune=False``); z_solvable, which may
    then miss pruned points, is only read when no candidate was admissible, i.e. when nothing
    was pruned. Rows are scanned in Algorithm 1's order within a chunk and chunks in order, so
    CHUNK7 changes the cost only."""
    step = DPSI1_STEP if dref > 0 else DPSI1_STEP_MIN
    dpsi1 = np.arange(0.0, 2 * np.pi, step)
    grid7 = _grid7(DPSI7_STEP if dref > 0 else DPSI7_STEP_MIN)
    chunks = [grid7[:1]] + [grid7[i : i + CHUNK7] for i in range(1, len(grid7), CHUNK7)]
    out = _Search()
    for chunk in chunks:
        lr7 = np.array([c[0] for c in chunk])[:, None]
        d7 = np.array([c[1] for c in chunk])[:, None]
        if out.best is None or not prune:
            keep = np.ones((len(chunk), dpsi1.size), dtype=bool)
        else:
            # the bound's row minimum is at dpsi1 = 0: whole rows go first
            live = _length_bound(ends, lim, lr1, 0.0, lr7[:, 0], d7[:, 0]) - dref
            live = live <= out.best[0] + PRUNE_MARGIN_M
            if not live.any():
                continue
            keep = np.zeros((len(chunk), dpsi1.size), dtype=bool)
            bound = _length_bound(ends, lim, lr1, dpsi1[None, :], lr7[live], d7[live])
            keep[live] = bound - dref <= out.best[0] + PRUNE_MARGIN_M
        need = keep.copy()
        need[:, 1:] |= keep[:, :-1]
        need[:, :-1] |= keep[:, 1:]
        c = _evaluate(ends, lim, lr1, dpsi1[None, :], lr7, d7, need)
        out.z_solvable |= bool(np.any(np.isfinite(c["gamma2"])))
        adm = c["admissible"]
        if not np.any(adm):
            continue
        err = c["length"] - dref
        # brackets of D = Dref: adjacent admissible grid points with a sign change, and cells
        # with one admissible end (an admissibility edge), resolved on a fine local grid
        change = adm[:, :-1] & adm[:, 1:] & (np.sign(err[:, :-1]) * np.sign(err[:, 1:]) <= 0)
        rows, cols = np.nonzero(change)
        lo, hi = dpsi1[cols], dpsi1[cols + 1]
        er, ec = np.nonzero((adm[:, :-1] ^ adm[:, 1:]) & keep[:, :-1])
        if er.size:
            frac = np.linspace(0.0, 1.0, EDGE_SUB + 1)
            fd1 = dpsi1[ec][:, None] + step * frac[None, :]
            fc = _candidates(ends, lim, lr1, *np.broadcast_arrays(fd1, lr7[er], d7[er]))
            fadm, ferr = fc["admissible"], fc["length"] - dref
            fchange = (
                fadm[:, :-1] & fadm[:, 1:] & (np.sign(ferr[:, :-1]) * np.sign(ferr[:, 1:]) <= 0)
            )
            fr, fcol = np.nonzero(fchange)
            rows = np.concatenate([rows, er[fr]])
            lo = np.concatenate([lo, fd1[fr, fcol]])
            hi = np.concatenate([hi, fd1[fr, fcol + 1]])
        if rows.size:
            roots, ok = _length_roots(ends, lim, lr1, lo, hi, lr7[rows, 0], d7[rows, 0], dref)
            for r in range(len(chunk)):  # Algorithm 1's order, then the least initial turn
                sel = np.flatnonzero(ok & (rows == r))
                for k in sel[np.argsort(roots[sel])]:
                    leg = _assemble(ends, lim, lr1, float(roots[k]), chunk[r][0], chunk[r][1], dref)
                    if leg is not None and leg.exact:
                        out.exact = leg
                        return out
        e = np.where(adm, np.abs(err), np.inf)
        r, j = np.unravel_index(int(np.argmin(e)), e.shape)
        if out.best is None or e[r, j] < out.best[0]:
            out.best = (float(e[r, j]), float(dpsi1[j]), chunk[r][0], chunk[r][1])
            out.best_length = float(c["length"][r, j])
    return out


def _closest(ends: LegEnds, lim: PathLimits, lr1: float, found: _Search, dref: float) -> LegPath:
    """The admissible path closest to Dref: a fine local grid around the best grid point."""
    assert found.best is not None
    _, a0, lr7, d7 = found.best
    fine = np.linspace(max(a0 - DPSI1_STEP_MIN, 0.0), a0 + DPSI1_STEP_MIN, 801)
    c = _candidates(ends, lim, lr1, fine, np.full_like(fine, lr7), np.full_like(fine, d7))
    e = np.where(c["admissible"], np.abs(c["length"] - dref), np.inf)
    for a in fine[np.argsort(e)[:8]] if np.isfinite(e.min()) else []:
        leg = _assemble(ends, lim, lr1, float(a), lr7, d7, dref)
        if leg is not None:
            return leg
    leg = _assemble(ends, lim, lr1, a0, lr7, d7, dref)
    if leg is None:
        raise LegInfeasible("no admissible path closes on the final TW centre")
    return leg


def design_leg(ends: LegEnds, lim: PathLimits, dref: float, prune: bool = True) -> LegPath:
    """Algorithm 1: the path between two TW centres with length Dref if one exists, else the
    admissible path closest to Dref. Raises LegInfeasible when no admissible path exists.

    sVII (here dpsi7, lr7) is visited in Algorithm 1's order -- Cxy7 skipped, then growing in
    both directions -- in chunks evaluated at once; the first with an exact solution wins.
    The first turn lr1 follows Sec. 4.2.3; only when that gives no exact path and every path
    found is too short is the opposite first turn tried as well (an extension: a turn away
    from the final point lengthens the path where the thesis' rule cannot).

    ``prune=False`` evaluates the whole grid (the reference the pruned search is checked and
    benchmarked against; same outcome, see _search)."""
    if not np.all(np.isfinite(ends.p_i)) or not np.all(np.isfinite(ends.p_f)):
        raise LegInfeasible("TW centre is not finite")
    if np.linalg.norm(ends.p_f - ends.p_i) < 1.0:
        raise LegInfeasible("the two TW centres are at the same position")
    lr1 = turn_direction_1(ends)
    found = _search(ends, lim, lr1, dref, prune)
    if found.exact is not None:
        return found.exact
    if dref > 0 and (found.best is None or found.best_length < dref):
        other = _search(ends, lim, -lr1, dref, prune)
        if other.exact is not None:
            return other.exact
        if other.best is not None and (found.best is None or other.best[0] < found.best[0]):
            found, lr1 = other, -lr1
        found.z_solvable |= other.z_solvable
    if found.best is None:
        if not found.z_solvable:
            raise LegInfeasible(
                f"the altitude change of {ends.p_f[2] - ends.p_i[2]:+.0f} m cannot be flown "
                f"within the path angle limits [{np.degrees(lim.gamma_min_rad):.1f}, "
                f"{np.degrees(lim.gamma_max_rad):.1f}] deg with R_gamma = "
                f"{lim.vertical_radius_m / 1e3:.1f} km over this distance"
            )
        dist = np.linalg.norm(ends.p_f[:2] - ends.p_i[:2]) / 1e3
        raise LegInfeasible(
            f"no admissible path: the TW centres are {dist:.1f} km apart horizontally, too close "
            f"for the turn radius R = {lim.turn_radius_m / 1e3:.1f} km and the boundary headings"
        )
    return _closest(ends, lim, lr1, found, dref)
