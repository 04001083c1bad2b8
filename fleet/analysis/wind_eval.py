"""One-step wind-prediction error of the MPC-side wind models against the truth (Fig. 5.5-5.7).

A closed loop is flown (its own controller with its own wind model); in parallel, each model is
fed the same reconstructed winds (5.6) and asked for its one-step-ahead mean of the stochastic
wind; the error is measured against what the next reconstruction shows, which in the linearized
plant is the truth wind averaged over the step.
"""

from __future__ import annotations

import numpy as np

from agents.models import linear_state
from agents.wind_ar import ARRLS, reconstruct_wind
from agents.wind_field_models import FieldModel, FieldReconstruction, ar1_parameters
from fleet.analysis.summary import RunRecord
from fleet.scenario import Scenario


def one_step_errors(scenario: Scenario, rec: RunRecord, warmup: int = 10) -> dict[str, np.ndarray]:
    """RMS one-step prediction error (3,) [m/s] of each model over the run in ``rec``.

    The deterministic part is the forecast at the aircraft, the same for every model, so the
    comparison is between the stochastic models: 'ar-rls' (5.7)-(5.8), 'field' (5.10)-(5.11),
    'ar1' (5.12) and 'none' (stochastic part predicted as zero)."""
    from fleet.world.wind.build import build_truth_wind

    ac = scenario.aircraft[0]
    ts = ac.controller.ts_s
    fc = build_truth_wind(scenario).forecast
    x = linear_state(rec.states)
    w = reconstruct_wind(x[:-1], x[1:], rec.u, ts)  # (K, 3): step-averaged wind
    wf = np.zeros_like(w)
    if fc is not None:
        wf = np.array([fc.sample(rec.states[k : k + 1, 0:3], rec.t[k])[0] for k in range(len(w))])
    ws = w - wf
    ar = ARRLS(ac.controller.ar_order, ac.controller.forgetting)
    field = FieldReconstruction(FieldModel())
    err = {k: [] for k in ("ar-rls", "field", "ar1", "none")}
    for k in range(len(ws)):
        if k >= warmup:
            pred_ar = np.einsum("ci,ci->c", ar.regressor(ar.history), ar.theta)
            pos = rec.states[k, 0:3]
            a, _ = ar1_parameters(FieldModel(), rec.states[k - 1, 0:3], pos, ts)
            pred_ar1 = a * ws[k - 1]
            mean_field = _field_mean(field, pos, rec.t[k])
            err["ar-rls"].append(ws[k] - pred_ar)
            err["field"].append(ws[k] - mean_field)
            err["ar1"].append(ws[k] - pred_ar1)
            err["none"].append(ws[k])
        ar.update(ws[k])
        field.update(rec.states[k, 0:3], rec.t[k], ws[k])
    return {k: np.sqrt(np.mean(np.square(v), axis=0)) for k, v in err.items()}


def _field_mean(field: FieldReconstruction, pos: np.ndarray, t: float) -> np.ndarray:
    """Conditional mean of (5.10)-(5.11) at one point (no sampling)."""
    pp = np.array([p for p, _, _ in field.past])
    tp = np.array([tt for _, tt, _ in field.past])
    wp = np.array([w for _, _, w in field.past])
    cov_h, cov_z = field.model.covariance(np.vstack([pp, pos[None]]), np.append(tp, t))
    out = np.empty(3)
    for comps, cov in (((0, 1), cov_h), ((2,), cov_z)):
        n = len(pp)
        gain = np.linalg.solve(cov[:n, :n] + 1e-10 * np.eye(n) * cov[0, 0], cov[n, :n])
        for c in comps:
            out[c] = gain @ wp[:, c]
    return out
