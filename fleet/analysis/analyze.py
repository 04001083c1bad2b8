"""`fleet analyze RUN.mcap`: separation analysis of a run from its MCAP alone.

From the log: the true states and the truth wind at each aircraft (ground velocity = air
velocity + wind), each agent's recorded MPC horizon and reference (its intent), and the TW
crossings. Output in aviation units at the edge (NM, ft, s); SI inside (agents.detection,
fleet.analysis.separation).
"""

from __future__ import annotations

import numpy as np

from agents.detection import intent_based, los_events, state_based
from agents.units import M_PER_FT, M_PER_NM
from fleet.analysis.resolutions import against_plan, resolutions_by_pair
from fleet.analysis.separation import (
    alert_quality,
    conflict_events,
    intent_based_run,
    min_separation,
)
from fleet.analysis.summary import scenario_from_log
from fleet.scenario import SeparationConfig
from fleet.world.tracking import tw_compliance
from logs.reader import AircraftLog, LogError, RunLog

MIN_SEP_RANGE_NM = 50.0  # pairs listed in min_separation: those ever within this range


def ground_velocity(a: AircraftLog) -> np.ndarray:
    """(K+1, 3): the air velocity (V, psi, gamma) plus the truth wind at the aircraft."""
    v, psi, gam = a.state[:, 3], a.state[:, 4], a.state[:, 5]
    air = np.column_stack(
        [v * np.cos(gam) * np.cos(psi), v * np.cos(gam) * np.sin(psi), v * np.sin(gam)]
    )
    return air + a.wind_truth


class Intent:
    """An aircraft's intent over the look-ahead at each step: its position now, its MPC's
    predicted horizon (recorded at that step) while it lasts, then its reference trajectory
    (the plan's 1 s samples, straight on beyond the last)."""

    def __init__(self, a: AircraftLog) -> None:
        self.a = a
        if a.plan is not None and len(a.plan.ref_t_s):
            self.ref_t = np.asarray(a.plan.ref_t_s)
            self.ref_p = np.reshape(a.plan.ref_position_m, (-1, 3))
            self.ref_v = np.reshape(a.plan.ref_velocity_ms, (-1, 3))
        else:
            self.ref_t, self.ref_p, self.ref_v = a.t, a.ref_position, a.ref_velocity
        self.ts = float(a.t[1] - a.t[0]) if len(a.t) > 1 else 1.0

    def reference(self, t: np.ndarray) -> np.ndarray:
        rt, rp, rv = self.ref_t, self.ref_p, self.ref_v
        out = np.column_stack([np.interp(t, rt, rp[:, c]) for c in range(3)])
        late, early = t > rt[-1], t < rt[0]
        out[late] = rp[-1] + (t[late] - rt[-1])[:, None] * rv[-1]
        out[early] = rp[0] + (t[early] - rt[0])[:, None] * rv[0]
        return out

    def at(self, k: int, tau: np.ndarray) -> np.ndarray:
        """(L, 3) positions at t_k + tau."""
        a = self.a
        out = self.reference(a.t[k] + tau)
        out[0] = a.state[k, 0:3]
        if k < len(a.predicted):
            pred = a.predicted[k]
            m = pred.shape[0]
            steps = np.rint(tau / self.ts).astype(int)
            use = (steps >= 1) & (steps <= m) & (np.abs(steps * self.ts - tau) < 1e-6)
            if np.isfinite(pred).all():
                out[use] = pred[steps[use] - 1]
        return out


def intent(a: AircraftLog, k: int, tau: np.ndarray) -> np.ndarray:
    """Aircraft a's intent at step k on the offsets tau (L,): see Intent."""
    return Intent(a).at(k, tau)


def intent_detections(
    intents: list[Intent],
    t: np.ndarray,
    tau: np.ndarray,
    pos: np.ndarray,
    h: float,
    v: float,
    lookahead_s: float,
) -> list:
    """intent_based at every sample t (T,) of positions pos (T, N, 3). On a uniform grid
    (every real run's) through separation.intent_based_run: each intent's reference part is
    sampled once on the grid; otherwise step by step."""
    n_t, ts = len(t), float(tau[1] - tau[0]) if len(tau) > 1 else 1.0
    grid = t[0] + ts * np.arange(n_t + len(tau) - 1)
    if len(tau) < 2 or not np.allclose(t, grid[:n_t], rtol=0.0, atol=1e-6):
        return [
            intent_based(np.stack([it.at(k, tau) for it in intents]), tau, h, v, lookahead_s)
            for k in range(n_t)
        ]
    ref = np.stack([it.reference(grid) for it in intents])  # (N, G, 3)
    # the offsets an MPC horizon may replace: 1..M (the longest horizon)
    m = max((it.a.predicted.shape[1] for it in intents), default=0)
    ln = min(m, len(tau) - 1) + 1
    steps = np.arange(1, ln)
    preds = []
    for it in intents:
        a = it.a
        p = np.full((n_t, ln - 1, 3), np.nan)
        k, mi = min(len(a.predicted), n_t), a.predicted.shape[1]
        take = min(mi, ln - 1)
        if k and take:
            ok = np.isfinite(a.predicted[:k]).all(axis=(1, 2))  # Intent.at's rule
            p[:k][ok, :take] = a.predicted[:k][ok, :take]
        preds.append(p)
    pred = np.stack(preds, axis=1)  # (T, N, ln - 1, 3), NaN where the reference applies

    def near(k: int) -> np.ndarray:
        out = ref[:, k + steps] if ln > 1 else np.zeros((len(intents), 0, 3))
        out = np.where(np.isnan(pred[k]), out, pred[k]) if ln > 1 else out
        return np.concatenate([pos[k][:, None], out], axis=1)

    return intent_based_run(near, ref, n_t, tau, h, v)


def log_separation(log: RunLog) -> SeparationConfig:
    """The [separation] of the scenario the log carries; the defaults (5 NM, 1000 ft, 300 s)
    if it carries no valid scenario (a synthetic log)."""
    try:
        return scenario_from_log(log).separation
    except LogError:
        return SeparationConfig()


def analyze_log(
    log: RunLog,
    h_nm: float | None = None,
    v_ft: float | None = None,
    lookahead_s: float | None = None,
) -> dict:
    """The analysis document (fleet analyze --json; the stable contract plus extras). The
    minima and look-ahead not given are the log's scenario's (log_separation)."""
    if h_nm is None or v_ft is None or lookahead_s is None:
        sep = log_separation(log).override(h_nm, v_ft, lookahead_s)
        h_nm, v_ft, lookahead_s = sep.h_nm, sep.v_ft, sep.lookahead_s
    if h_nm <= 0 or v_ft <= 0 or lookahead_s <= 0:
        raise ValueError("--h-nm, --v-ft and --lookahead-s must be > 0")
    ids = [aid for aid, a in log.aircraft.items() if len(a.t) > 1]
    if not ids:
        raise LogError(f"{log.contents.path}: no aircraft with at least two recorded states")
    acs = [log.aircraft[i] for i in ids]
    n_t = min(len(a.t) for a in acs)
    t = acs[0].t[:n_t]
    for a in acs[1:]:
        if not np.array_equal(a.t[:n_t], t):
            raise LogError(f"{log.contents.path}: aircraft {a.id} is not on the run's time grid")
    try:  # the aircraft's parameters, for the plan's fuel
        params = {ac.id: ac.params for ac in scenario_from_log(log).aircraft}
    except LogError:
        params = {}
    pos = np.stack([a.state[:n_t, 0:3] for a in acs], axis=1)  # (T, N, 3)
    vel = np.stack([ground_velocity(a)[:n_t] for a in acs], axis=1)
    h, v = h_nm * M_PER_NM, v_ft * M_PER_FT
    los = los_events(t, pos, h, v)
    state_det = [state_based(pos[k], vel[k], h, v, lookahead_s) for k in range(n_t)]
    ts = float(t[1] - t[0])
    tau = ts * np.arange(int(np.floor(lookahead_s / ts + 1e-9)) + 1)
    intents = [Intent(a) for a in acs]
    intent_det = intent_detections(intents, t, tau, pos, h, v, lookahead_s)
    c_state = conflict_events(t, state_det, los, "state", lookahead_s)
    c_intent = conflict_events(t, intent_det, los, "intent", lookahead_s)
    mins = min_separation(t, pos, MIN_SEP_RANGE_NM * M_PER_NM)
    ev_min = {(e.i, e.j): e for e in los}
    pair = lambda i, j: [ids[i], ids[j]]  # noqa: E731
    min_doc = []
    for m in mins:
        e = ev_min.get((m.i, m.j))
        if e is not None and e.min_h_m < m.min_h_m:  # the refined closest approach of a LoS
            min_doc.append(
                {
                    "pair": pair(m.i, m.j),
                    "min_h_nm": e.min_h_m / M_PER_NM,
                    "min_v_ft": e.min_v_m / M_PER_FT,
                    "t_s": e.t_min_s,
                }
            )
        else:
            min_doc.append(
                {
                    "pair": pair(m.i, m.j),
                    "min_h_nm": m.min_h_m / M_PER_NM,
                    "min_v_ft": m.v_m / M_PER_FT,
                    "t_s": m.t_s,
                }
            )
    return {
        "h_nm": float(h_nm),
        "v_ft": float(v_ft),
        "lookahead_s": float(lookahead_s),
        "los_events": [
            {
                "pair": pair(e.i, e.j),
                "start_s": e.start_s,
                "end_s": e.end_s,
                "min_h_nm": e.min_h_m / M_PER_NM,
                "min_v_ft": e.min_v_m / M_PER_FT,
                "t_min_s": e.t_min_s,
            }
            for e in los
        ],
        "conflicts": [
            {
                "pair": pair(c.i, c.j),
                "first_detected_s": c.first_detected_s,
                "los_start_s": c.los_start_s,
                "warning_s": c.warning_s,
                "method": c.method,
                "last_detected_s": c.last_detected_s,
                "t_cpa_s": c.t_cpa_s,
                "d_cpa_nm": c.d_cpa_m / M_PER_NM,
                "t_in_s": c.t_in_s,
                "t_out_s": c.t_out_s,
            }
            for c in (*c_state, *c_intent)
        ],
        "min_separation": sorted(min_doc, key=lambda d: d["min_h_nm"]),
        "alert_quality": {
            "state": alert_quality(c_state, los),
            "intent": alert_quality(c_intent, los),
        },
        "tw_compliance": {a.id: tw_compliance(a.tw_crossings) for a in acs},
        "resolutions": resolutions_by_pair(log.events),
        "against_plan": {a.id: against_plan(a, params.get(a.id), log.events) for a in acs},
        "aircraft": ids,
        "time_s": [float(t[0]), float(t[-1])],
        "min_separation_range_nm": MIN_SEP_RANGE_NM,
    }


__all__ = [
    "Intent",
    "analyze_log",
    "ground_velocity",
    "intent",
    "intent_detections",
    "log_separation",
]
