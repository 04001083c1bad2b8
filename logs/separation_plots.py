"""PNGs of a separation analysis (`fleet analyze --plot DIR`): the separation time series of the
closest pairs, and a plan view with the losses of separation highlighted. NM, ft, s."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from agents.units import M_PER_FT, M_PER_NM  # noqa: E402
from logs.reader import RunLog  # noqa: E402


def plot_separation(log: RunLog, doc: dict, out: str | Path, pairs: int = 6) -> list[Path]:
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
    fig, ax = plt.subplots(figsize=(9, 9))
    for aid, a in acs.items():
        ax.plot(a.state[:, 0] / M_PER_NM, a.state[:, 1] / M_PER_NM, lw=0.8, color="0.5")
        ax.annotate(aid, (a.state[0, 0] / M_PER_NM, a.state[0, 1] / M_PER_NM), fontsize=6)
    for e in doc["los_events"]:
        for aid in e["pair"]:
            a = acs[aid]
            sel = (a.t >= e["start_s"] - 1e-9) & (a.t <= e["end_s"] + 1e-9)
            ax.plot(a.state[sel, 0] / M_PER_NM, a.state[sel, 1] / M_PER_NM, color="r", lw=2.5)
    ax.set(
        xlabel="east [NM]",
        ylabel="north [NM]",
        aspect="equal",
        title=f"plan view: {len(doc['los_events'])} losses of separation (red)",
    )
    ax.grid(alpha=0.3)
    fig.tight_layout()
    p = out / "plan_view.png"
    fig.savefig(p, dpi=110)
    plt.close(fig)
    paths.append(p)
    return paths


__all__ = ["plot_separation"]
