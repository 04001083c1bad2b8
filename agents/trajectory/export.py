"""The plan as the stable JSON document of `fleet plan --json` (TW indices 1-based)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from agents.trajectory.planner import Trajectory


def sample_times(traj: Trajectory, step_s: float = 1.0) -> np.ndarray:
    """Whole seconds (multiples of step) from the first TW time to the last."""
    t0 = math.ceil(traj.t_start / step_s - 1e-9) * step_s
    t1 = math.floor(traj.t_end / step_s + 1e-9) * step_s
    return np.arange(t0, t1 + 0.5 * step_s, step_s)


def trajectory_document(aircraft_id: str, traj: Trajectory) -> dict[str, Any]:
    t = sample_times(traj)
    ref = traj.reference(t)
    pos, vel = ref["position"], ref["velocity"]
    return {
        "id": aircraft_id,
        "legs": [
            {
                "from_tw": leg.from_tw,
                "to_tw": leg.to_tw,
                "length_m": leg.path.length_m,
                "dref_m": leg.path.dref_m,
                "speed_profile": leg.profile.kind,
            }
            for leg in traj.legs
        ],
        "segments": [{"kind": p.kind_name, "length_m": p.length} for p in traj.primitives],
        "samples": {
            "t_s": t.tolist(),
            "x_m": pos[:, 0].tolist(),
            "y_m": pos[:, 1].tolist(),
            "z_m": pos[:, 2].tolist(),
            "vx_ms": vel[:, 0].tolist(),
            "vy_ms": vel[:, 1].tolist(),
            "vz_ms": vel[:, 2].tolist(),
        },
    }
