"""PNG figures of a run log, like the thesis' Figures 5.1-5.8 and 5.12 (`fleet plot`).

Per aircraft ``<id>-<figure>.png``:
    trajectory   x-y and 3-D, true and reference, TW centres (Fig. 5.1, 5.8)
    states       TAS against the reference speed, heading, path angle, altitude (Fig. 5.2)
    inputs       thrust, bank angle, path angle or angle of attack (Fig. 5.3)
    error        |xi| against the bounds h computed one step earlier (Fig. 5.4, 5.12)
    wind         truth wind at the aircraft against the MPC's wind samples (Fig. 5.5-5.7)
Axes in km, km/h, deg, kN, as in the thesis.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from agents.units import MS_PER_KMH
from logs.reader import AircraftLog, RunLog  # noqa: E402


def _tws(a: AircraftLog) -> tuple[np.ndarray, np.ndarray]:
    if a.plan is None or not a.plan.tws:
        return np.zeros((0, 3)), np.zeros(0)
    return (
        np.array([tuple(tw.position_m) for tw in a.plan.tws]),
        np.array([tw.t_s for tw in a.plan.tws]),
    )


def _ref(a: AircraftLog) -> np.ndarray:
    if a.plan is None:
        return a.ref_position
    return np.reshape(a.plan.ref_position_m, (-1, 3))


def plot_trajectory(a: AircraftLog, path: Path) -> Path:
    ref, (tw, _) = _ref(a), _tws(a)
    fig = plt.figure(figsize=(13, 5.5))
    ax = fig.add_subplot(1, 2, 1)
    ax.plot(ref[:, 0] / 1e3, ref[:, 1] / 1e3, "k--", lw=1, label="reference")
    ax.plot(a.state[:, 0] / 1e3, a.state[:, 1] / 1e3, "C0", lw=1.5, label="flown")
    ax.plot(tw[:, 0] / 1e3, tw[:, 1] / 1e3, "rs", ms=6, label="TW centres")
    ax.set(xlabel="x [km]", ylabel="y [km]", title=f"{a.id}: x-y", aspect="equal")
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    ax3 = fig.add_subplot(1, 2, 2, projection="3d")
    ax3.plot(ref[:, 0] / 1e3, ref[:, 1] / 1e3, ref[:, 2] / 1e3, "k--", lw=1)
    ax3.plot(a.state[:, 0] / 1e3, a.state[:, 1] / 1e3, a.state[:, 2] / 1e3, "C0", lw=1.5)
    ax3.scatter(tw[:, 0] / 1e3, tw[:, 1] / 1e3, tw[:, 2] / 1e3, c="r", marker="s")
    ax3.set(xlabel="x [km]", ylabel="y [km]", zlabel="z [km]", title="3-D")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_states(a: AircraftLog, path: Path) -> Path:
    _, tw_t = _tws(a)
    fig, ax = plt.subplots(4, 1, figsize=(10, 9), sharex=True)
    ax[0].plot(a.t, a.state[:, 3] / MS_PER_KMH, "C0", label="TAS")
    ax[0].plot(
        a.t, np.linalg.norm(a.ref_velocity, axis=1) / MS_PER_KMH, "k--", lw=1, label="reference"
    )
    ax[0].set_ylabel("V [km/h]")
    ax[0].legend(fontsize=8)
    ax[1].plot(a.t, np.degrees(np.unwrap(a.state[:, 4])), "C1")
    ax[1].set_ylabel("psi [deg]")
    ax[2].plot(a.t, np.degrees(a.state[:, 5]), "C2")
    ax[2].set_ylabel("gamma [deg]")
    ax[3].plot(a.t, a.state[:, 2] / 1e3, "C3", label="z")
    ax[3].plot(a.t, a.ref_position[:, 2] / 1e3, "k--", lw=1, label="reference")
    ax[3].set(ylabel="z [km]", xlabel="t [s]")
    ax[3].legend(fontsize=8)
    for x in ax:
        x.grid(alpha=0.3)
        for t in tw_t:
            x.axvline(t, color="r", lw=0.5, alpha=0.5)
    ax[0].set_title(f"{a.id}: states (red lines: TW times)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_inputs(a: AircraftLog, path: Path) -> Path:
    simple = a.plan is not None and a.plan.model == "simple"
    t = a.t_control
    fig, ax = plt.subplots(3, 1, figsize=(10, 7), sharex=True)
    ax[0].step(t, a.inputs[:, 0] / 1e3, where="post")
    ax[0].set_ylabel("T [kN]")
    ax[1].step(t, np.degrees(a.inputs[:, 1]), where="post", color="C1")
    ax[1].set_ylabel("phi [deg]")
    ax[2].step(t, np.degrees(a.inputs[:, 2]), where="post", color="C2")
    ax[2].set(ylabel="gamma [deg]" if simple else "alpha [deg]", xlabel="t [s]")
    for x in ax:
        x.grid(alpha=0.3)
    ax[0].set_title(f"{a.id}: original inputs")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_error(a: AircraftLog, path: Path) -> Path:
    k = len(a.inputs)
    t = a.t[1 : k + 1]
    xi = a.xi[1 : k + 1]
    b = a.bounds[:, 0, :] if k and a.bounds.shape[1] else np.full((k, 3), np.nan)
    if b.shape[1] == 1:
        fig, ax = plt.subplots(1, 1, figsize=(10, 4))
        ax = [ax]
        ax[0].plot(t, np.linalg.norm(xi, axis=1), "C0", label="||xi||")
        ax[0].plot(t, np.sqrt(np.maximum(b[:, 0], 0)), "C3", lw=1, label="sqrt(h1)")
        ax[0].set(ylabel="[m]", xlabel="t [s]")
        ax[0].legend(fontsize=8)
    else:
        fig, ax = plt.subplots(3, 1, figsize=(10, 8), sharex=True)
        for j, name in enumerate(("L", "l", "v")):
            ax[j].plot(t, np.abs(xi[:, j]), "C0", label=f"|xi_{name}|")
            ax[j].plot(t, b[:, j], "C3", lw=1, label=f"h_{name}")
            ax[j].set_ylabel("[m]")
            ax[j].legend(fontsize=8, loc="upper right")
        ax[-1].set_xlabel("t [s]")
    for x in ax:
        x.grid(alpha=0.3)
    ax[0].set_title(f"{a.id}: position error against the first-step bound computed at k-1")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_wind(a: AircraftLog, path: Path) -> Path:
    k = len(a.inputs)
    fig, ax = plt.subplots(3, 1, figsize=(10, 8), sharex=True)
    tc = a.t_control
    for j, name in enumerate(("w_x", "w_y", "w_z")):
        if a.wind_samples.shape[1]:
            s = a.wind_samples[:, :, 0, j] / MS_PER_KMH  # (K, S): each sample's wind for step k
            ax[j].plot(tc, s, ".", color="C1", ms=2, alpha=0.6)
            ax[j].plot([], [], ".", color="C1", label="MPC wind samples")
        ax[j].plot(a.t[:k], a.wind_truth[:k, j] / MS_PER_KMH, "C0", lw=1.2, label="truth")
        ax[j].set_ylabel(f"{name} [km/h]")
        ax[j].grid(alpha=0.3)
    ax[0].legend(fontsize=8)
    ax[-1].set_xlabel("t [s]")
    ax[0].set_title(f"{a.id}: wind at the aircraft and the MPC's samples for the step")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


FIGURES = {
    "trajectory": plot_trajectory,
    "states": plot_states,
    "inputs": plot_inputs,
    "error": plot_error,
    "wind": plot_wind,
}


def plot_run(log: RunLog, out: str | Path, aircraft: list[str] | None = None) -> list[Path]:
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for aid, a in log.aircraft.items():
        if aircraft and aid not in aircraft:
            continue
        for name, fn in FIGURES.items():
            paths.append(fn(a, out / f"{aid}-{name}.png"))
    return paths


__all__ = ["FIGURES", "plot_run"]
