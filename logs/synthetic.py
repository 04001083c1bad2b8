"""A synthetic fleet log: K aircraft flying straight, level legs with small random errors,
written through the same logs.recording.Recording (publisher and recorder) as a real run.
For benchmarks (replay and analysis of a log bigger than the MPC can fly in a test) and
tests."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from logs import schema as S
from logs.publisher import Publisher
from logs.recording import Recording
from logs.schema import CHANNELS

SCENARIO_TEXT = "# synthetic fleet log (logs/synthetic.py): no scenario file\n"
ORIGIN = (45.46, 9.19, 0.0)
EVERY_CHANNEL = frozenset(CHANNELS)  # a file only: nothing kept in memory


def write_synthetic_log(
    path: str | Path,
    n_aircraft: int,
    steps: int,
    ts: float = 2.0,
    horizon: int = 20,
    wind_samples: int = 4,
    seed: int = 0,
    box_m: float = 300e3,
    run_id: str = "synthetic",
    scenario_text: str = SCENARIO_TEXT,
) -> Path:
    """Write the log and return its path. Aircraft start on a circle of radius box_m / 2 and
    fly towards the opposite side (so pairs meet), at 220-250 m/s and 5-11 km.
    ``scenario_text`` is the attached scenario (a real scenario file's text lets ``fleet
    summary`` read the log: aircraft it does not name get its first aircraft's limits)."""
    ids = [f"AC{i + 1}" for i in range(n_aircraft)]
    with Recording(
        run_id, ids, ORIGIN, {"seed": str(seed)}, scenario_text=scenario_text, path=path,
        wind_samples=wind_samples, memory_skips=EVERY_CHANNEL,
    ) as rec:  # fmt: skip
        _synthetic(rec.publisher, ids, steps, ts, horizon, wind_samples, seed, box_m)
    return Path(path)


def _synthetic(
    tel: Publisher,
    ids: list[str],
    steps: int,
    ts: float,
    horizon: int,
    wind_samples: int,
    seed: int,
    box_m: float,
) -> None:
    rng = np.random.default_rng(seed)
    n_aircraft = len(ids)
    ang = rng.uniform(0, 2 * np.pi, n_aircraft)
    p0 = np.column_stack(
        [0.5 * box_m * np.cos(ang), 0.5 * box_m * np.sin(ang), rng.uniform(5e3, 11e3, n_aircraft)]
    )
    psi = ang + np.pi + rng.normal(0, 0.2, n_aircraft)
    v = rng.uniform(220, 250, n_aircraft)
    vel = np.column_stack([v * np.cos(psi), v * np.sin(psi), np.zeros(n_aircraft)])
    t_end = steps * ts
    for i, aid in enumerate(ids):
        t_ref = np.arange(0.0, t_end + 0.5, 1.0)
        plan = S.Plan(
            t_s=0.0,
            aircraft_id=aid,
            model="complex",
            program="componentwise",
            ts_s=ts,
            horizon=horizon,
            n_scenarios=59,
        )
        for j, tt in enumerate((0.0, t_end)):
            plan.tws.add(
                index=j + 1,
                t_s=tt,
                position_m=(p0[i] + tt * vel[i]).tolist(),
                normal=(vel[i] / v[i]).tolist(),
                half_width_m=1000.0,
                half_height_m=150.0,
                time_tol_s=10.0,
            )
        plan.ref_t_s.extend(t_ref.tolist())
        plan.ref_position_m.extend((p0[i] + t_ref[:, None] * vel[i]).ravel().tolist())
        plan.ref_velocity_ms.extend(np.tile(vel[i], len(t_ref)).tolist())
        tel.plan(aid, plan)
    err = np.zeros((n_aircraft, 3))
    pred_i = ts * np.arange(1, horizon + 1)
    for k in range(steps + 1):
        t = k * ts
        ref = p0 + t * vel
        err = 0.9 * err + rng.normal(0, 5.0, err.shape)
        pos = ref + err
        state = np.column_stack([pos, v, psi, np.zeros(n_aircraft), np.full(n_aircraft, 15e4)])
        wind = rng.normal(0, 10.0, (n_aircraft, 3))
        tel.clock(t, k)
        tel.states(t, k, state, state, wind, np.zeros(n_aircraft))
        for i, aid in enumerate(ids):
            last = k == steps
            bounds = None if last else np.abs(err[i]) + 20.0 + np.zeros((horizon, 3))
            pred = None if last else pos[i] + pred_i[:, None] * vel[i]
            tel.tracking(t, k, aid, ref[i], vel[i], err[i])
            if last:
                continue
            tel.horizon(t, k, aid, bounds, pred)
            inputs = np.array([1e5, 0.0, 0.03, 0.0])
            tel.control(
                t,
                k,
                aid,
                "complex",
                inputs=inputs,
                u=np.zeros(3),
                n_scenarios=59,
                solve_ms=5.0,
                status="solved",
                fallback="",
                cuts=0,
                iterations=9,
            )
            tel.applied(t, k, aid, inputs, np.zeros(3), "agent")
            tel.wind(t, k, aid, rng.normal(0, 10.0, (wind_samples, horizon, 3)))


def write_tracks_log(
    path: str | Path,
    t: np.ndarray,
    pos: np.ndarray,
    ids: list[str] | None = None,
    run_id: str = "tracks",
    horizon: int = 5,
) -> Path:
    """A log of given tracks: positions (T, N, 3) [m] at times t (T,), flown exactly (the
    reference is the track itself, the MPC horizon its continuation). For analysis tests with
    known geometry."""
    ids = ids or [f"AC{i + 1}" for i in range(pos.shape[1])]
    with Recording(
        run_id, ids, ORIGIN, {"seed": "0"}, scenario_text=SCENARIO_TEXT, path=path, wind_samples=0,
        memory_skips=EVERY_CHANNEL,
    ) as rec:  # fmt: skip
        _tracks(rec.publisher, ids, t, pos, horizon)
    return Path(path)


def _tracks(tel: Publisher, ids: list[str], t: np.ndarray, pos: np.ndarray, horizon: int) -> None:
    n = len(ids)
    vel = np.gradient(pos, t, axis=0)
    ts = float(t[1] - t[0])
    for i, aid in enumerate(ids):
        plan = S.Plan(
            t_s=float(t[0]),
            aircraft_id=aid,
            model="complex",
            ts_s=ts,
            horizon=horizon,
            n_scenarios=1,
        )
        plan.ref_t_s.extend(t.tolist())
        plan.ref_position_m.extend(pos[:, i].ravel().tolist())
        plan.ref_velocity_ms.extend(vel[:, i].ravel().tolist())
        tel.plan(aid, plan)
    k_steps = len(t) - 1
    for k in range(k_steps + 1):
        v = vel[k]
        hs = np.hypot(v[:, 0], v[:, 1])
        state = np.column_stack(
            [
                pos[k],
                np.linalg.norm(v, axis=1),
                np.arctan2(v[:, 1], v[:, 0]),
                np.arctan2(v[:, 2], hs),
                np.full(n, 15e4),
            ]
        )
        tel.clock(float(t[k]), k)
        tel.states(float(t[k]), k, state, state, np.zeros((n, 3)), np.zeros(n))
        for i, aid in enumerate(ids):
            tel.tracking(float(t[k]), k, aid, pos[k, i], vel[k, i], np.zeros(3))
            if k == k_steps:
                continue
            j = np.minimum(np.arange(k + 1, k + 1 + horizon), k_steps)
            extra = (np.arange(k + 1, k + 1 + horizon) - j)[:, None] * ts * vel[k_steps, i]
            tel.horizon(float(t[k]), k, aid, np.full((horizon, 3), 50.0), pos[j, i] + extra)
            tel.control(
                float(t[k]),
                k,
                aid,
                "complex",
                inputs=np.zeros(4),
                u=np.zeros(3),
                n_scenarios=1,
                solve_ms=0.0,
                status="solved",
                fallback="",
                cuts=0,
                iterations=0,
            )
            tel.applied(float(t[k]), k, aid, np.zeros(4), np.zeros(3), "agent")
            tel.wind(float(t[k]), k, aid, np.zeros((0, horizon, 3)))


__all__ = ["write_synthetic_log", "write_tracks_log"]
