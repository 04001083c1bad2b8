"""PNG of planned trajectories like thesis Fig. 4.3-4.8: x-y view, 3-D view, speed profile."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from agents.trajectory.planner import Trajectory  # noqa: E402
from agents.trajectory.primitives import PrimitiveArrays, evaluate  # noqa: E402
from agents.units import MS_PER_KMH

COLOURS = {"heading": "tab:blue", "path_angle": "tab:red", "straight": "tab:green"}
LABELS = {"heading": "Cxy (heading)", "path_angle": "Cz (path angle)", "straight": "R (straight)"}


def _primitive_points(traj: Trajectory, i: int, n: int = 40) -> np.ndarray:
    p = traj.primitives[i]
    arr = PrimitiveArrays.of([p])
    sig = np.linspace(0.0, p.length, n)
    return evaluate(arr, np.zeros(n, dtype=np.intp), sig).position


def plot_plans(plans: list[tuple[str, Trajectory]], out: str | Path) -> Path:
    """One row per aircraft: x-y view, 3-D view and speed against time."""
    fig = plt.figure(figsize=(17, 5.2 * len(plans)), constrained_layout=True)
    for row, (name, traj) in enumerate(plans):
        ax_xy = fig.add_subplot(len(plans), 3, 3 * row + 1)
        ax_3d = fig.add_subplot(len(plans), 3, 3 * row + 2, projection="3d")
        ax_v = fig.add_subplot(len(plans), 3, 3 * row + 3)
        seen: set[str] = set()
        for i, p in enumerate(traj.primitives):
            pts = _primitive_points(traj, i) / 1e3
            kind = p.kind_name
            label = LABELS[kind] if kind not in seen else None
            seen.add(kind)
            ax_xy.plot(pts[:, 0], pts[:, 1], color=COLOURS[kind], lw=1.6, label=label)
            ax_3d.plot(pts[:, 0], pts[:, 1], pts[:, 2], color=COLOURS[kind], lw=1.4)
        c = np.array([tw.position for tw in traj.tws]) / 1e3
        ax_xy.plot(c[:, 0], c[:, 1], "o", color="magenta", label="TW centre")
        for k, (x, y) in enumerate(c[:, :2], start=1):
            ax_xy.annotate(str(k), (x, y), textcoords="offset points", xytext=(4, 4))
        ax_3d.scatter(c[:, 0], c[:, 1], c[:, 2], color="magenta", s=18)
        ax_xy.set(xlabel="x [km]", ylabel="y [km]", title=f"{name}: x-y view", aspect="equal")
        ax_xy.legend(loc="best", fontsize=8)
        ax_3d.set(xlabel="x [km]", ylabel="y [km]", zlabel="z [km]", title="3-D view")
        t = np.linspace(traj.t_start, traj.t_end, 2000)
        ref = traj.reference(t)
        ax_v.plot(t, ref["speed"] / MS_PER_KMH, color="tab:blue", label="speed profile")
        ax_v.axhline(traj.limits.speed_ms / MS_PER_KMH, color="tab:red", lw=1, label="V")
        for tw in traj.tws:
            ax_v.axvline(tw.t_s, color="tab:green", lw=0.8, ls="--")
        kinds = " ".join(leg.profile.kind[0] for leg in traj.legs)
        ax_v.set(xlabel="t [s]", ylabel="speed [km/h]", title=f"speed (legs: {kinds})")
        ax_v.legend(loc="best", fontsize=8)
    out = Path(out)
    fig.savefig(out, dpi=100)
    plt.close(fig)
    return out
