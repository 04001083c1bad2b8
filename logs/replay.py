"""A run log replayed as a Rerun recording, on the ``sim_time`` timeline (and ``step``).

Entities (ENU metres, SI everywhere):

    world/aircraft/<id>              Points3D: the current position, coloured by the resolution
        state: the aircraft's palette colour when free, amber while a conflict is detected
        (no resolution yet), red while resolving (logs/resolution_state.py)
    world/aircraft/<id>/zone         Cylinders3D (wireframe): the protected zone, radius h/2 and
        half-height v/2 (two zones touching = the separation minima), only at the steps the
        aircraft is in conflict or resolving, an empty batch (nothing drawn) otherwise
    world/aircraft/<id>/trajectory   LineStrips3D (static): the whole true trajectory
    world/aircraft/<id>/horizon      LineStrips3D: the MPC's predicted horizon at each step
    world/aircraft/<id>/wind         Arrows3D: truth wind at the aircraft (WIND_ARROW_S s long)
    world/reference/<id>             LineStrips3D (static): the reference trajectory
    world/tw/<id>                    LineStrips3D (static): the TWs, 2-D windows in 3-D
    plots/<id>/error/{L,l,v}, plots/<id>/bound/{L,l,v}     |xi| and h (Fig. 5.4, 5.12); for
        the 2-norm programs plots/<id>/error/norm and plots/<id>/bound/norm (sqrt h)
    plots/<id>/tas, tas_ref [m/s]; gamma, phi, alpha [deg]; thrust [kN]; solve_ms [ms]
    plots/<id>/resolution_state      0 free, 1 conflict detected, 2 resolving

Everything time-varying goes in with ``send_columns`` (one call per entity and component).
"""

from __future__ import annotations

import numpy as np
import rerun as rr

from agents.units import M_PER_FT, M_PER_NM
from logs.reader import AircraftLog, RunLog
from logs.resolution_state import CONFLICT, FREE, RESOLVING, resolution_states

WIND_ARROW_S = 200.0  # arrow length per m/s of wind [m]
ZONE_M = (5.0 * M_PER_NM, 1000.0 * M_PER_FT)  # the default minima (h, v) of the zones [m]
PALETTE = np.array(
    [
        (31, 119, 180),
        (255, 127, 14),
        (44, 160, 44),
        (214, 39, 40),
        (148, 103, 189),
        (140, 86, 75),
        (227, 119, 194),
        (127, 127, 127),
        (188, 189, 34),
        (23, 190, 207),
    ],
    dtype=np.uint8,
)
AMBER = np.array((255, 191, 0), dtype=np.uint8)  # conflict detected, no resolution yet
RED = np.array((214, 39, 40), dtype=np.uint8)  # resolving


def tw_rectangles(plan: object) -> list[np.ndarray]:
    """Each TW as a closed 5-point rectangle: centred on its centre, in the plane normal to the
    reference velocity, half_width along the horizontal in-plane axis, half_height along z."""
    out = []
    for tw in plan.tws:
        c, n = np.asarray(tw.position_m), np.asarray(tw.normal)
        lat = np.array([-n[1], n[0], 0.0])
        norm = np.linalg.norm(lat)
        lat = lat / norm if norm > 1e-9 else np.array([1.0, 0.0, 0.0])
        up = np.array([0.0, 0.0, 1.0])
        w, h = tw.half_width_m, tw.half_height_m
        corners = [
            c + sw * w * lat + sh * h * up for sw, sh in ((-1, -1), (1, -1), (1, 1), (-1, 1))
        ]
        out.append(np.array([*corners, corners[0]]))
    return out


def _times(t: np.ndarray, steps: np.ndarray) -> list:
    return [rr.TimeColumn("sim_time", duration=t), rr.TimeColumn("step", sequence=steps)]


def _scalars(path: str, t: np.ndarray, steps: np.ndarray, values: np.ndarray) -> None:
    if len(t):
        rr.send_columns(path, indexes=_times(t, steps), columns=rr.Scalars.columns(scalars=values))


def state_colours(colour: np.ndarray, states: np.ndarray) -> np.ndarray:
    """(K, 3) uint8: ``colour`` where free, AMBER in conflict, RED while resolving."""
    out = np.tile(np.asarray(colour, dtype=np.uint8), (len(states), 1))
    out[states == CONFLICT] = AMBER
    out[states == RESOLVING] = RED
    return out


def log_zone(a: AircraftLog, states: np.ndarray, h_m: float, v_m: float) -> None:
    """The protected zone (radius h/2, length v: two zones touching = the minima) at the steps
    the aircraft is in conflict or resolving; an empty batch at the others clears it."""
    on = states != FREE
    if not on.any():
        return
    n = int(on.sum())
    cols = rr.Cylinders3D.columns(
        centers=a.state[on, 0:3],
        lengths=np.full(n, v_m),
        radii=np.full(n, h_m / 2),
        colors=np.where((states[on] == RESOLVING)[:, None], RED, AMBER),
        fill_mode=[rr.components.FillMode.MajorWireframe] * n,
    )
    rr.send_columns(
        f"world/aircraft/{a.id}/zone",
        indexes=_times(a.t, a.step),
        columns=cols.partition(on.astype(np.int64)),
    )


def log_aircraft(
    a: AircraftLog,
    colour: np.ndarray,
    states: np.ndarray | None = None,
    minima_m: tuple[float, float] | None = None,
) -> None:
    """One aircraft's entities; ``states`` (resolution_states on ``a.t``, default all free)
    colour its point, and with ``minima_m`` = (h, v) its protected zone is drawn."""
    base = f"world/aircraft/{a.id}"
    k1 = len(a.t)
    if k1 == 0:
        return
    states = np.full(k1, FREE) if states is None else np.asarray(states)
    rr.send_columns(
        base,
        indexes=_times(a.t, a.step),
        columns=rr.Points3D.columns(
            positions=a.state[:, 0:3],
            colors=state_colours(colour, states),
            radii=np.full(k1, 400.0),
        ),
    )
    if minima_m is not None:
        log_zone(a, states, *minima_m)
    rr.log(f"{base}/trajectory", rr.LineStrips3D([a.state[:, 0:3]], colors=[colour]), static=True)
    rr.send_columns(
        f"{base}/wind",
        indexes=_times(a.t, a.step),
        columns=rr.Arrows3D.columns(origins=a.state[:, 0:3], vectors=WIND_ARROW_S * a.wind_truth),
    )
    k = len(a.inputs)
    if k and a.predicted.shape[1]:
        strips = np.concatenate([a.state[:k, None, 0:3], a.predicted], axis=1)  # (K, M+1, 3)
        rr.send_columns(
            f"{base}/horizon",
            indexes=_times(a.t[:k], a.step[:k]),
            columns=rr.LineStrips3D.columns(strips=list(strips)),
        )
    if a.plan is not None:
        ref = np.reshape(a.plan.ref_position_m, (-1, 3))
        rr.log(
            f"world/reference/{a.id}",
            rr.LineStrips3D([ref], colors=[(colour * 0.6).astype(np.uint8)]),
            static=True,
        )
        rr.log(
            f"world/tw/{a.id}",
            rr.LineStrips3D(tw_rectangles(a.plan), colors=[colour]),
            static=True,
        )
    # time series
    plots = f"plots/{a.id}"
    tk, sk = a.t[1 : k + 1], a.step[1 : k + 1]  # xi at k+1 against the bound computed at k
    if k and a.bounds.shape[1]:
        b = a.bounds[:, 0, :]
        if b.shape[1] == 1:
            _scalars(f"{plots}/error/norm", tk, sk, np.linalg.norm(a.xi[1 : k + 1], axis=1))
            _scalars(f"{plots}/bound/norm", tk, sk, np.sqrt(np.maximum(b[:, 0], 0.0)))
        else:
            for j, name in enumerate("Llv"):
                _scalars(f"{plots}/error/{name}", tk, sk, np.abs(a.xi[1 : k + 1, j]))
                _scalars(f"{plots}/bound/{name}", tk, sk, b[:, j])
    _scalars(f"{plots}/tas", a.t, a.step, a.state[:, 3])
    _scalars(f"{plots}/tas_ref", a.t, a.step, np.linalg.norm(a.ref_velocity, axis=1))
    _scalars(f"{plots}/gamma", a.t, a.step, np.degrees(a.state[:, 5]))
    tc, sc = a.t[:k], a.step[:k]
    _scalars(f"{plots}/phi", tc, sc, np.degrees(a.inputs[:, 1]))
    _scalars(f"{plots}/thrust", tc, sc, a.inputs[:, 0] / 1e3)
    if a.plan is None or a.plan.model == "complex":
        _scalars(f"{plots}/alpha", tc, sc, np.degrees(a.inputs[:, 2]))
    _scalars(f"{plots}/solve_ms", tc, sc, a.solve_ms)
    _scalars(f"{plots}/resolution_state", a.t, a.step, states.astype(np.float64))


def log_run(log: RunLog, zone_m: tuple[float, float] = ZONE_M) -> None:
    """Log the whole run into the current recording; ``zone_m``: the separation minima (h, v)
    [m] the protected zones are drawn for (the CLI gives the log's scenario's)."""
    own: dict[str, list[dict]] = {}
    for e in log.events:
        own.setdefault(e["aircraft_id"], []).append(e)
    rr.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    for i, a in enumerate(log.aircraft.values()):
        states = resolution_states(own.get(a.id, []), a.id, a.t)
        log_aircraft(a, PALETTE[i % len(PALETTE)], states, zone_m)
    if log.events:
        t = np.array([e["t_s"] for e in log.events])
        steps = np.array([e["step"] for e in log.events])
        text = [f"{e['aircraft_id']}: {e['kind']}: {e['reason']}" for e in log.events]
        rr.send_columns("events", indexes=_times(t, steps), columns=rr.TextLog.columns(text=text))


def replay(
    log: RunLog,
    rrd: str | None = None,
    spawn: bool = False,
    serve_web: bool = False,
    web_port: int | None = None,
    grpc_port: int = 9876,
    zone_m: tuple[float, float] = ZONE_M,
) -> str | None:
    """Build the recording and send it to the chosen sinks: an .rrd file, a spawned native
    viewer, and/or a gRPC server on 127.0.0.1 with a web viewer (returns its URL; the caller
    keeps the process alive while it is watched); ``zone_m`` as in :func:`log_run`."""
    rec = rr.RecordingStream("twfleet", recording_id=log.run_id)
    sinks: list = []
    if rrd:
        sinks.append(rr.FileSink(rrd))
    if spawn:
        rr.spawn(connect=False)
        sinks.append(rr.GrpcSink())
    url = None
    if serve_web:
        server = rr.GrpcServerSink(bind_ip="127.0.0.1", port=grpc_port)
        sinks.append(server)
        url = server.uri
    if not sinks:
        raise ValueError("replay needs a sink: an .rrd path, spawn or serve_web")
    rr.set_sinks(*sinks, recording=rec)
    with rec:
        log_run(log, zone_m)
    if serve_web:
        rr.serve_web_viewer(web_port=web_port, open_browser=False, connect_to=url)
    else:
        rec.disconnect()
    return url


__all__ = [
    "AMBER",
    "RED",
    "WIND_ARROW_S",
    "log_aircraft",
    "log_run",
    "log_zone",
    "replay",
    "state_colours",
    "tw_rectangles",
]
