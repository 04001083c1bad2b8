"""The run's telemetry, published on the bus as protobuf messages (schemas: logs/proto/twfleet).

Keys (docs/telemetry.md):

    twfleet/<run>/clock                          Clock, at the start of every step
    twfleet/<run>/events                         Event (fallbacks, infeasibility, agents lost)
    twfleet/<run>/aircraft/<id>/plan             Plan, once at the start
    twfleet/<run>/aircraft/<id>/state            AircraftState, steps 0..K
    twfleet/<run>/aircraft/<id>/tracking         Tracking, steps 0..K (world)
    twfleet/<run>/aircraft/<id>/horizon          Horizon, steps 0..K-1 (agent)
    twfleet/<run>/aircraft/<id>/control          Control, steps 0..K-1 (agent: its proposal)
    twfleet/<run>/aircraft/<id>/applied          Applied, steps 0..K-1 (world: what it flew)
    twfleet/<run>/aircraft/<id>/traffic          Traffic, steps 0..K-1 (agent)
    twfleet/<run>/aircraft/<id>/report           AgentReport, at the end (agent)
    twfleet/<run>/report                         AgentReport of the world, at the end
    twfleet/<run>/aircraft/<id>/wind_samples     WindSamples, steps 0..K-1
    twfleet/<run>/aircraft/<id>/tw_crossing      TWCrossing, when the aircraft crosses a TW plane
    twfleet/<run>/aircraft/<id>/location         foxglove.LocationFix (geodetic, WGS84)
    twfleet/<run>/aircraft/<id>/pose             foxglove.PoseInFrame (frame "enu")

Everything is SI and ENU (heading from the x axis counter-clockwise) except the Foxglove
messages, which follow Foxglove's conventions (degrees for lat/lon, heading from the local
(true) north clockwise in LocationFix.heading; geodetic positions by comms.geodetic: the
altitude is the origin's plus z).
"""

from __future__ import annotations

import re
from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from comms.bus import Bus
from comms.geodetic import azimuths_deg, enu_to_geodetic, local_axes
from comms.keys import aircraft_key, run_key
from logs import schema as S
from logs.recorder import sim_ns

Array = NDArray[np.float64]
RUN_ID = re.compile(r"[A-Za-z0-9_.\-]+\Z")


def _state(msg: object, s: Array) -> None:
    msg.x_m, msg.y_m, msg.z_m = float(s[0]), float(s[1]), float(s[2])
    msg.tas_ms, msg.heading_rad, msg.path_angle_rad = float(s[3]), float(s[4]), float(s[5])
    msg.mass_kg = float(s[6])


def zyx_quaternions(yaw: Array, pitch: Array, roll: Array) -> Array:
    """Quaternions (K, 4) (x, y, z, w) of the intrinsic Z-Y-X rotations by yaw, pitch, roll
    (K,) [rad]: qz(yaw) qy(pitch) qx(roll) in closed form, as scipy's
    ``Rotation.from_euler("ZYX", ...).as_quat()`` gives them (a test pins the two), without
    its ~0.15 ms per call, paid at every step of a small fleet."""
    cy, sy = np.cos(0.5 * yaw), np.sin(0.5 * yaw)
    cp, sp = np.cos(0.5 * pitch), np.sin(0.5 * pitch)
    cr, sr = np.cos(0.5 * roll), np.sin(0.5 * roll)
    return np.column_stack([
        cy * cp * sr - sy * sp * cr,
        cy * sp * cr + sy * cp * sr,
        sy * cp * cr - cy * sp * sr,
        cy * cp * cr + sy * sp * sr,
    ])  # fmt: skip


class Publisher:
    """Publishes one run's messages. ``origin`` (lat_deg, lon_deg, alt_m) places the ENU frame
    for the geodetic LocationFix; ``wind_samples`` is how many of the MPC's wind scenarios each
    step records."""

    def __init__(
        self,
        bus: Bus,
        run_id: str,
        ids: list[str],
        origin: tuple[float, float, float],
        *,
        wind_samples: int = 4,
        on_event: Callable[[float, str, str, str], None] | None = None,
    ) -> None:
        if not RUN_ID.match(run_id):
            raise ValueError(f"run id {run_id!r} must be letters, digits, '_', '.' or '-'")
        self.bus, self.run_id, self.ids = bus, run_id, list(ids)
        self.origin = origin
        self.wind_samples = int(wind_samples)
        self.published = 0  # messages published (the recorder must hold as many)
        self.on_event = on_event  # called with each event as it is published
        self._keys = {
            i: {
                c: aircraft_key(run_id, i, c)
                for c in (
                    "plan",
                    "state",
                    "tracking",
                    "horizon",
                    "control",
                    "applied",
                    "traffic",
                    "report",
                    "wind_samples",
                    "tw_crossing",
                    "location",
                    "pose",
                )
            }
            for i in self.ids
        }

    def _pub(self, key: str, msg: object) -> None:
        self.bus.publish(key, msg.SerializeToString())
        self.published += 1

    def clock(self, t: float, k: int) -> None:
        self._pub(run_key(self.run_id, "clock"), S.Clock(t_s=t, step=k))

    def event(self, t: float, k: int, aircraft_id: str, kind: str, reason: str) -> None:
        if self.on_event is not None:
            self.on_event(t, aircraft_id, kind, reason)
        self._pub(
            run_key(self.run_id, "events"),
            S.Event(t_s=t, step=k, aircraft_id=aircraft_id, kind=kind, reason=reason),
        )

    def plan(self, aircraft_id: str, msg: object) -> None:
        self._pub(self._keys[aircraft_id]["plan"], msg)

    def states(
        self,
        t: float,
        k: int,
        true: Array,
        measured: Array,
        wind: Array,
        roll: Array,
        geodetic: tuple[Array, Array, Array] | None = None,
        axes: Array | None = None,
    ) -> None:
        """State, LocationFix and PoseInFrame of every aircraft at step k (roll = applied phi).
        ``geodetic``: (lat, lon, alt) of ``true``'s positions and ``axes`` their
        comms.geodetic.local_axes, if the caller has them. LocationFix.heading is true: from
        the local north at the aircraft's latitude/longitude."""
        lat, lon, alt = enu_to_geodetic(true[:, 0:3], self.origin) if geodetic is None else geodetic
        if axes is None:
            axes = local_axes(lat, lon, self.origin)
        heading = azimuths_deg(axes, np.column_stack([np.cos(true[:, 4]), np.sin(true[:, 4])]))
        quat = zyx_quaternions(true[:, 4], -true[:, 5], roll)
        east_north = true[:, 3] * np.cos(true[:, 5])
        sec, nsec = divmod(sim_ns(t), 1_000_000_000)
        for i, aid in enumerate(self.ids):
            keys = self._keys[aid]
            m = S.AircraftState(t_s=t, step=k, aircraft_id=aid)
            _state(m.true_state, true[i])
            _state(m.measured, measured[i])
            m.wind_ms.extend(wind[i].tolist())
            self._pub(keys["state"], m)
            fix = S.LocationFix(
                frame_id=aid,
                latitude=float(lat[i]),
                longitude=float(lon[i]),
                altitude=float(alt[i]),
                position_covariance_type=0,
                heading=float(heading[i]),
            )
            fix.timestamp.seconds, fix.timestamp.nanos = sec, nsec
            fix.velocity.x = float(east_north[i] * np.cos(true[i, 4]))
            fix.velocity.y = float(east_north[i] * np.sin(true[i, 4]))
            fix.velocity.z = float(true[i, 3] * np.sin(true[i, 5]))
            self._pub(keys["location"], fix)
            pose = S.PoseInFrame(frame_id="enu")
            pose.timestamp.seconds, pose.timestamp.nanos = sec, nsec
            p, q = pose.pose.position, pose.pose.orientation
            p.x, p.y, p.z = float(true[i, 0]), float(true[i, 1]), float(true[i, 2])
            q.x, q.y, q.z, q.w = (float(v) for v in quat[i])
            self._pub(keys["pose"], pose)

    def tracking(
        self, t: float, k: int, aircraft_id: str, ref_pos: Array, ref_vel: Array, xi: Array
    ) -> None:
        m = S.Tracking(t_s=t, step=k, aircraft_id=aircraft_id)
        m.ref_position_m.extend(ref_pos.tolist())
        m.ref_velocity_ms.extend(ref_vel.tolist())
        m.xi_m.extend(xi.tolist())
        self._pub(self._keys[aircraft_id]["tracking"], m)

    def horizon(
        self, t: float, k: int, aircraft_id: str, bounds: Array, predicted: Array | None
    ) -> None:
        m = S.Horizon(t_s=t, step=k, aircraft_id=aircraft_id, bound_columns=int(bounds.shape[1]))
        m.bounds.extend(bounds.ravel().tolist())
        if predicted is not None:
            m.predicted_m.extend(predicted.ravel().tolist())
        self._pub(self._keys[aircraft_id]["horizon"], m)

    def report(self, aircraft_id: str | None, published: int, counts: object) -> None:
        """An AgentReport (a MAVLink decoder's DropCounts, and the telemetry published) on the
        aircraft's ``report`` channel, or on the run's for the world (aircraft_id None)."""
        msg = S.AgentReport(
            aircraft_id=aircraft_id or "",
            telemetry_published=published,
            frames_accepted=counts.frames,
            **{f"dropped_{k}": v for k, v in counts.dropped.items()},
        )
        self.publish_message(aircraft_id, "report", msg)

    def publish_message(self, aircraft_id: str | None, channel: str, msg: object) -> None:
        """Any message on an aircraft's channel (or a run-wide one with aircraft_id None)."""
        key = (
            run_key(self.run_id, channel)
            if aircraft_id is None
            else self._keys[aircraft_id][channel]
        )
        self._pub(key, msg)

    def control(self, t: float, k: int, aircraft_id: str, model: str, **f: object) -> None:
        inputs = np.asarray(f.pop("inputs"), dtype=float)
        m = S.Control(t_s=t, step=k, aircraft_id=aircraft_id)
        m.thrust_n, m.bank_rad = float(inputs[0]), float(inputs[1])
        if model == "simple":
            m.path_angle_cmd_rad, m.path_angle_rate_rads = float(inputs[2]), float(inputs[3])
        else:
            m.alpha_rad = float(inputs[2])
        m.u.extend(np.asarray(f.pop("u"), dtype=float).tolist())
        for name, value in f.items():
            setattr(m, name, value)
        self._pub(self._keys[aircraft_id]["control"], m)

    def applied(
        self, t: float, k: int, aircraft_id: str, inputs: Array, u: Array, source: str
    ) -> None:
        """What the world integrated for the aircraft over step k (the log's truth)."""
        m = S.Applied(t_s=t, step=k, aircraft_id=aircraft_id, source=source)
        m.inputs.extend(np.asarray(inputs, dtype=float).tolist())
        m.u.extend(np.asarray(u, dtype=float).tolist())
        self._pub(self._keys[aircraft_id]["applied"], m)

    def wind(self, t: float, k: int, aircraft_id: str, winds: Array) -> None:
        sel = winds[: self.wind_samples]
        m = S.WindSamples(
            t_s=t, step=k, aircraft_id=aircraft_id, n_samples=len(sel), horizon=winds.shape[1]
        )
        m.wind_ms.extend(sel.ravel().tolist())
        self._pub(self._keys[aircraft_id]["wind_samples"], m)

    def tw_crossing(self, aircraft_id: str, k: int, crossing: dict) -> None:
        self._pub(
            self._keys[aircraft_id]["tw_crossing"],
            S.TWCrossing(step=k, aircraft_id=aircraft_id, **crossing),
        )


__all__ = ["RUN_ID", "Publisher"]
