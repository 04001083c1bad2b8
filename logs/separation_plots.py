"""PNGs of a separation analysis (`fleet analyze --plot DIR`): the separation time series of the
closest pairs, and a plan view with the losses of separation and the resolutions highlighted.
NM, ft, s."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from agents.units import M_PER_FT, M_PER_NM  # noqa: E402
from logs.reader import AircraftLog, RunLog  # noqa: E402
from logs.resolution_state import T_EPS_S, resolution_intervals  # noqa: E402

RESOLUTION_COLOUR = "tab:red"


def plot_separation(log: RunLog, doc: dict, out: str | Path, pairs: int = 6) -> list[Path]:
    """separation.png and plan_view.png of ``doc`` (analyze_log of ``log``) into ``out``."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    acs = {aid: log.aircraft[aid] for aid in doc["aircraft"]}
    paths = []
    closest = doc["min_separation"][:pairs]
    fig, ax = plt.subplots(2, 1, figsize=(11, 7), sharex=True)
    for m in closest:
        a, b = (acs[i] for i in m["pair"])
        n = min(len(a.t), len(b.t))
        d = b.state[:n, 0:3] - a.state[:n, 0:3]
        lab = f"{m['pair'][0]}-{m['pair'][1]}"
        ax[0].plot(a.t[:n], np.hypot(d[:, 0], d[:, 1]) / M_PER_NM, label=lab)
        ax[1].plot(a.t[:n], np.abs(d[:, 2]) / M_PER_FT, label=lab)
    ax[0].axhline(doc["h_nm"], color="r", ls="--", lw=1, label=f"h = {doc['h_nm']:g} NM")
    ax[1].axhline(doc["v_ft"], color="r", ls="--", lw=1, label=f"v = {doc['v_ft']:g} ft")
    ax[0].set(
        ylabel="horizontal [NM]",
        ylim=(0, max(4 * doc["h_nm"], 1)),
        title=f"separation of the {len(closest)} closest pairs",
    )
    ax[1].set(ylabel="vertical [ft]", xlabel="t [s]", ylim=(0, max(4 * doc["v_ft"], 1)))
    for x in ax:
        x.grid(alpha=0.3)
        x.legend(fontsize=7, ncol=3)
    fig.tight_layout()
    p = out / "separation.png"
    fig.savefig(p, dpi=110)
    plt.close(fig)
    paths.append(p)
    p = out / "plan_view.png"
    plot_plan_view(log, doc, p)
    paths.append(p)
    return paths


def mark_resolutions(ax: plt.Axes, log: RunLog, acs: dict[str, AircraftLog]) -> int:
    """On a plan view in NM: each resolution of each aircraft (logs/resolution_state.py) as
    its flown track over the interval, a thick translucent red band, with a marker at the
    start labelled with the intruder's id. Returns the number of intervals marked."""
    n, label = 0, "resolution"
    for aid, a in acs.items():
        if not len(a.t):
            continue
        for r in resolution_intervals(log.events, aid):
            if not a.t[0] - T_EPS_S <= r.start_s <= a.t[-1] + T_EPS_S:
                continue
            sel = (a.t >= r.start_s - T_EPS_S) & (a.t <= r.end_s + T_EPS_S)
            xy = a.state[sel, 0:2] / M_PER_NM
            ax.plot(
                xy[:, 0],
                xy[:, 1],
                color=RESOLUTION_COLOUR,
                lw=6,
                alpha=0.35,
                solid_capstyle="round",
                zorder=1,
                label=label,
                gid="resolution",
            )
            ax.plot(*xy[0], "o", color=RESOLUTION_COLOUR, ms=5, zorder=3, gid="resolution-start")
            ax.annotate(
                r.intruder,
                tuple(xy[0]),
                textcoords="offset points",
                xytext=(4, -9),
                fontsize=7,
                color=RESOLUTION_COLOUR,
            )
            n, label = n + 1, None
    return n


def plot_plan_view(log: RunLog, doc: dict, path: str | Path) -> int:
    """The plan view PNG: every track (grey), the LoS stretches (red), the resolutions
    (mark_resolutions). Returns the number of resolution intervals marked."""
    acs = {aid: log.aircraft[aid] for aid in doc["aircraft"]}
    fig, ax = plt.subplots(figsize=(9, 9))
    for aid, a in acs.items():
        ax.plot(a.state[:, 0] / M_PER_NM, a.state[:, 1] / M_PER_NM, lw=0.8, color="0.5", zorder=2)
        ax.annotate(aid, (a.state[0, 0] / M_PER_NM, a.state[0, 1] / M_PER_NM), fontsize=6)
    label = "loss of separation"
    for e in doc["los_events"]:
        for aid in e["pair"]:
            a = acs[aid]
            sel = (a.t >= e["start_s"] - 1e-9) & (a.t <= e["end_s"] + 1e-9)
            ax.plot(
                a.state[sel, 0] / M_PER_NM,
                a.state[sel, 1] / M_PER_NM,
                color="r",
                lw=2.5,
                zorder=2.5,
                label=label,
            )
            label = None
    n = mark_resolutions(ax, log, acs)
    ax.set(
        xlabel="east [NM]",
        ylabel="north [NM]",
        aspect="equal",
        title=f"plan view: {len(doc['los_events'])} losses of separation (red), "
        f"{n} resolutions (red band)",
    )
    ax.grid(alpha=0.3)
    if ax.get_legend_handles_labels()[1]:
        ax.legend(fontsize=8, loc="best")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return n


__all__ = ["mark_resolutions", "plot_plan_view", "plot_separation"]
