"""Designed encounters: two or three aircraft planned to lose separation at one point and time,
the test bench of conflict resolution (avoidance "none", "mpc", "mvp").

Every aircraft flies the thesis' complex model (preset thesis-sim2) under the component-wise
MPC, on a straight route of two TWs (start at t = 0, end at t = 2 T_MEET), planned through
the meeting point P = (0, 0) at t = T_MEET: no TW lies at P, so a resolution can leave the
route there and come back before the last TW. Geometries (headings from east, CCW):

    head-on        AC1 east, AC2 west, same level
    crossing-90    AC1 east, AC2 north
    crossing-45    AC1 east, AC2 45 deg (north-east), converging
    overtaking     AC1 east at 700 km/h, AC2 behind it on the same track at 880 km/h
    converging-3   three aircraft from 0, 120 and 240 deg, same level
    climb-through  AC1 east, level; AC2 north, climbing 2 km through AC1's level at P
"""

from __future__ import annotations

import numpy as np
import tomli_w

from fleet.scenario.files import parse_scenario

ENCOUNTERS = ("head-on", "crossing-90", "crossing-45", "overtaking", "converging-3",
              "climb-through")  # fmt: skip
T_MEET_S = 300.0
LEVEL_KM = 9.0
SPEED_KMH = 780.0
JET_KMH = 60.0  # the thesis wind, its jet capped: every plan keeps within Vmin..Vmax
ROTATION_RAD = 0.3  # the whole geometry turned: no heading on an axis


def _flights(kind: str) -> list[tuple[float, float, float, float]]:
    """(heading [rad], speed [km/h], start altitude, end altitude [km]) per aircraft."""
    lv = LEVEL_KM
    if kind == "head-on":
        return [(0.0, SPEED_KMH, lv, lv), (np.pi, SPEED_KMH, lv, lv)]
    if kind == "crossing-90":
        return [(0.0, SPEED_KMH, lv, lv), (np.pi / 2, SPEED_KMH, lv, lv)]
    if kind == "crossing-45":
        return [(0.0, SPEED_KMH, lv, lv), (np.pi / 4, SPEED_KMH, lv, lv)]
    if kind == "overtaking":
        return [(0.0, 700.0, lv, lv), (0.0, 880.0, lv, lv)]
    if kind == "converging-3":
        return [(h, SPEED_KMH, lv, lv) for h in (0.0, 2 * np.pi / 3, 4 * np.pi / 3)]
    if kind == "climb-through":
        return [(0.0, SPEED_KMH, lv, lv), (np.pi / 2, SPEED_KMH, lv - 1.0, lv + 1.0)]
    raise ValueError(f"unknown encounter {kind!r} (known: {', '.join(ENCOUNTERS)})")


def encounter(kind: str, avoidance: str = "none", seed: int = 1) -> str:
    """The scenario file's text of one designed encounter, every aircraft with ``avoidance``."""
    acs = []
    for i, (h, v, z0, z1) in enumerate(_flights(kind)):
        d = v * T_MEET_S / 3600.0  # km to the meeting point
        h = h + ROTATION_RAD
        u = np.array([np.cos(h), np.sin(h)])
        a, b = -d * u, d * u
        vz = (z1 - z0) / (2 * T_MEET_S) * 3600.0
        acs.append({
            "id": f"AC{i + 1}", "model": "complex", "params": "thesis-sim2",
            "speed_kmh": v,
            "initial": {"x_km": round(float(a[0]), 3), "y_km": round(float(a[1]), 3),
                        "z_km": z0, "vx_kmh": round(float(v * u[0]), 3),
                        "vy_kmh": round(float(v * u[1]), 3), "vz_kmh": round(vz, 3),
                        "velocity_frame": "ground"},
            "tws": [
                {"x_km": round(float(a[0]), 3), "y_km": round(float(a[1]), 3), "z_km": z0,
                 "t_s": 0.0},
                {"x_km": round(float(b[0]), 3), "y_km": round(float(b[1]), 3), "z_km": z1,
                 "t_s": 2 * T_MEET_S},
            ],
            "controller": {"Ts_s": 2.0, "horizon": 20, "program": "componentwise",
                           "avoidance": avoidance},
        })  # fmt: skip
    doc = {
        "scenario": {"name": f"encounter-{kind}", "seed": int(seed),
                     "duration_s": 2 * T_MEET_S,
                     "origin": {"lat_deg": 45.46, "lon_deg": 9.19, "alt_m": 0.0}},
        "wind": {"preset": "thesis", "jet_speed_kmh": JET_KMH},
        "world": {"hold": "linearized"},
        "separation": {"h_nm": 5.0, "v_ft": 1000.0, "lookahead_s": 300.0},
        "aircraft": acs,
    }  # fmt: skip
    text = (f"# encounter-{kind}: a designed encounter (fleet/scenario/encounters.py), planned "
            f"to meet at (0, 0) at t = {T_MEET_S:g} s\n") + tomli_w.dumps(doc)  # fmt: skip
    parse_scenario(text, "<encounter>")
    return text


__all__ = ["ENCOUNTERS", "T_MEET_S", "encounter"]
