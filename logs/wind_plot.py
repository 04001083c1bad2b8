"""PNG of wind slices like thesis Fig. 2.1 (forecast) and Fig. 2.2 (stochastic part)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from agents.units import MS_PER_KMH  # noqa: E402


def plot_wind_slice(s: object, out: str | Path, title: str = "") -> Path:
    """Two rows (forecast, stochastic) by one column per time: speed colour map and arrows.
    ``s`` holds the slice as fleet.world.wind.slice.WindSlice does: z_m, times_s (nt,), x_m
    (nx,), y_m (ny,), forecast and stochastic (nt, nx, ny, 3) [m/s]."""
    nt = len(s.times_s)
    fig, axes = plt.subplots(
        2, nt, figsize=(4.2 * nt + 1.5, 8), squeeze=False, constrained_layout=True
    )
    xk, yk = s.x_m / 1e3, s.y_m / 1e3
    step = max(1, len(xk) // 25)
    for row, (name, data) in enumerate((("forecast", s.forecast), ("stochastic", s.stochastic))):
        speed = np.hypot(data[..., 0], data[..., 1]) / MS_PER_KMH
        vmax = float(speed.max()) or 1.0
        for j, t in enumerate(s.times_s):
            ax = axes[row, j]
            mesh = ax.pcolormesh(
                xk, yk, speed[j].T, shading="auto", cmap="viridis", vmin=0, vmax=vmax
            )
            q = data[j, ::step, ::step]
            ax.quiver(xk[::step], yk[::step], q[..., 0].T, q[..., 1].T, color="white", width=0.003)
            ax.set_title(f"{name}, t = {t:g} s, z = {s.z_m / 1e3:.2f} km")
            ax.set_xlabel("x [km]")
            ax.set_ylabel("y [km]")
            ax.set_aspect("equal")
        fig.colorbar(mesh, ax=axes[row, :], label=f"{name} horizontal speed [km/h]")
    if title:
        fig.suptitle(title)
    out = Path(out)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out
