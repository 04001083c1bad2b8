"""Tracking measures: the position error xi of Sec. 5.1, and the TW planes and their crossings
(TW compliance)."""

from __future__ import annotations

from dataclasses import KW_ONLY, dataclass

import numpy as np

from agents.mpc import rz
from agents.trajectory import Trajectory


def position_error(plan: Trajectory, t: np.ndarray, pos: np.ndarray) -> np.ndarray:
    """xi = Rz(psi_R)(p - p_R) (Sec. 5.1), (n, 3)."""
    ref = plan.reference(t)
    return xi_from_reference(ref["position"], ref["velocity"], pos)


def xi_from_reference(ref_pos: np.ndarray, ref_vel: np.ndarray, pos: np.ndarray) -> np.ndarray:
    psi_r = np.arctan2(ref_vel[:, 1], ref_vel[:, 0])
    return np.einsum("nab,nb->na", rz(psi_r), pos - ref_pos)


@dataclass(frozen=True)
class TWPlane:
    """The plane of TW ``index`` (1-based): through its centre, normal to the reference velocity
    there. Crossings count while the step lies between the midpoints to the neighbouring TW
    times [lo, hi]."""

    index: int
    t_s: float
    position: np.ndarray
    normal: np.ndarray
    _: KW_ONLY
    lo: float
    hi: float


def tw_planes(plan: Trajectory) -> list[TWPlane]:
    times = [tw.t_s for tw in plan.tws]
    vel = plan.reference(np.array(times))["velocity"]
    out = []
    for k, tw in enumerate(plan.tws, start=1):
        lo = 0.5 * (times[k - 2] + tw.t_s) if k > 1 else -np.inf
        hi = 0.5 * (times[k] + tw.t_s) if k < len(times) else np.inf
        n = vel[k - 1] / np.linalg.norm(vel[k - 1])
        out.append(TWPlane(k, float(tw.t_s), np.asarray(tw.position, float), n, lo=lo, hi=hi))
    return out


def tw_crossings(
    planes: list[TWPlane], k: int, t_a: float, p_a: np.ndarray, t_b: float, p_b: np.ndarray
) -> list[dict]:
    """The TW planes the segment p_a (at t_a, step k) -> p_b (at t_b) crosses from behind; at
    k = 0 a start on TW 1's plane (within 1 um) counts as its crossing."""
    out = []
    for pl in planes:
        sa, sb = float((p_a - pl.position) @ pl.normal), float((p_b - pl.position) @ pl.normal)
        on_start = k == 0 and pl.index == 1 and abs(sa) < 1e-6
        if not (on_start or (sa < 0 <= sb and t_a >= pl.lo and t_b <= pl.hi)):
            continue
        f = 0.0 if sb == sa else -sa / (sb - sa)
        d = p_a + f * (p_b - p_a) - pl.position
        lat = d - (d @ pl.normal) * pl.normal
        out.append(
            {
                "index": pl.index,
                "t_s": float(t_a + f * (t_b - t_a)),
                "time_error_s": float(t_a + f * (t_b - t_a) - pl.t_s),
                "lateral_miss_m": float(np.hypot(lat[0], lat[1])),
                "vertical_miss_m": float(abs(lat[2])),
            }
        )
    return out


def tw_compliance(crossings: list[dict]) -> list[dict]:
    """Per TW, the crossing nearest in time to the TW time (first among equals); TWs the run
    never crossed are left out. TW 1 crossed at the start is taken as is."""
    best: dict[int, dict] = {}
    for c in crossings:
        i = c["index"]
        if i not in best or abs(c["time_error_s"]) < abs(best[i]["time_error_s"]):
            best[i] = c
    keys = ("index", "time_error_s", "lateral_miss_m", "vertical_miss_m")
    return [{k: best[i][k] for k in keys} for i in sorted(best)]


__all__ = [
    "TWPlane",
    "position_error",
    "tw_compliance",
    "tw_crossings",
    "tw_planes",
    "xi_from_reference",
]
