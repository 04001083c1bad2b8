"""A traffic scenario generator (`fleet scenario new`): crossing and merging flows inside an
airspace box, each aircraft with 4-8 Target Windows its planner can fly.

* ``crossings`` designed crossing points: two aircraft on headings 60-120 deg apart reach the
  same point, at the same altitude, at the same time: a loss of separation unless the
  controllers deviate (they do not: they track their references), so the separation analysis
  has something to find.
* ``merges`` merging pairs: two aircraft converge from 30-60 deg apart onto one point and fly
  the same route after it, ``merge_gap_s`` apart (in trail).
* The others: random crossing flows through the box, each on a flight level (stepping one
  level up or down at some TWs). In dense traffic (beyond FREE_DENSITY), the random flows fly
  their flight level's track instead: one route per level, which each of them flies
  translated, so that they keep the distances they start with.

Flight levels are LEVEL_M (~1100 ft) apart: aircraft on adjacent levels are vertically
separated. Every aircraft starts at t = 0 on its TW 1, flies the thesis' complex model (preset
thesis-sim2) at ``speed_kmh`` under the component-wise MPC (Ts = 2 s, M = 20, N = 59).

With ``types`` (OpenAP types, ``--types A320,B738,A333``) aircraft AC n flies ``openap:`` the
n-th type (cyclically), and the generator's ground speed and jet are chosen so that every type
flies them over the whole altitude band (:func:`typed_speed`); each plan is made with its own
type's limits, as always; the track flows of a flight level are per type.

Each draw (a crossing pair, a merging pair, a random flow) is planned with the aircraft's own
planner, and its planned references are checked against those of the aircraft accepted before
(and against each other: a merging pair too, a crossing pair at t = 0 only) on a common time
grid, with the separation minima widened by MARGIN. A draw with an infeasible plan is drawn
again; one in conflict is first tried on the other flight levels (moved as a whole by whole
levels), then drawn again. So the traffic starts separated, and the designed crossings are
its only planned losses of separation.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import KW_ONLY, dataclass

import numpy as np
import tomli_w
from numpy.typing import NDArray

from agents.detection import segment_los
from agents.trajectory import PlanError, Trajectory
from agents.units import M_PER_FT, M_PER_NM
from fleet.scenario.files import parse_scenario
from fleet.scenario.planning import plan_aircraft
from fleet.scenario.seeding import stream

Array = NDArray[np.float64]


class GeneratorError(ValueError):
    pass


@dataclass(frozen=True)
class TrafficSpec:
    aircraft: int
    seed: int
    box_km: float = 300.0  # the airspace: a square of this side, centred on the origin
    alt_km: tuple[float, float] = (6.0, 10.0)
    _: KW_ONLY
    crossings: int = 1
    merges: int = 1
    duration_s: float = 900.0  # every aircraft's last TW time (they all start at t = 0)
    speed_kmh: float = 780.0  # the plan's ground speed: Vmin 650 < 780 -+ 90 km/h of jet < Vmax 910
    merge_gap_s: float | None = None  # None: DEFAULT_TRAIL_M in trail at speed_kmh (60 s at 780)
    jet_speed_kmh: float = 90.0
    name: str = ""
    origin: tuple[float, float, float] = (45.46, 9.19, 0.0)
    types: tuple[str, ...] = ()  # OpenAP types, AC n flies types[(n - 1) % len(types)]


SEPARATION_M = 5 * M_PER_NM  # the horizontal separation minimum
VERTICAL_M = 1000 * M_PER_FT  # the vertical separation minimum
# The plans are checked against the minima widened by 10 % (5.5 NM, 1100 ft): real flight
# tracks its reference to tens of metres, which must not turn a planned near miss into a LoS.
MARGIN = 1.1
CHECK_H_M = MARGIN * SEPARATION_M
CHECK_V_M = MARGIN * VERTICAL_M
# Flight levels 1100 ft (335.28 m) apart, rounded up to the metre that the file's km keys
# keep: aircraft on adjacent levels are CHECK_V_M apart, as the check wants.
LEVEL_M = 336.0
# The check's time grid. Between its samples the positions are taken as linear and the LoS
# found exactly (as fleet.analysis.separation.los_events does), so that no encounter slips
# between samples; a plan's arcs (R >= 7.8 km) stray from the chords by < 5 m at 2 s.
CHECK_DT_S = 2.0
CHUNK = 10  # grid periods per bounding box of the check's candidate search
# A plan strays from its TWs' polyline flown on time by up to ~0.75 km (the turns' arcs and
# the speed profile) and ~65 m vertically: a draw whose polyline comes within the checked
# minima less this of an accepted plan would be refused anyway, so it is, before planning.
POLYLINE_SLACK_M = (1000.0, 100.0)
DESIGNED_TRIES = 200  # planned draws of a crossing or merging pair before giving up
FREE_TRIES = 50  # planned draws of a random flow on a random heading before taking a track
GEOMETRY_TRIES = 20  # draws in all (not planned: outside the box, refused) per planned draw
# Random flows on random headings, stepping between levels, use the airspace up fast (each
# crosses the paths of most others on its levels): beyond this many aircraft per flight
# level and (100 km)^2 of box (108 in a 300 km box of 12 levels), the random flows fly their
# levels' tracks: a route per level, flown translated by each of its aircraft, from the
# points of a lattice TRACK_SPACING_M apart, so that they keep their distances.
FREE_DENSITY = 1.0
TRACK_SPACING_M = CHECK_H_M + 100.0  # the lattice points' distance, for the rounding of TWs
TRACK_CANDIDATES = 10  # routes drawn for a level's track: the most compact is taken


def _unit(h: float) -> np.ndarray:
    return np.array([np.cos(h), np.sin(h)])


def _route(
    rng: np.random.Generator,
    spec: TrafficSpec,
    point: np.ndarray,
    heading: float,
    s_point_km: float,
    n_tws: int,
    level: int,
    levels: np.ndarray,
    steps: bool = True,
) -> list[tuple[float, float, float]]:
    """Waypoints (x, y, z) [km] of a route of total length V T (T = duration_s): straight on
    ``heading`` through ``point`` at ``levels[level]``, reached after ``s_point_km``, then legs
    with turns of at most 25 deg and (with ``steps``) steps of at most one flight level.
    ``point`` is a waypoint."""
    total = spec.speed_kmh * spec.duration_s / 3600.0
    n_before = max(1, min(n_tws - 2, int(round((n_tws - 1) * s_point_km / total))))
    start = point - s_point_km * _unit(heading)
    z = float(levels[level])
    wps = [
        (*(start + (s_point_km * j / n_before) * _unit(heading)), z) for j in range(n_before + 1)
    ]
    n_after = n_tws - 1 - n_before
    leg = (total - s_point_km) / n_after
    h, p, lev = heading, point.copy(), level
    for _ in range(n_after):
        h += np.radians(rng.uniform(-25, 25))
        p = p + leg * _unit(h)
        if steps:
            lev = int(np.clip(lev + rng.choice([-1, 0, 0, 1]), 0, len(levels) - 1))
        wps.append((*p, float(levels[lev])))
    return wps


def _cut(wps: list, length_km: float) -> list:
    """The route's first ``length_km`` (a waypoint added where it ends)."""
    out = [wps[0]]
    s = 0.0
    for a, b in zip(wps[:-1], wps[1:], strict=True):
        d = float(np.hypot(b[0] - a[0], b[1] - a[1]))
        if s + d >= length_km - 1e-6:
            f = (length_km - s) / d
            out.append(tuple(float(a[i] + f * (b[i] - a[i])) for i in range(3)))
            return out
        out.append(b)
        s += d
    return out


def _inside(wps: list, spec: TrafficSpec) -> bool:
    half = spec.box_km / 2
    return all(abs(x) <= half and abs(y) <= half for x, y, _ in wps)


PRESET = "thesis-sim2"
# The default merge gap keeps the merging pairs this far in trail whatever the speed: what
# 60 s is at the untyped 780 km/h (13 km; a pair converging from 60 deg needs 11.76 km).
DEFAULT_TRAIL_M = 60.0 * 780.0 / 3.6
TYPED_MARGIN_KMH = 10.0  # kept between a typed aircraft's TAS in the jet and its Vmin/Vmax


def params_of(aid: str, spec: TrafficSpec) -> str:
    """The ``params`` of aircraft ``aid`` (AC n): the thesis preset, or its OpenAP type."""
    if not spec.types:
        return PRESET
    return "openap:" + spec.types[(int(aid[2:]) - 1) % len(spec.types)]


def typed_speed(spec: TrafficSpec) -> TrafficSpec:
    """``spec`` with its types checked (upper case), and its ground speed and jet speed such
    that every type flies them anywhere in the altitude band: the speed is the middle of the
    intersection of the types' [Vmin, Vmax] over the band (agents.openap_types, at their
    default mass), the jet the smaller of the spec's and what keeps speed -+ jet within it
    by TYPED_MARGIN_KMH."""
    from agents.openap_types import AircraftTypeError, type_code, type_params

    lo_km, hi_km = spec.alt_km
    empty = [i + 1 for i, t in enumerate(spec.types) if not t.strip()]
    if empty:
        raise GeneratorError(
            f"--types {','.join(spec.types)!r}: entry {empty[0]} of {len(spec.types)} is empty "
            "(a comma-separated list of OpenAP types, e.g. A320,B738)"
        )
    try:
        codes = tuple(type_code(t) for t in spec.types)
        ps = [type_params(c, "complex", lo_km * 1e3, hi_km * 1e3) for c in codes]
    except AircraftTypeError as e:
        raise GeneratorError(f"--types: {e}") from None
    v_lo = max(p.v_min_ms for p in ps) * 3.6
    v_hi = min(p.v_max_ms for p in ps) * 3.6
    jet = min(spec.jet_speed_kmh, (v_hi - v_lo) / 2.0 - TYPED_MARGIN_KMH)
    if jet < 0:
        ranges = ", ".join(
            f"{c} {p.v_min_ms * 3.6:.0f}-{p.v_max_ms * 3.6:.0f}"
            for c, p in zip(codes, ps, strict=True)
        )
        raise GeneratorError(
            f"--types {','.join(codes)}: no common speed over {lo_km:g}-{hi_km:g} km "
            f"(TAS km/h: {ranges}); narrow --alt-km or mix other types"
        )
    speed = round((v_lo + v_hi) / 2.0, 1)
    jet = math.floor(jet * 10.0) / 10.0
    return dataclasses.replace(spec, types=codes, speed_kmh=speed, jet_speed_kmh=jet)


def default_merge_gap_s(speed_kmh: float) -> float:
    """The merge gap [s] when none is given: DEFAULT_TRAIL_M at the ground speed, rounded up to
    0.1 s (60 s at 780 km/h; 80.3 s at the 583.2 km/h of A320,B738 over 2-5 km)."""
    return math.ceil(round(DEFAULT_TRAIL_M / (speed_kmh / 3.6) * 10.0, 6)) / 10.0


def _aircraft(aid: str, wps: list, spec: TrafficSpec, params: str | None = None) -> dict:
    """A scenario aircraft flying ``wps`` at constant nominal speed from t = 0 (``params``:
    that of ``aid``, unless given)."""
    v = spec.speed_kmh
    d = [0.0]
    for a, b in zip(wps[:-1], wps[1:], strict=True):
        d.append(d[-1] + float(np.hypot(b[0] - a[0], b[1] - a[1])))
    t = [round(di / v * 3600.0, 1) for di in d]
    h = np.arctan2(wps[1][1] - wps[0][1], wps[1][0] - wps[0][0])
    vx, vy = v * np.cos(h), v * np.sin(h)
    return {
        "id": aid,
        "model": "complex",
        "params": params_of(aid, spec) if params is None else params,
        "speed_kmh": v,
        "initial": {
            "x_km": round(wps[0][0], 3),
            "y_km": round(wps[0][1], 3),
            "z_km": round(wps[0][2], 3),
            "vx_kmh": round(float(vx), 3),
            "vy_kmh": round(float(vy), 3),
            "vz_kmh": 0.0,
            "velocity_frame": "ground",  # established on its reference at the start
        },
        "tws": [
            {"x_km": round(x, 3), "y_km": round(y, 3), "z_km": round(z, 3), "t_s": ti}
            for (x, y, z), ti in zip(wps, t, strict=True)
        ],
        "controller": {"Ts_s": 2.0, "horizon": 20, "program": "componentwise"},
    }


def _plan(doc: dict, ac: dict) -> Trajectory | None:
    """The planned reference of this aircraft's TWs (planned on a one-aircraft scenario, from
    the file's text), or None if the planner cannot fly them."""
    one = {**doc, "aircraft": [ac]}
    sc = parse_scenario(tomli_w.dumps(one), "<generated>")
    try:
        return plan_aircraft(sc.aircraft[0])
    except PlanError:
        return None


def levels_km(alt_km: tuple[float, float]) -> np.ndarray:
    """The flight levels of the altitude band [km], LEVEL_M apart from its bottom, to the
    metre (as the file writes them); at least one."""
    lo, hi = alt_km
    base = round(lo, 3)
    n = int(np.floor((hi - base) * 1e3 / LEVEL_M + 1e-9)) + 1
    return np.round(base + np.arange(max(n, 1)) * LEVEL_M / 1e3, 3)


def capacity(spec: TrafficSpec) -> int:
    """The most aircraft the box holds at once, CHECK_H_M (the separation minimum with the
    generator's margin) apart on every flight level: discs of that diameter in the densest
    (hexagonal) packing, 2 / (sqrt(3) s^2) per unit area, on each level. An upper bound: every
    generated aircraft is airborne from t = 0."""
    area = (spec.box_km * 1e3) ** 2
    per_level = 2.0 * area / (np.sqrt(3.0) * CHECK_H_M**2)
    return int(per_level) * len(levels_km(spec.alt_km))


# --------------------------------------------------------------------------------------------
# the separation check of the planned references


def _boxes(p: Array) -> tuple[Array, Array, Array, Array]:
    """Per chunk of CHUNK grid periods of positions p (..., CHUNK n + 1, 3): the centre
    (..., n, 2) and half-diagonal (..., n) of its horizontal bounding box, and its lowest and
    highest altitude (..., n). Between samples the motion is linear, so within the boxes."""
    n = (p.shape[-2] - 1) // CHUNK
    idx = np.arange(n)[:, None] * CHUNK + np.arange(CHUNK + 1)
    w = p[..., idx, :]
    lo, hi = w.min(axis=-2), w.max(axis=-2)
    centre = 0.5 * (lo[..., 0:2] + hi[..., 0:2])
    half = 0.5 * np.hypot(hi[..., 0] - lo[..., 0], hi[..., 1] - lo[..., 1])
    return centre, half, lo[..., 2], hi[..., 2]


def _blocked(
    acc: tuple[Array, Array, Array, Array, Array],
    q: Array,
    dz: Array,
    h_m: float = CHECK_H_M,
    v_m: float = CHECK_V_M,
) -> NDArray[np.bool_]:
    """For each vertical shift dz (O,) [m] of the positions q (grid, padded; (S, 3)): whether
    q so shifted comes within h_m horizontally and v_m vertically of one of the aircraft
    ``acc`` (their positions (n, S, 3), then their chunks' bounding boxes: centres,
    half-diagonals, lowest and highest altitudes) at some time. The candidates are the
    (aircraft, chunk) pairs whose bounding boxes come that near (vectorized over the aircraft),
    then every grid period of those chunks is solved exactly for the linear motion between
    samples (agents.detection.segment_los, as los_events)."""
    out = np.zeros(len(dz), dtype=bool)
    pos, centre, half, z_lo, z_hi = acc
    if not len(pos):
        return out
    cq, hq, lq, uq = _boxes(q)
    dist = np.hypot(centre[..., 0] - cq[:, 0], centre[..., 1] - cq[:, 1])
    j, c = np.nonzero(dist < h_m + half + hq)
    if not len(j):
        return out
    gap = np.maximum(z_lo[j, c, None] - (uq[c, None] + dz), (lq[c, None] + dz) - z_hi[j, c, None])
    r, o = np.nonzero(gap < v_m)
    if not len(r):
        return out
    j, c = j[r], c[r]
    seg = c[:, None] * CHUNK + np.arange(CHUNK + 1)  # the chunk's samples
    d = pos[j[:, None], seg] - q[seg]
    d[..., 2] -= dz[o, None]
    lo, _ = segment_los(d[:, :-1].reshape(-1, 3), d[:, 1:].reshape(-1, 3), h_m, v_m)
    hit = np.isfinite(lo).reshape(len(j), CHUNK).any(axis=1)
    out[np.unique(o[hit])] = True
    return out


class _Fleet:
    """The planned positions [m] of the accepted aircraft on the check's time grid (0 to the
    duration, CHECK_DT_S at most apart, padded to whole chunks with the last position) and
    their chunks' bounding boxes."""

    def __init__(self, capacity: int, duration_s: float) -> None:
        n_per = int(np.ceil(duration_s / CHECK_DT_S - 1e-9))
        self.t = np.linspace(0.0, duration_s, n_per + 1)
        self.n_samples = -(-n_per // CHUNK) * CHUNK + 1
        n_ch = (self.n_samples - 1) // CHUNK
        self.pos = np.empty((capacity, self.n_samples, 3))
        self.centre = np.empty((capacity, n_ch, 2))
        self.half = np.empty((capacity, n_ch))
        self.z_lo = np.empty((capacity, n_ch))
        self.z_hi = np.empty((capacity, n_ch))
        self.n = 0

    def _pad(self, p: Array) -> Array:
        pad = self.n_samples - len(p)
        return np.concatenate([p, np.repeat(p[-1:], pad, axis=0)]) if pad else p

    def sample(self, traj: Trajectory) -> Array:
        """The planned positions on the grid, padded."""
        return self._pad(traj.track(self.t)[0])

    def polyline(self, ac: dict) -> Array:
        """The positions on the grid of an aircraft flying straight from TW to TW, on time:
        near its plan (within POLYLINE_SLACK_M), for a screen before planning."""
        tws = ac["tws"]
        tt = np.array([w["t_s"] for w in tws])
        xyz = np.array([[w["x_km"], w["y_km"], w["z_km"]] for w in tws]) * 1e3
        return self._pad(np.stack([np.interp(self.t, tt, xyz[:, i]) for i in range(3)], 1))

    def add(self, p: Array) -> None:
        k = self.n
        self.pos[k] = p
        self.centre[k], self.half[k], self.z_lo[k], self.z_hi[k] = _boxes(p)
        self.n += 1

    def blocked(
        self, q: Array, dz: Array, h_m: float = CHECK_H_M, v_m: float = CHECK_V_M
    ) -> NDArray[np.bool_]:
        """_blocked against the accepted aircraft."""
        n = self.n
        acc = (self.pos[:n], self.centre[:n], self.half[:n], self.z_lo[:n], self.z_hi[:n])
        return _blocked(acc, q, dz, h_m, v_m)


def _apart(a: Array, b: Array) -> bool:
    """Positions a, b (3,) [m] are separated (with the margin)."""
    d = b - a
    return bool(np.hypot(d[0], d[1]) >= CHECK_H_M or abs(d[2]) >= CHECK_V_M)


@dataclass
class _Draw:
    """One draw: its aircraft (ids, waypoints (x, y, z) [km] on flight levels), and what is
    known of their plans before planning them."""

    aircraft: list[tuple[str, list]]
    _: KW_ONLY
    crossing: bool = False  # a designed crossing pair: their meeting is intended
    shift: bool = True  # may be moved up or down by whole flight levels
    # a track flow: the aircraft as the file holds them, and their plans' positions on the
    # grid, known without planning: its track's, translated (the planner depends on the
    # differences of the TWs only: a translated plan is the plan of the translated TWs)
    made: list[dict] | None = None
    planned: list[Array] | None = None


def _place(
    rng: np.random.Generator,
    fleet: _Fleet,
    doc: dict,
    spec: TrafficSpec,
    levels: np.ndarray,
    d: _Draw,
) -> tuple[list[dict] | None, bool]:
    """The aircraft of a draw (as the file holds them) if they plan and are separated, from
    the accepted aircraft and from each other (a crossing pair at t = 0 only: its meeting is
    designed), on their flight levels or moved by whole levels (the drawn ones first, then the
    others in a random order); their planned positions are then accepted. Also whether the
    draw was planned: before planning, the levels where the TW polylines come within the
    minima less POLYLINE_SLACK_M of an accepted plan are ruled out (the plans would be too),
    and a draw with no level left is refused."""
    shifts = np.zeros(1, dtype=int)
    if d.shift:  # the whole levels that keep every waypoint within the levels
        z = [w[2] for _, wps in d.aircraft for w in wps]
        step = LEVEL_M / 1e3
        lo = int(np.ceil((levels[0] - min(z)) / step - 1e-6))
        hi = int(np.floor((levels[-1] - max(z)) / step + 1e-6))
        every = np.arange(lo, hi + 1)
        shifts = np.concatenate([shifts, rng.permutation(every[every != 0])]).astype(int)
    dz = shifts * LEVEL_M
    samples = d.planned
    if samples is None:
        acs = [_aircraft(aid, wps, spec) for aid, wps in d.aircraft]
        bad = np.zeros(len(shifts), dtype=bool)
        for ac in acs:
            g = fleet.polyline(ac)
            bad |= fleet.blocked(
                g, dz, CHECK_H_M - POLYLINE_SLACK_M[0], CHECK_V_M - POLYLINE_SLACK_M[1]
            )
        if bad.all():
            return None, False
        shifts, dz = shifts[~bad], dz[~bad]
        samples = []
        for ac in acs:
            traj = _plan(doc, ac)
            if traj is None:
                return None, True
            samples.append(fleet.sample(traj))
    if len(samples) == 2:  # the pair's own separation: shifted together, it does not change
        a, b = samples
        if d.crossing:
            if not _apart(a[0], b[0]):
                return None, True
        elif _blocked(tuple(x[None] for x in (b, *_boxes(b))), a, np.zeros(1))[0]:
            return None, True
    bad = np.zeros(len(shifts), dtype=bool)
    for q in samples:
        bad |= fleet.blocked(q, dz)
    free = np.flatnonzero(~bad)
    if not len(free):
        return None, d.planned is None
    k = int(shifts[free[0]])
    out = []
    for (aid, wps), q in zip(d.aircraft, samples, strict=True):
        moved = [(x, y, round(z + k * LEVEL_M / 1e3, 3)) for x, y, z in wps]
        out.append(_aircraft(aid, moved, spec))
        fleet.add(q + np.array([0.0, 0.0, k * LEVEL_M]))
    if d.made is not None:
        out = d.made
    return out, d.planned is None


@dataclass
class _Track:
    """A flight level's track: the route its track flows fly (an aircraft from the origin, its
    plan's positions on the grid [m]) and the offsets [km] not yet tried, a lattice
    TRACK_SPACING_M apart (in the order to try them)."""

    ac: dict
    samples: Array
    sites: list[tuple[float, float]]

    def flown(self, aid: str, ox: float, oy: float) -> dict:
        """The track flown by ``aid`` moved by (ox, oy) [km]: the same TW times and velocity."""
        ac = {**self.ac, "id": aid, "initial": dict(self.ac["initial"])}
        ac["initial"]["x_km"] = round(ac["initial"]["x_km"] + ox, 3)
        ac["initial"]["y_km"] = round(ac["initial"]["y_km"] + oy, 3)
        ac["tws"] = [
            {**w, "x_km": round(w["x_km"] + ox, 3), "y_km": round(w["y_km"] + oy, 3)}
            for w in self.ac["tws"]
        ]
        return ac


def _lattice(
    rng: np.random.Generator, lo: np.ndarray, hi: np.ndarray, spacing_km: float
) -> list[tuple[float, float]]:
    """The points [km] (to the metre) of a hexagonal lattice of the spacing, randomly turned
    and shifted, inside the rectangle lo..hi, in a random order."""
    turn = rng.uniform(0.0, np.pi / 3)
    phase = rng.uniform(0.0, 1.0, 2)
    a = spacing_km * np.array([[1.0, 0.0], [0.5, np.sqrt(3.0) / 2]])
    rot = np.array([[np.cos(turn), -np.sin(turn)], [np.sin(turn), np.cos(turn)]])
    a = a @ rot.T
    centre = 0.5 * (lo + hi)
    m = int(np.ceil(np.hypot(*(hi - lo)) / spacing_km)) + 2
    ij = np.stack(np.meshgrid(np.arange(-m, m + 1), np.arange(-m, m + 1)), -1).reshape(-1, 2)
    pts = np.round(centre + (ij + phase) @ a, 3)
    pts = pts[np.all((pts >= lo) & (pts <= hi), axis=1)]
    return [(float(x), float(y)) for x, y in pts[rng.permutation(len(pts))]]


def generate(spec: TrafficSpec, progress: Callable[[int], None] | None = None) -> str:
    """The scenario file's text (TOML, keys the loader accepts); ``progress(n)`` is called as
    each n more aircraft are drawn (planned, and checked to be separated)."""
    k = spec.aircraft
    if k < 1:
        raise GeneratorError(f"--aircraft must be >= 1, got {k}")
    if spec.types:
        spec = typed_speed(spec)
    if spec.merge_gap_s is None:
        spec = dataclasses.replace(spec, merge_gap_s=default_merge_gap_s(spec.speed_kmh))
    if 2 * (spec.crossings + spec.merges) > k:
        raise GeneratorError(
            f"{spec.crossings} crossings and {spec.merges} merges need "
            f"{2 * (spec.crossings + spec.merges)} aircraft, got {k}"
        )
    if spec.box_km < 100:
        raise GeneratorError(f"--box-km must be >= 100 km, got {spec.box_km:g}")
    if not 120.0 <= spec.duration_s <= 7200.0:
        raise GeneratorError(f"--duration-s must be in [120, 7200] s, got {spec.duration_s:g}")
    lo, hi = spec.alt_km
    if not 1.0 <= lo <= hi <= 12.0:
        raise GeneratorError(f"--alt-km must satisfy 1 <= low <= high <= 12, got {lo:g},{hi:g}")
    # a merging pair converges from up to 60 deg: the trailing aircraft is the gap behind at
    # the merge point, and at the closest cos(30 deg) of it as the leader flies on
    gap_m = spec.merge_gap_s * spec.speed_kmh / 3.6
    if spec.merges and gap_m * np.cos(np.radians(30.0)) < CHECK_H_M:
        least = CHECK_H_M / np.cos(np.radians(30.0)) / (spec.speed_kmh / 3.6)
        raise GeneratorError(
            f"--merge-gap-s {spec.merge_gap_s:g}: a merging pair {gap_m / 1e3:.1f} km in trail "
            f"comes within {CHECK_H_M / M_PER_NM:g} NM (5 NM and the generator's margin) as it "
            f"converges; use >= {np.ceil(least):.0f} s"
        )
    cap = capacity(spec)
    levels = levels_km(spec.alt_km)
    n_lev = len(levels)
    if k > cap:
        raise GeneratorError(
            f"--aircraft {k}: a {spec.box_km:g} km box with {n_lev} flight levels "
            f"({lo:g}-{hi:g} km, {LEVEL_M:g} m apart) holds at most {cap} aircraft "
            f"{CHECK_H_M / M_PER_NM:g} NM apart (5 NM and the generator's margin); "
            f"widen --box-km or --alt-km, or ask for fewer"
        )
    rng = stream(spec.seed, "scenario-generator")
    name = spec.name or f"traffic-{k}-seed{spec.seed}"
    doc: dict = {
        "scenario": {
            "name": name,
            "seed": int(spec.seed),
            "duration_s": float(spec.duration_s),
            "origin": dict(zip(("lat_deg", "lon_deg", "alt_m"), spec.origin, strict=True)),
        },
        # the jet capped at 90 km/h: the plans' 780 km/h ground speed stays within
        # Vmin..Vmax (650..910 km/h TAS) in any head- or tailwind
        "wind": {"preset": "thesis", "jet_speed_kmh": spec.jet_speed_kmh},
        "world": {"hold": "linearized"},
        "aircraft": [],
    }
    half = spec.box_km / 2
    fleet = _Fleet(k, spec.duration_s)
    acs: list[dict] = []

    def fail(what: str, why: str) -> GeneratorError:
        return GeneratorError(
            f"no feasible, separated routes found for {what} (aircraft {len(acs) + 1} of "
            f"{k}; {why}): widen --box-km ({spec.box_km:g}) or --alt-km, or ask for fewer "
            f"aircraft"
        )

    def draw(make: Callable[[], _Draw | None], tries: int) -> tuple[list[dict] | None, int]:
        """The first draw of ``make`` that is feasible and separated, and the draws made; None
        after ``tries`` planned draws (or GEOMETRY_TRIES times as many in all: outside the
        box, or refused before planning)."""
        planned = 0
        for n_draws in range(1, GEOMETRY_TRIES * tries + 1):
            d = make()
            if d is None:
                continue  # outside the box: drawn again, nothing planned
            out, was_planned = _place(rng, fleet, doc, spec, levels, d)
            if out is not None:
                return out, n_draws
            planned += was_planned
            if planned >= tries:
                break
        return None, n_draws

    total = spec.speed_kmh * spec.duration_s / 3600.0
    n = 0
    for _ in range(spec.crossings):

        def crossing(n: int = n) -> _Draw | None:
            p = rng.uniform(-0.25 * half, 0.25 * half, 2)
            h1 = rng.uniform(0, 2 * np.pi)
            h2 = h1 + np.radians(rng.uniform(60, 120)) * rng.choice([-1, 1])
            s_p = rng.uniform(0.3, 0.6) * total  # both reach p after s_p: at the same time
            lev = int(rng.integers(n_lev))
            out = []
            for j, h in enumerate((h1, h2)):
                wps = _route(rng, spec, p, h, s_p, int(rng.integers(4, 9)), lev, levels)
                if not _inside(wps, spec):
                    return None
                out.append((f"AC{n + j + 1}", wps))
            return _Draw(out, crossing=True)

        got, draws = draw(crossing, DESIGNED_TRIES)
        if got is None:
            raise fail("a designed crossing", f"{draws} draws")
        acs += got
        n += 2
        if progress is not None:
            progress(2)
    for _ in range(spec.merges):

        def merge(n: int = n) -> _Draw | None:
            p = rng.uniform(-0.25 * half, 0.25 * half, 2)
            h = rng.uniform(0, 2 * np.pi)
            split = np.radians(rng.uniform(30, 60))
            lev = int(rng.integers(n_lev))
            z = float(levels[lev])
            s_p = rng.uniform(0.3, 0.5) * total
            gap = spec.merge_gap_s * spec.speed_kmh / 3600.0
            lead = _route(rng, spec, p, h, s_p, int(rng.integers(5, 9)), lev, levels)
            i_p = next(i for i, w in enumerate(lead) if np.hypot(w[0] - p[0], w[1] - p[1]) < 1e-6)
            common = lead[i_p:]
            hin = h + split  # the trailing aircraft comes in from the side, gap further back
            start = p - (s_p + gap) * _unit(hin)
            before = [(*(start + f * (s_p + gap) * _unit(hin)), z) for f in (0.0, 0.5)]
            trail = _cut([*before, *common], total)
            if not (_inside(lead, spec) and _inside(trail, spec)) or len(trail) < 4:
                return None
            return _Draw([(f"AC{n + 1}", lead), (f"AC{n + 2}", trail)])

        got, draws = draw(merge, DESIGNED_TRIES)
        if got is None:
            raise fail("a merging pair", f"{draws} draws")
        acs += got
        n += 2
        if progress is not None:
            progress(2)

    def random_flow(n: int) -> _Draw | None:
        side = rng.uniform(0, 2 * np.pi)
        h = side + np.pi + np.radians(rng.uniform(-35, 35))
        s_p = 0.25 * total
        start = 0.8 * half * _unit(side)
        wps = _route(
            rng,
            spec,
            start + s_p * _unit(h),
            h,
            s_p,
            int(rng.integers(4, 9)),
            int(rng.integers(n_lev)),
            levels,
        )
        return _Draw([(f"AC{n + 1}", wps)]) if _inside(wps, spec) else None

    tracks: dict[tuple[int, str], _Track] = {}

    def new_track(lev: int, params: str) -> _Track:
        """Level lev's track: of TRACK_CANDIDATES routes drawn from the origin (no level
        steps) that fit in the box, the one with the most room to be moved around in it that
        plans, and the lattice of the offsets that keep it in the box."""
        s_p = 0.25 * total
        spacing_km = TRACK_SPACING_M / 1e3
        found = []
        for _ in range(GEOMETRY_TRIES * DESIGNED_TRIES):
            h = rng.uniform(0, 2 * np.pi)
            n_tws = int(rng.integers(4, 9))
            wps = _route(rng, spec, s_p * _unit(h), h, s_p, n_tws, lev, levels, steps=False)
            wps = [(round(x, 3), round(y, 3), z) for x, y, z in wps]
            xy = np.array([w[0:2] for w in wps])
            o_lo, o_hi = -half - xy.min(axis=0), half - xy.max(axis=0)
            if np.all(o_hi - o_lo >= spacing_km):
                found.append((float(np.prod(o_hi - o_lo)), wps, o_lo, o_hi))
                if len(found) == TRACK_CANDIDATES:
                    break
        for _, wps, o_lo, o_hi in sorted(found, key=lambda f: -f[0]):
            ac = _aircraft("track", wps, spec, params)
            traj = _plan(doc, ac)
            if traj is not None:
                return _Track(ac, fleet.sample(traj), _lattice(rng, o_lo, o_hi, spacing_km))
        raise fail(f"the track of flight level {levels[lev]:g} km", f"{len(found)} fit the box")

    def track_flow(n: int) -> tuple[list[dict] | None, int]:
        """A random flow on a flight level's track, at the next offset of its lattice (on a
        random level with offsets left), and the offsets tried; None when every level's
        lattice is used up."""
        tried = 0
        params = params_of(f"AC{n + 1}", spec)
        while True:
            open_ = [
                lev
                for lev in range(n_lev)
                if (lev, params) not in tracks or tracks[lev, params].sites
            ]
            if not open_:
                return None, tried
            lev = open_[int(rng.integers(len(open_)))]
            if (lev, params) not in tracks:
                tracks[lev, params] = new_track(lev, params)
            tr = tracks[lev, params]
            if not tr.sites:
                continue
            ox, oy = tr.sites.pop()
            tried += 1
            ac = tr.flown(f"AC{n + 1}", ox, oy)
            wps = [(w["x_km"], w["y_km"], w["z_km"]) for w in ac["tws"]]
            planned = tr.samples + np.array([ox * 1e3, oy * 1e3, 0.0])
            d = _Draw([(ac["id"], wps)], shift=False, made=[ac], planned=[planned])
            out, _ = _place(rng, fleet, doc, spec, levels, d)
            if out is not None:
                return out, tried

    # random flows on random headings, stepping between levels, while the airspace is sparse;
    # beyond that (or when one finds no separated route) on their levels' tracks
    n_free = int(FREE_DENSITY * n_lev * spec.box_km**2 / 1e4)
    while n < k:
        got = draw(lambda n=n: random_flow(n), FREE_TRIES)[0] if n < n_free else None
        if got is None:
            got, tried = track_flow(n)
            if got is None:
                raise fail("a random flow", f"every flight level's track full, {tried} more tried")
        acs += got
        n += 1
        if progress is not None:
            progress(1)
    doc["aircraft"] = acs
    doc["scenario"]["duration_s"] = float(spec.duration_s)
    typed = f" --types {','.join(spec.types)}" if spec.types else ""
    header = (
        f"# {name}: generated by `fleet scenario new --aircraft {k} --seed {spec.seed}{typed}` "
        f"(fleet/scenario/traffic.py)\n"
        f"# airspace box {spec.box_km:g} km square, {lo:g}-{hi:g} km, flight levels "
        f"{LEVEL_M:g} m apart; {spec.crossings} designed crossing(s) (AC1..AC"
        f"{2 * spec.crossings}: same point, altitude and time, the only planned losses of "
        f"separation), {spec.merges} merge(s) ({spec.merge_gap_s:g} s in trail), the rest "
        f"random flows\n"
    )
    if spec.types:
        header += (
            f"# OpenAP types {', '.join(spec.types)} (AC n the n-th, cyclically); ground speed "
            f"{spec.speed_kmh:g} km/h and jet {spec.jet_speed_kmh:g} km/h, within every type's "
            f"Vmin..Vmax over the band\n"
        )
    text = header + tomli_w.dumps(doc)
    parse_scenario(text, "<generated>")  # the file it writes loads
    return text


__all__ = [
    "GeneratorError",
    "TrafficSpec",
    "default_merge_gap_s",
    "generate",
    "params_of",
    "typed_speed",
]
