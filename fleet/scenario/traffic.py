"""A traffic scenario generator (`fleet scenario new`): crossing and merging flows inside an
airspace box, each aircraft with 4-8 Target Windows its planner can fly.

* ``crossings`` designed crossing points: two aircraft on headings 60-120 deg apart reach the
  same point, at the same altitude, at the same time: a loss of separation unless the
  controllers deviate (they do not: they track their references), so the separation analysis
  has something to find.
* ``merges`` merging pairs: two aircraft converge from 30-60 deg apart onto one point and fly
  the same route after it, ``merge_gap_s`` apart (in trail).
* The others: random crossing flows through the box, each on its own flight level.

Every aircraft starts at t = 0 on its TW 1, flies the thesis' complex model (preset
thesis-sim2) at ``speed_kmh`` under the component-wise MPC (Ts = 2 s, M = 20, N = 59). Each
route is checked with the planner; an infeasible one is drawn again.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import KW_ONLY, dataclass

import numpy as np
import tomli_w

from agents.trajectory import PlanError
from agents.units import M_PER_NM
from fleet.scenario.files import parse_scenario
from fleet.scenario.planning import plan_aircraft
from fleet.scenario.seeding import stream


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
    merge_gap_s: float = 60.0
    jet_speed_kmh: float = 90.0
    name: str = ""
    origin: tuple[float, float, float] = (45.46, 9.19, 0.0)


def _unit(h: float) -> np.ndarray:
    return np.array([np.cos(h), np.sin(h)])


def _route(
    rng: np.random.Generator,
    spec: TrafficSpec,
    point: np.ndarray,
    heading: float,
    s_point_km: float,
    n_tws: int,
    alt: float,
) -> list[tuple[float, float, float]]:
    """Waypoints (x, y, z) [km] of a route of total length V T (T = duration_s): straight on
    ``heading`` through ``point``, reached after ``s_point_km``, then legs with turns of at
    most 25 deg and altitude steps of at most 300 m. ``point`` is a waypoint."""
    total = spec.speed_kmh * spec.duration_s / 3600.0
    n_before = max(1, min(n_tws - 2, int(round((n_tws - 1) * s_point_km / total))))
    start = point - s_point_km * _unit(heading)
    wps = [
        (*(start + (s_point_km * j / n_before) * _unit(heading)), alt) for j in range(n_before + 1)
    ]
    n_after = n_tws - 1 - n_before
    leg = (total - s_point_km) / n_after
    h, p, z = heading, point.copy(), alt
    for _ in range(n_after):
        h += np.radians(rng.uniform(-25, 25))
        p = p + leg * _unit(h)
        z = float(np.clip(z + rng.choice([-0.3, 0.0, 0.0, 0.3]), *spec.alt_km))
        wps.append((*p, z))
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


def _aircraft(aid: str, wps: list, spec: TrafficSpec) -> dict:
    """A scenario aircraft flying ``wps`` at constant nominal speed from t = 0."""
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
        "params": "thesis-sim2",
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


def _feasible(doc: dict, ac: dict) -> bool:
    """The planner flies this aircraft's TWs (checked on a one-aircraft scenario)."""
    one = {**doc, "aircraft": [ac]}
    sc = parse_scenario(tomli_w.dumps(one), "<generated>")
    try:
        plan_aircraft(sc.aircraft[0])
    except PlanError:
        return False
    return True


LEVEL_M = 300.0  # flight levels ~1000 ft apart
SEPARATION_M = 5 * M_PER_NM  # the horizontal separation minimum


def levels_km(alt_km: tuple[float, float]) -> np.ndarray:
    """The flight levels of the altitude band [km], LEVEL_M apart."""
    lo, hi = alt_km
    return np.arange(lo, hi + 1e-9, LEVEL_M / 1e3)


def capacity(spec: TrafficSpec) -> int:
    """The most aircraft the box holds at once, SEPARATION_M apart on every flight level:
    discs of diameter SEPARATION_M in the densest (hexagonal) packing, 2 / (sqrt(3) s^2) per
    unit area, on each level. An upper bound: every generated aircraft is airborne from t = 0."""
    area = (spec.box_km * 1e3) ** 2
    per_level = 2.0 * area / (np.sqrt(3.0) * SEPARATION_M**2)
    return int(per_level) * len(levels_km(spec.alt_km))


def generate(spec: TrafficSpec, progress: Callable[[int], None] | None = None) -> str:
    """The scenario file's text (TOML, keys the loader accepts); ``progress(n)`` is called as
    each n more aircraft are drawn (and planned, to check that they are feasible)."""
    k = spec.aircraft
    if k < 1:
        raise GeneratorError(f"--aircraft must be >= 1, got {k}")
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
    cap = capacity(spec)
    if k > cap:
        n_lev = len(levels_km(spec.alt_km))
        raise GeneratorError(
            f"--aircraft {k}: a {spec.box_km:g} km box with {n_lev} flight levels "
            f"({lo:g}-{hi:g} km, {LEVEL_M:g} m apart) holds at most {cap} aircraft 5 NM apart; "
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
    levels = levels_km(spec.alt_km)
    acs: list[dict] = []

    def draw(make: callable, tries: int = 200) -> list[dict]:  # noqa: F821
        for _ in range(tries):
            out = make()
            if out is not None and all(_feasible(doc, a) for a in out):
                return out
        raise GeneratorError(
            f"no feasible routes found after {tries} draws: widen --box-km ({spec.box_km:g})"
        )

    total = spec.speed_kmh * spec.duration_s / 3600.0
    n = 0
    for _ in range(spec.crossings):

        def crossing(n: int = n) -> list[dict] | None:
            p = rng.uniform(-0.25 * half, 0.25 * half, 2)
            h1 = rng.uniform(0, 2 * np.pi)
            h2 = h1 + np.radians(rng.uniform(60, 120)) * rng.choice([-1, 1])
            s_p = rng.uniform(0.3, 0.6) * total  # both reach p after s_p: at the same time
            z = float(rng.choice(levels))
            out = []
            for j, h in enumerate((h1, h2)):
                wps = _route(rng, spec, p, h, s_p, int(rng.integers(4, 9)), z)
                if not _inside(wps, spec):
                    return None
                out.append(_aircraft(f"AC{n + j + 1}", wps, spec))
            return out

        acs += draw(crossing)
        n += 2
        if progress is not None:
            progress(2)
    for _ in range(spec.merges):

        def merge(n: int = n) -> list[dict] | None:
            p = rng.uniform(-0.25 * half, 0.25 * half, 2)
            h = rng.uniform(0, 2 * np.pi)
            split = np.radians(rng.uniform(30, 60))
            z = float(rng.choice(levels))
            s_p = rng.uniform(0.3, 0.5) * total
            gap = spec.merge_gap_s * spec.speed_kmh / 3600.0
            lead = _route(rng, spec, p, h, s_p, int(rng.integers(5, 9)), z)
            i_p = next(i for i, w in enumerate(lead) if np.hypot(w[0] - p[0], w[1] - p[1]) < 1e-6)
            common = lead[i_p:]
            hin = h + split  # the trailing aircraft comes in from the side, gap further back
            start = p - (s_p + gap) * _unit(hin)
            before = [(*(start + f * (s_p + gap) * _unit(hin)), z) for f in (0.0, 0.5)]
            trail = _cut([*before, *common], total)
            lead = [*lead[:i_p], *common]
            # the leader bends in onto the common route too
            if not (_inside(lead, spec) and _inside(trail, spec)) or len(trail) < 4:
                return None
            return [_aircraft(f"AC{n + 1}", lead, spec), _aircraft(f"AC{n + 2}", trail, spec)]

        acs += draw(merge)
        n += 2
        if progress is not None:
            progress(2)
    while n < k:

        def random_flow(n: int = n) -> list[dict] | None:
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
                float(rng.choice(levels)),
            )
            return [_aircraft(f"AC{n + 1}", wps, spec)] if _inside(wps, spec) else None

        acs += draw(random_flow)
        n += 1
        if progress is not None:
            progress(1)
    doc["aircraft"] = acs
    doc["scenario"]["duration_s"] = float(spec.duration_s)
    header = (
        f"# {name}: generated by `fleet scenario new --aircraft {k} --seed {spec.seed}` "
        f"(fleet/scenario/traffic_gen.py)\n"
        f"# airspace box {spec.box_km:g} km square, {lo:g}-{hi:g} km; {spec.crossings} designed "
        f"crossing(s) (AC1..AC{2 * spec.crossings}: same point, altitude and time), "
        f"{spec.merges} merge(s) ({spec.merge_gap_s:g} s in trail), the rest random flows\n"
    )
    text = header + tomli_w.dumps(doc)
    parse_scenario(text, "<generated>")  # the file it writes loads
    return text


__all__ = ["GeneratorError", "TrafficSpec", "generate"]
