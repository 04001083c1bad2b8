"""The Monte Carlo distributions of max ||xi|| and mean ||xi|| per run, like thesis Fig. 5.17 and
5.18 (with --compare-no-wind, both controllers)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def plot_distributions(doc: dict, out: str | Path) -> list[Path]:
    out = Path(out)
    paths = []
    for key, fig_no, what in (
        ("max_norm_xi_m", "5.17", "max over the run of ||xi||"),
        ("mean_norm_xi_m", "5.18", "mean over the run of ||xi||"),
    ):
        fig, ax = plt.subplots(figsize=(8, 4.5))
        series = [("wind model", np.asarray(doc[key]), "C0")]
        if "no_wind" in doc:
            series.append(("no wind model", np.asarray(doc["no_wind"][key]), "C3"))
        hi = max(float(s.max()) for _, s, _ in series)
        bins = np.linspace(0.0, hi * 1.02 + 1e-9, 40)
        for label, s, c in series:
            ax.hist(s, bins=bins, color=c, alpha=0.6, label=f"{label} ({len(s)} runs)")
        if key == "max_norm_xi_m":
            ax.axvline(doc["hp_m"], color="C0", ls="--", lw=1, label=f"hp = {doc['hp_m']:.0f} m")
            if "no_wind" in doc:
                ax.axvline(
                    doc["no_wind"]["hp_m"],
                    color="C3",
                    ls="--",
                    lw=1,
                    label=f"hp (no wind model) = {doc['no_wind']['hp_m']:.0f} m",
                )
        ax.set(xlabel=f"{what} [m]", ylabel="runs", title=f"like Fig. {fig_no}: {what}")
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3)
        fig.tight_layout()
        p = out / f"{key}.png"
        fig.savefig(p, dpi=110)
        plt.close(fig)
        paths.append(p)
    return paths


__all__ = ["plot_distributions"]
