"""Recorded traffic -> a scenario (`fleet scenario from-tracks`): Target Windows placed along
each recorded flight, at its recorded positions and times.

Input: the table of fleet.scenario.track_files (one row a point: Unix time, icao24, callsign,
WGS84 latitude/longitude, altitude [ft], ground speed [kt], track [deg], vertical rate
[ft/min]). A flight is the points of one (icao24, callsign) pair, in time order (a row with no
callsign takes its icao24's, if it has one only); rows with an empty numeric cell are no
points, and a repeated time keeps its first point.

Positions go to the scenario's flat-earth ENU frame as comms.geodetic maps them (latitude and
longitude on the origin's tangent plane, z = altitude above the origin's level). Velocities:
ground speed along the track, the track measured from the local north at the point (its
direction in the tangent plane, found by pymap3d), and the vertical rate.

TWs (Chapter 4, Sec. 4.2): at the flight's first point and then every ``tw_every_s`` of its
recorded time, plus its last point (which replaces the grid's last TW if less than half a
spacing after it). A TW time between two recorded points is placed on the cubic Hermite
curve through the two points with their recorded velocities (scipy's CubicHermiteSpline, per
axis); a time on a point takes the point. TW tolerances are the file defaults.

One common time base: the lockstep of fleet run flies every aircraft from one start time, so
t = 0 is one recorded time T0 for all flights (written, in UTC, in the file's header). Each
flight starts at its recorded position and velocity at T0 (on the Hermite curve between two
points, its derivative the velocity) and its TWs are at its recorded times minus T0, from T0 on:
the relative timing between flights is the recorded one. T0 is ``start_utc`` if given, else the
time that puts the most flights in the air over [T0, T0 + tw_every_s]: a sweep over the first
times of the flights that pass the recorded checks below, ties to the earliest. A flight not
airborne at T0 (it starts after T0, or ends before T0 + tw_every_s) is left out. Its nominal
speed is the mean of its 3-D speeds from T0 on.

A flight is left out, with a one-line reason, when it cannot be flown:

* fewer than 2 points;
* altitudes outside the scenario's [ALT_MIN_M, ALT_MAX_M] (0..15 km, 0..49 213 ft);
* a gap: no point for longer than MAX_GAP_S;
* an implausible jump: between two consecutive points a horizontal speed above MAX_SPEED_KT
  or a vertical one above MAX_VERTICAL_FTMIN, far beyond any airliner (Mach 0.92 at the
  tropopause with a 200 kt jet-stream tailwind is ~730 kt over the ground; an airliner's
  emergency descent ~6000-8000 ft/min);
* no type in the ``types_from`` column (with types);
* not a valid scenario aircraft: its scenario entry does not load (e.g. a type OpenAP does
  not know), the loader's key and reason;
* not airborne at the common start T0 (above);
* no feasible plan: the Chapter 4 planner raises PlanError for its TWs
  (agents.trajectory.planner), with the type's limits;
* not valid in the written scenario: its recorded ground velocity minus the truth wind of the
  scenario as written (fleet.world.plant.initial_states, the check of ``fleet run``) is not a
  TAS or path angle the type can fly. The wind depends on every written aircraft (its grid
  covers them), so the check is repeated on the remaining aircraft until all pass: the written
  file is the one checked.
"""

from __future__ import annotations

import datetime as dt
import math
import re
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pandas as pd
import tomli_w
from numpy.typing import NDArray
from scipy.interpolate import CubicHermiteSpline

from agents.trajectory import PlanError
from agents.units import M_PER_FT, MS_PER_FTMIN, MS_PER_KMH, MS_PER_KT
from comms.geodetic import geodetic_to_enu
from fleet.scenario.files import ALT_MAX_M, ALT_MIN_M, ScenarioError, parse_scenario
from fleet.scenario.planning import plan_aircraft
from fleet.scenario.track_files import NUMERIC

Array = NDArray[np.float64]

MAX_GAP_S = 60.0  # longest time without a point in a flight
MAX_SPEED_KT = 800.0  # horizontal speed between consecutive points beyond any airliner
MAX_VERTICAL_FTMIN = 15_000.0  # vertical speed between consecutive points beyond any airliner
DEFAULT_TW_EVERY_S = 300.0
DEFAULT_PARAMS = "thesis-sim2"  # the thesis' complex-model aircraft (Sec. 5.5.2)
NORTH_STEP_DEG = 1e-4  # the latitude step that finds the local north in the tangent plane
# the generator's settings (fleet.scenario.traffic): the thesis wind with a 90 km/h jet,
# the component-wise MPC at Ts = 2 s, M = 20, the linearized hold
WIND = {"preset": "thesis", "jet_speed_kmh": 90.0}
WORLD = {"hold": "linearized"}
CONTROLLER = {"Ts_s": 2.0, "horizon": 20, "program": "componentwise"}


class TracksError(ValueError):
    """Tracks that make no scenario (none of the flights can be flown, a bad spacing);
    ``rejected``: the flights left out, with their reasons."""

    def __init__(self, message: str, rejected: list[Rejected] | None = None) -> None:
        super().__init__(message)
        self.rejected: list[Rejected] = list(rejected or [])


@dataclass(frozen=True)
class TracksSpec:
    """How to turn a track table into a scenario. ``origin``: (lat, lon) [deg] of the ENU
    origin (None: the centre of the table's latitude/longitude box), at altitude 0 (mean sea
    level: altitudes are taken as heights above it). ``types_from``: the table holds each
    flight's ICAO type code (the reader's ``type`` column): params = "openap:<TYPE>"."""

    source: str
    tw_every_s: float = DEFAULT_TW_EVERY_S
    origin: tuple[float, float] | None = None
    types_from: str | None = None
    name: str = ""
    start_utc: float | None = None  # the common start T0 [Unix s] (None: the sweep's)
    out: str = ""  # the --out file (the header's command line)


@dataclass(frozen=True)
class Rejected:
    """A flight left out: its label (icao24/callsign) and the reason, one line."""

    flight: str
    reason: str

    def __str__(self) -> str:
        return f"flight {self.flight}: {self.reason}"


@dataclass(frozen=True)
class Converted:
    """The scenario file's text, the ids written and the flights left out."""

    text: str
    written: list[str]
    rejected: list[Rejected]


@dataclass(frozen=True)
class Flight:
    """One recorded flight in the ENU frame: times [s, Unix], positions [m] and velocities
    [m/s] (n, 3)."""

    icao24: str
    callsign: str
    t: Array
    pos: Array
    vel: Array
    type_code: str = ""

    @property
    def label(self) -> str:
        """icao24/callsign, on one line (a report's, a comment's)."""
        text = f"{self.icao24}/{self.callsign}" if self.callsign else self.icao24
        return " ".join(text.split())


def default_origin(table: pd.DataFrame) -> tuple[float, float]:
    """The centre of the latitude/longitude box of the table's points."""
    lat = table["latitude"].to_numpy(dtype=float)
    lon = table["longitude"].to_numpy(dtype=float)
    ok = ~(np.isnan(lat) | np.isnan(lon))
    if not ok.any():
        raise TracksError("no row has a latitude and a longitude")
    return (
        float(0.5 * (lat[ok].min() + lat[ok].max())),
        float(0.5 * (lon[ok].min() + lon[ok].max())),
    )


def enu_velocity(
    lat: Array, lon: Array, gs_ms: Array, track_rad: Array, vz_ms: Array, origin: tuple
) -> Array:
    """(n, 3) ENU velocities [m/s]: ``gs_ms`` along the track from the local north at each
    point, whose direction in the origin's tangent plane is that of a small step north (and
    east: the tangent-plane map is not conformal far from the origin)."""
    alt = np.zeros_like(lat)
    p = geodetic_to_enu(lat, lon, alt, origin)
    north = geodetic_to_enu(lat + NORTH_STEP_DEG, lon, alt, origin) - p
    east = geodetic_to_enu(lat, lon + NORTH_STEP_DEG, alt, origin) - p
    north /= np.linalg.norm(north, axis=1, keepdims=True)
    east /= np.linalg.norm(east, axis=1, keepdims=True)
    h = gs_ms[:, None] * (np.sin(track_rad)[:, None] * east + np.cos(track_rad)[:, None] * north)
    return np.column_stack([h[:, 0], h[:, 1], vz_ms])


def filled_callsigns(table: pd.DataFrame) -> pd.Series:
    """The callsign column, an empty cell taking the callsign of its icao24 when that aircraft
    has exactly one (receivers miss the identification message now and then)."""
    call = table["callsign"].astype(object)
    named = call != ""
    ones = (
        pd.DataFrame({"icao24": table["icao24"][named], "callsign": call[named]})
        .drop_duplicates()
        .groupby("icao24")["callsign"]
    )
    only = ones.first()[ones.size() == 1]
    fill = table["icao24"].map(only)
    return call.where(named | fill.isna(), fill)


def _flight_keys(table: pd.DataFrame) -> pd.MultiIndex:
    """Each row's flight: (icao24, callsign), an empty callsign filled by
    :func:`filled_callsigns`."""
    return pd.MultiIndex.from_arrays([table["icao24"], filled_callsigns(table)])


def flight_count(table: pd.DataFrame) -> int:
    """How many flights :func:`flights` finds in ``table``."""
    return len(_flight_keys(table).unique())


def flights(table: pd.DataFrame, origin: tuple[float, float, float]) -> list[Flight]:
    """The table's flights (one per (icao24, callsign), in order of first appearance; an empty
    callsign filled by :func:`filled_callsigns`), in the ENU frame of ``origin``: rows with an
    empty numeric cell dropped, in time order, a repeated time keeping its first point."""
    numeric = list(NUMERIC)
    # every flight, even with no point
    all_codes, uniques = pd.factorize(_flight_keys(table), sort=False)
    ok = table[numeric].notna().all(axis=1).to_numpy()
    t = table[ok]
    codes = all_codes[ok]
    lat = t["latitude"].to_numpy(dtype=float)
    lon = t["longitude"].to_numpy(dtype=float)
    alt = t["altitude"].to_numpy(dtype=float) * M_PER_FT
    pos = geodetic_to_enu(lat, lon, alt, origin)
    vel = enu_velocity(
        lat,
        lon,
        t["groundspeed"].to_numpy(dtype=float) * MS_PER_KT,
        np.radians(t["track"].to_numpy(dtype=float)),
        t["vertical_rate"].to_numpy(dtype=float) * MS_PER_FTMIN,
        origin,
    )
    times = t["timestamp"].to_numpy(dtype=float)
    types = t["type"].to_numpy() if "type" in t.columns else None
    order = np.lexsort((times, codes))  # by flight, then by time (stable)
    bounds = np.searchsorted(codes[order], np.arange(len(uniques) + 1))
    out = []
    for k, (icao, call) in enumerate(uniques):
        idx = order[bounds[k] : bounds[k + 1]]
        tk = times[idx]
        keep = np.diff(tk, prepend=-np.inf) > 0
        idx = idx[keep]
        code = ""
        if types is not None:
            given = [str(v) for v in types[idx] if str(v)]
            code = given[0] if given else ""
        out.append(Flight(str(icao), str(call), times[idx], pos[idx], vel[idx], code))
    return out


def problem(f: Flight) -> str | None:
    """Why the recorded flight cannot be flown (gaps, jumps, altitudes), or None."""
    if len(f.t) < 2:
        return f"{len(f.t)} point(s) with every value (need at least 2)"
    z = f.pos[:, 2]
    bad = (z < ALT_MIN_M) | (z > ALT_MAX_M)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        return (
            f"altitude {z[i] / M_PER_FT:.0f} ft at {utc(f.t[i])} outside the scenario's "
            f"[{ALT_MIN_M / M_PER_FT:.0f}, {ALT_MAX_M / M_PER_FT:.0f}] ft"
        )
    dt_s = np.diff(f.t)
    i = int(np.argmax(dt_s))
    if dt_s[i] > MAX_GAP_S:
        return f"gap: no point for {dt_s[i]:.0f} s after {utc(f.t[i])} (limit {MAX_GAP_S:g} s)"
    d = np.diff(f.pos, axis=0)
    h_kt = np.hypot(d[:, 0], d[:, 1]) / dt_s / MS_PER_KT
    v_fm = np.abs(d[:, 2]) / dt_s / MS_PER_FTMIN
    i = int(np.argmax(h_kt))
    if h_kt[i] > MAX_SPEED_KT:
        return (
            f"implausible jump: {h_kt[i]:.0f} kt over the ground between {utc(f.t[i])} and "
            f"{utc(f.t[i + 1])} (limit {MAX_SPEED_KT:g} kt)"
        )
    i = int(np.argmax(v_fm))
    if v_fm[i] > MAX_VERTICAL_FTMIN:
        return (
            f"implausible jump: {v_fm[i]:.0f} ft/min vertically between {utc(f.t[i])} and "
            f"{utc(f.t[i + 1])} (limit {MAX_VERTICAL_FTMIN:g} ft/min)"
        )
    return None


def utc(t: float) -> str:
    """Unix seconds as ISO 8601 UTC (to the millisecond where not whole)."""
    when = dt.datetime.fromtimestamp(t, tz=dt.UTC)
    spec = "seconds" if float(t).is_integer() else "milliseconds"
    return when.isoformat(timespec=spec).replace("+00:00", "Z")


def tw_times(t0: float, t1: float, every_s: float) -> Array:
    """TW times: t0, t0 + every_s, ... <= t1, and t1 (replacing the last grid time after t0 if
    it is less than every_s / 2 before t1; a grid time within 1 microsecond of t1 is t1)."""
    span = t1 - t0
    n = int(math.floor(span / every_s + 1e-9))
    rel = every_s * np.arange(n + 1)
    if n >= 1 and span - rel[-1] < 0.5 * every_s:
        rel[-1] = span
    elif span - rel[-1] > 1e-6:
        rel = np.append(rel, span)
    return t0 + rel


def common_start(fl: list[Flight], every_s: float) -> float:
    """T0 [Unix s]: of the flights' first times, the one with the most flights airborne over
    [T0, T0 + every_s] (first time <= T0, last time >= T0 + every_s); ties: the earliest."""
    first = np.array([f.t[0] for f in fl], dtype=float)
    last = np.array([f.t[-1] for f in fl], dtype=float)
    cands = np.unique(first)  # sorted: argmax takes the earliest of a tie
    n = [int(np.count_nonzero((first <= c) & (last >= c + every_s))) for c in cands]
    return float(cands[int(np.argmax(n))])


def airborne(f: Flight, t0: float, every_s: float) -> bool:
    """The flight is in the air over [t0, t0 + every_s] (to a microsecond)."""
    return bool(f.t[0] <= t0 + 1e-6 and f.t[-1] >= t0 + every_s - 1e-6)


def _hermite(f: Flight) -> CubicHermiteSpline:
    """The cubic Hermite curve through the flight's points with their recorded velocities."""
    return CubicHermiteSpline(f.t, f.pos, f.vel, axis=0)


def _recorded_at(f: Flight, times: Array, values: Array, recorded: Array) -> Array:
    """``values`` at ``times``, with the recorded ones where a time is a recorded time."""
    k = np.searchsorted(f.t, times)
    on = (k < len(f.t)) & (f.t[np.minimum(k, len(f.t) - 1)] == times)
    values[on] = recorded[k[on]]
    return values


def velocities_at(f: Flight, times: Array, curve: CubicHermiteSpline | None = None) -> Array:
    """Velocities (n, 3) [m/s] at ``times``: the recorded velocity at a recorded time, else the
    derivative of the cubic Hermite curve of :func:`positions_at` (``curve``: it, if made)."""
    curve = _hermite(f) if curve is None else curve
    return _recorded_at(f, times, curve.derivative()(times), f.vel)


def positions_at(f: Flight, times: Array, curve: CubicHermiteSpline | None = None) -> Array:
    """Positions (n, 3) [m] at ``times``: the recorded point at a recorded time, else the cubic
    Hermite curve through the neighbouring points with their velocities (``curve``: it)."""
    curve = _hermite(f) if curve is None else curve
    return _recorded_at(f, times, curve(times), f.pos)


_ID = re.compile(r"[^A-Za-z0-9_.\-]")


def _ids(fl: list[Flight]) -> list[str]:
    """Aircraft ids: the callsign (or the icao24 without one), characters a scenario id cannot
    hold as '_'; a callsign flown by several icao24 gets '-<icao24>'."""
    base = [_ID.sub("_", f.callsign or f.icao24) for f in fl]
    counts: dict[str, int] = {}
    for b in base:
        counts[b] = counts.get(b, 0) + 1
    out = []
    seen: set[str] = set()
    for f, b in zip(fl, base, strict=True):
        aid = b if counts[b] == 1 else f"{b}-{_ID.sub('_', f.icao24)}"
        n = 2
        while aid in seen:  # the same callsign and icao24 after sanitizing: numbered
            aid = f"{b}-{n}"
            n += 1
        seen.add(aid)
        out.append(aid)
    return out


def aircraft_entry(
    aid: str, f: Flight, every_s: float, params: str = DEFAULT_PARAMS, t0: float | None = None
) -> dict:
    """The scenario's [[aircraft]] table of one flight (units of the file: km, km/h, s), t = 0
    at the recorded time ``t0`` (None: its first point; t0 within the flight): its initial
    state at t0, its TWs from t0 on at their recorded times minus t0."""
    t0 = float(f.t[0]) if t0 is None else float(t0)
    times = tw_times(t0, float(f.t[-1]), every_s)
    curve = _hermite(f)
    pos = positions_at(f, times, curve)
    vel0 = velocities_at(f, np.array([t0]), curve)[0]
    v0 = vel0 / MS_PER_KMH
    later = f.vel[f.t > t0]
    speeds = np.linalg.norm(np.vstack([vel0[None], later]), axis=1)
    speed = float(np.mean(speeds)) / MS_PER_KMH
    return {
        "id": aid,
        "model": "complex",
        "params": params,
        "speed_kmh": round(speed, 3),
        "initial": {
            "x_km": round(float(pos[0, 0]) / 1e3, 6),
            "y_km": round(float(pos[0, 1]) / 1e3, 6),
            "z_km": round(float(pos[0, 2]) / 1e3, 6),
            "vx_kmh": round(float(v0[0]), 3),
            "vy_kmh": round(float(v0[1]), 3),
            "vz_kmh": round(float(v0[2]), 3),
            "velocity_frame": "ground",  # recorded: established on its reference at the start
        },
        "tws": [
            {
                "x_km": round(float(p[0]) / 1e3, 6),
                "y_km": round(float(p[1]) / 1e3, 6),
                "z_km": round(float(p[2]) / 1e3, 6),
                "t_s": round(float(ti - t0), 3),
            }
            for p, ti in zip(pos, times, strict=True)
        ],
        "controller": dict(CONTROLLER),
    }


def _header_doc(spec: TracksSpec, origin: tuple[float, float, float]) -> dict:
    return {
        "scenario": {
            "name": spec.name or "tracks",
            "seed": 0,
            "duration_s": 0.0,
            "origin": dict(zip(("lat_deg", "lon_deg", "alt_m"), origin, strict=True)),
        },
        "wind": dict(WIND),
        "world": dict(WORLD),
        "aircraft": [],
    }


def _flyable(doc: dict, ac: dict) -> str | None:
    """Why the aircraft's entry cannot be flown (it does not load, or it cannot be planned)."""
    one = {**doc, "aircraft": [ac]}
    one["scenario"] = {**doc["scenario"], "duration_s": max(ac["tws"][-1]["t_s"], 1.0)}
    try:
        sc = parse_scenario(tomli_w.dumps(one), "<flight>")
        plan_aircraft(sc.aircraft[0])
    except ScenarioError as e:
        return f"not a valid scenario aircraft: {e.key.removeprefix('aircraft[0].')}: {e.reason}"
    except PlanError as e:
        return f"no feasible plan: {e}"
    return None


def _wind_problems(text: str) -> dict[int, str]:
    """Why aircraft of the scenario ``text`` cannot start in its truth wind (by index): the
    initial-state check of ``fleet run`` (fleet.world.plant.initial_states) on each."""
    from fleet.world.plant import InitialStateError, initial_states
    from fleet.world.wind.build import build_truth_wind

    sc = parse_scenario(text, "<from-tracks>")
    wind = build_truth_wind(sc)
    t0 = sc.aircraft[0].tws[0].t_s  # the lockstep's start (fleet.world.plant)
    out = {}
    for i, ac in enumerate(sc.aircraft):
        try:
            initial_states([ac], wind, t0)
        except InitialStateError as e:
            out[i] = (
                f"not valid in the written scenario's wind: {str(e).removeprefix('aircraft[0].')}"
            )
    return out


def _command(spec: TracksSpec) -> str:
    """The from-tracks command line of ``spec``, every option used."""
    parts = ["fleet scenario from-tracks", spec.source]
    if spec.out:
        parts += ["--out", spec.out]
    parts += ["--tw-every-s", f"{spec.tw_every_s:g}"]
    if spec.origin is not None:
        parts += ["--origin", f"{spec.origin[0]!r},{spec.origin[1]!r}"]
    if spec.types_from is not None:
        parts += ["--types-from", spec.types_from]
    if spec.start_utc is not None:
        parts += ["--start-utc", utc(spec.start_utc)]
    return " ".join(parts)


def _text(
    spec: TracksSpec, doc: dict, t0: float, n_flights: int, written: list[tuple[str, Flight]]
) -> str:
    lat0, lon0 = doc["scenario"]["origin"]["lat_deg"], doc["scenario"]["origin"]["lon_deg"]
    how = (
        "--start-utc"
        if spec.start_utc is not None
        else f"the most flights airborne over its first {spec.tw_every_s:g} s"
    )
    lines = [
        f"# {doc['scenario']['name']}: from `{_command(spec)}` (fleet/scenario/tracks.py)",
        f"# {len(written)} of {n_flights} recorded flights; origin {lat0:.6f}, {lon0:.6f} (ENU, "
        f"altitude above mean sea level); TWs every {spec.tw_every_s:g} s of recorded time",
        f"# t = 0 is the common start {utc(t0)} (UTC; {how}): every aircraft starts at its "
        "recorded state then, its TWs at their recorded times minus it",
        "# recorded start (UTC) of each aircraft:",
        *(f"#   {aid}: {f.label} {utc(float(f.t[0]))}" for aid, f in written),
    ]
    return "\n".join(lines) + "\n" + tomli_w.dumps(doc)


def scenario_from_tracks(
    table: pd.DataFrame, spec: TracksSpec, progress: Callable[[int], None] | None = None
) -> Converted:
    """The scenario of the flights of ``table`` (fleet.scenario.track_files.read_tracks) that
    can be flown, on one time base (t = 0 the common start T0), and the others with their
    reasons. Raises TracksError (with the flights left out) when none can. ``progress(1)`` is
    called as each flight is done."""
    if not spec.tw_every_s > 0:
        raise TracksError(f"--tw-every-s must be > 0, got {spec.tw_every_s:g}")
    every = spec.tw_every_s
    lat0, lon0 = spec.origin if spec.origin is not None else default_origin(table)
    origin = (lat0, lon0, 0.0)
    doc = _header_doc(spec, origin)
    fl = flights(table, origin)
    ids = _ids(fl)
    rejected: dict[int, Rejected] = {}
    cands: list[tuple[int, str, Flight, str]] = []
    for k, (aid, f) in enumerate(zip(ids, fl, strict=True)):
        why = problem(f)
        params = DEFAULT_PARAMS
        if why is None and spec.types_from is not None:
            if f.type_code:
                params = f"openap:{f.type_code.upper()}"
            else:
                why = f"no type in column {spec.types_from!r}"
        if why is None:
            cands.append((k, aid, f, params))
        else:
            rejected[k] = Rejected(f.label, why)
            if progress is not None:
                progress(1)
    if spec.start_utc is not None:
        t0 = float(spec.start_utc)
    elif cands:
        t0 = common_start([f for _, _, f, _ in cands], every)
    else:
        t0 = float("nan")
    kept: list[tuple[int, str, Flight, dict]] = []
    for k, aid, f, params in cands:
        if not airborne(f, t0, every):
            why = (
                f"not airborne at the common start {utc(t0)} (recorded {utc(float(f.t[0]))} to "
                f"{utc(float(f.t[-1]))}; needs {every:g} s from the start)"
            )
        else:
            ac = aircraft_entry(aid, f, every, params, t0)
            why = _flyable(doc, ac)
        if progress is not None:
            progress(1)
        if why is not None:
            rejected[k] = Rejected(f.label, why)
        else:
            kept.append((k, aid, f, ac))
    text = ""
    while kept:  # the written file's wind: each kept aircraft starts in it
        doc["aircraft"] = [ac for _, _, _, ac in kept]
        doc["scenario"]["duration_s"] = float(max(a["tws"][-1]["t_s"] for a in doc["aircraft"]))
        text = _text(spec, doc, t0, len(fl), [(aid, f) for _, aid, f, _ in kept])
        bad = _wind_problems(text)
        if not bad:
            break
        for i, why in bad.items():
            rejected[kept[i][0]] = Rejected(kept[i][2].label, why)
        kept = [c for i, c in enumerate(kept) if i not in bad]
    out_of = [rejected[k] for k in sorted(rejected)]  # in the flights' order
    if not kept:
        raise TracksError(f"none of the {len(fl)} flight(s) can be flown", out_of)
    # the file it writes loads: _wind_problems has just parsed and checked ``text``
    return Converted(text, [aid for _, aid, _, _ in kept], out_of)


__all__ = [
    "Converted",
    "Flight",
    "MAX_GAP_S",
    "MAX_SPEED_KT",
    "MAX_VERTICAL_FTMIN",
    "Rejected",
    "TracksError",
    "TracksSpec",
    "aircraft_entry",
    "airborne",
    "common_start",
    "default_origin",
    "filled_callsigns",
    "flight_count",
    "flights",
    "positions_at",
    "problem",
    "scenario_from_tracks",
    "tw_times",
    "velocities_at",
]
