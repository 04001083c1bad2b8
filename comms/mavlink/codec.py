"""The MAVLink 2 codec: the world's aircraft as standard messages (HEARTBEAT, ADSB_VEHICLE,
GLOBAL_POSITION_INT, ATTITUDE, VFR_HUD) and the twfleet dialect (TWFLEET_STATE, _COMMAND,
_MPC_STATUS, _TW, _INTENT + _INTENT_PATH), with MAVLink 2 signing; a decoder that drops and
counts every frame that is garbage, truncated, fails its CRC, is unsigned or wrongly signed
when signing is on, or is of an unknown message; an intent's messages assembled into one
value (``assemble_intent``).

Units and frames change here and nowhere else: the simulator's ENU frame (heading psi from east,
counter-clockwise) becomes MAVLink's NED conventions (headings from north, clockwise; vx north,
vy east, vz down), degE7, mm, cm/s, cdeg. Geodetic positions: comms.geodetic.
"""

from __future__ import annotations

import math
import time
import zlib
from collections.abc import Callable, Sequence
from dataclasses import KW_ONLY, dataclass, field
from typing import Protocol, TypeVar

import numpy as np

from comms.geodetic import enu_to_geodetic, local_axes
from comms.mavlink.dialect import mavlink as M
from comms.mavlink.drops import DROP_REASONS
from comms.mavlink.frame_decode import decode_frame
from comms.mavlink.frame_encode import encode_frame

# MAVLink 2 signing timestamps: units of 10 us since 2015-01-01 00:00:00 UTC
_EPOCH_2015 = 1420070400.0
SIGNED = M.MAVLINK_IFLAG_SIGNED

ADSB_FLAGS = (
    M.ADSB_FLAGS_VALID_COORDS
    | M.ADSB_FLAGS_VALID_ALTITUDE
    | M.ADSB_FLAGS_VALID_HEADING
    | M.ADSB_FLAGS_VALID_VELOCITY
    | M.ADSB_FLAGS_VALID_CALLSIGN
    | M.ADSB_FLAGS_SIMULATED
)


def icao_address(aircraft_id: str) -> int:
    """A stable 24-bit ICAO address from the id (CRC-32 folded to 24 bits, never 0 or all
    ones, which mean 'none')."""
    a = zlib.crc32(aircraft_id.encode()) & 0xFFFFFF
    return a if a not in (0, 0xFFFFFF) else 0x100001


def callsign(aircraft_id: str) -> str:
    """The id as a callsign: upper case, letters and digits, at most 8 characters."""
    return "".join(c for c in aircraft_id.upper() if c.isalnum())[:8] or "TWFLEET"


def system_ids(index: int) -> tuple[int, int]:
    """(system id, component id) of the aircraft at ``index`` (unique up to 62,500 aircraft;
    the signing streams are keyed by them)."""
    return 1 + index % 250, 1 + index // 250


def signing_timestamp(now: float | None = None) -> int:
    return int(((time.time() if now is None else now) - _EPOCH_2015) * 1e5)


def _clip(v: float, lo: int, hi: int) -> int:
    return int(min(max(round(v), lo), hi))


INTENT_CHUNK = 6  # horizon steps per TWFLEET_INTENT_PATH (36 bytes each; 227 of 255 bytes)
INTENT_IDS = frozenset(
    (
        M.MAVLINK_MSG_ID_TWFLEET_INTENT,
        M.MAVLINK_MSG_ID_TWFLEET_INTENT_PATH,
        M.MAVLINK_MSG_ID_TWFLEET_RESOLUTION,
    )
)
RESOLUTIONS_MAX = 255  # TWFLEET_INTENT.resolutions is a uint8
_F32_MAX = float(np.finfo(np.float32).max)


def _f32(v: float) -> float:
    """A bound for a float field: beyond float32's range it is +-inf (struct would refuse)."""
    return v if abs(v) <= _F32_MAX or v != v else math.copysign(math.inf, v)


class IntentLike(Protocol):
    """What MavEncoder.intent packs (agents.traffic.Intent is one; comms imports nothing of
    the agents)."""

    icao: int
    step: int
    t_s: float
    ts_s: float
    positions: np.ndarray  # (M, 3) ENU [m] at t_s + i ts_s, i = 1..M
    bounds: np.ndarray  # (M, 3) [m]
    two_norm: bool
    next_tw: tuple[int, float, float, float, float] | None  # (index, t, x, y, z)
    # the conflicts it resolves: (intruder ICAO address, t began, t_in, t_out [s], nx, ny, nz,
    # the plane's offset [m] at t_s and its rate [m/s])
    resolutions: Sequence[tuple[int, float, float, float, float, float, float, float, float]]


class MavEncoder:
    """Packs frames for one source (an aircraft's system id). With ``key`` (32 bytes) every
    frame is signed, on ``link_id``."""

    def __init__(
        self, sysid: int, compid: int = 1, key: bytes | None = None, link_id: int = 0
    ) -> None:
        self.mav = M.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        if key is not None:
            if len(key) != 32:
                raise ValueError(f"a MAVLink 2 signing key has 32 bytes, got {len(key)}")
            self.mav.signing.secret_key = bytes(key)
            self.mav.signing.sign_outgoing = True
            self.mav.signing.link_id = link_id
            self.mav.signing.timestamp = signing_timestamp()

    def pack(self, msg: object) -> bytes:
        return bytes(msg.pack(self.mav))

    def frame(self, msgtype: type, *args: object) -> bytes:
        """``pack(msgtype(*args))``, byte for byte, without the message object
        (comms.mavlink.frame_encode)."""
        return encode_frame(self.mav, msgtype, *args)

    def sync(self, now: int | None = None) -> None:
        """Move the signing timestamp up to the wall clock (``now``: a signing_timestamp()
        already read). pymavlink counts it up by one a frame from the encoder's creation, and
        a receiver refuses a stream it meets for the first time more than a minute behind the
        newest timestamp it has seen: encoders created minutes apart (agents planning before
        the world steps) must not start their streams that far apart."""
        sig = self.mav.signing
        if sig.sign_outgoing:
            t = signing_timestamp() if now is None else now
            if t > sig.timestamp:
                sig.timestamp = t

    def heartbeat(self) -> bytes:
        return self.frame(
            M.MAVLink_heartbeat_message,
            M.MAV_TYPE_FIXED_WING,
            M.MAV_AUTOPILOT_GENERIC,
            M.MAV_MODE_FLAG_SAFETY_ARMED | M.MAV_MODE_FLAG_GUIDED_ENABLED,
            0,
            M.MAV_STATE_ACTIVE,
        )

    def state(self, step: int, t: float, s: np.ndarray) -> bytes:
        """TWFLEET_STATE: the exact state (7,) for the lockstep."""
        return self.frame(M.MAVLink_twfleet_state_message, step, t, *(float(v) for v in s[:7]))

    def command(self, step: int, inputs: np.ndarray, u: np.ndarray, status: int) -> bytes:
        return self.frame(
            M.MAVLink_twfleet_command_message,
            step, *(float(v) for v in inputs[:4]), *(float(v) for v in u[:3]), status,
        )  # fmt: skip

    def mpc_status(
        self,
        step: int,
        solve_ms: float,
        bound1_m: float,
        n: int,
        cuts: int,
        iters: int,
        status: int,
    ) -> bytes:
        return self.frame(
            M.MAVLink_twfleet_mpc_status_message,
            step, solve_ms, bound1_m, min(n, 65535), min(cuts, 65535), min(iters, 65535), status,
        )  # fmt: skip

    def tw(self, index: int, count: int, t: float, pos: np.ndarray, hw: float, hh: float) -> bytes:
        return self.frame(
            M.MAVLink_twfleet_tw_message, t, *(float(v) for v in pos), hw, hh, index, count
        )

    def intent(self, it: IntentLike) -> bytes:
        """The frames of one intent: TWFLEET_INTENT, then ceil(M / 6) TWFLEET_INTENT_PATH
        in horizon order, then a TWFLEET_RESOLUTION per conflict it resolves. Positions go as
        doubles (exact), bounds and normals as floats."""
        pos = np.asarray(it.positions, dtype=float)
        b = np.asarray(it.bounds, dtype=float)
        m = len(pos)
        if pos.shape != (m, 3) or b.shape != (m, 3) or not 1 <= m <= 65535:
            raise ValueError(
                f"an intent has (M, 3) positions and bounds; got {pos.shape}, {b.shape}"
            )
        nt = it.next_tw
        tw = (0, 0.0, 0.0, 0.0, 0.0) if nt is None else (int(nt[0]), *(float(v) for v in nt[1:5]))
        if not 0 <= tw[0] <= 255:
            raise ValueError(f"a TW index is 1..255; got {tw[0]}")
        res = list(getattr(it, "resolutions", ()))
        if len(res) > RESOLUTIONS_MAX:
            raise ValueError(f"an intent carries at most {RESOLUTIONS_MAX} resolutions; got "
                             f"{len(res)}")  # fmt: skip
        kind = M.TWFLEET_BOUND_TWO_NORM if it.two_norm else M.TWFLEET_BOUND_COMPONENTWISE
        icao, step = int(it.icao), int(it.step)
        b1 = [_f32(v) for v in b[0].tolist()]
        out = [
            self.frame(
                M.MAVLink_twfleet_intent_message,
                icao, step, float(it.t_s), float(it.ts_s), m, kind, *b1, tw[0], *tw[1:], len(res),
            )
        ]  # fmt: skip
        pad = [0.0] * INTENT_CHUNK
        for i0 in range(0, m, INTENT_CHUNK):
            n = min(INTENT_CHUNK, m - i0)
            p, h = pos[i0 : i0 + n].T.tolist(), b[i0 : i0 + n].T.tolist()
            cols = [c + pad[n:] for c in p] + [[_f32(v) for v in c] + pad[n:] for c in h]
            out.append(self.frame(M.MAVLink_twfleet_intent_path_message, icao, step, i0 + 1, n,
                                  *cols))  # fmt: skip
        for r in res:
            out.append(self.frame(M.MAVLink_twfleet_resolution_message, icao, step, int(r[0]),
                                  *(float(v) for v in r[1:9])))  # fmt: skip
        return b"".join(out)


@dataclass
class TrafficReport:
    """What a ground station (or another agent) learns from one ADSB_VEHICLE."""

    icao: int
    callsign: str
    lat_deg: float
    lon_deg: float
    _: KW_ONLY
    alt_m: float
    heading_deg: float
    hor_velocity_ms: float
    ver_velocity_ms: float
    tslc_s: int
    flags: int


def aircraft_frames(
    enc: MavEncoder,
    aircraft_id: str,
    t: float,
    state: np.ndarray,
    wind: np.ndarray,
    thrust_ratio: float,
    bank: float,
    alpha: float,
    origin: tuple[float, float, float],
    traffic_only: bool = False,
    geodetic: tuple[float, float, float] | None = None,
    axes: np.ndarray | None = None,
) -> list[bytes]:
    """HEARTBEAT, ADSB_VEHICLE, GLOBAL_POSITION_INT, ATTITUDE and VFR_HUD of one aircraft
    (with ``traffic_only`` the first two: what a ground station needs for the traffic).

    Headings and courses are true, as MAVLink defines them: from the local north at the
    aircraft's latitude/longitude, clockwise (comms.geodetic.azimuths_deg; the origin's north
    is turned from it by the meridian convergence, 1.34 deg at 150 km east of 45 deg N).
    ADSB_VEHICLE: heading = course over ground (the direction of the ground velocity, psi
    plus the wind's drift), velocities over ground (air velocity plus the wind).
    GLOBAL_POSITION_INT: NED velocities (local north and east); relative_alt = z; hdg = the true
    heading of psi. ATTITUDE: roll = phi, pitch = gamma + alpha (alpha = 0 for the simple
    model), yaw = the true heading.

    ``geodetic``: the aircraft's (lat [deg], lon [deg], alt [m]) and ``axes`` its
    comms.geodetic.local_axes (2, 2) if already known (a fleet's convert in one call), else
    computed from ``state`` here."""
    x, y, z, v, psi, gam = state[:6].tolist()
    if geodetic is None:
        la, lo, al = enu_to_geodetic(state[None, 0:3], origin)
        geodetic = (float(la[0]), float(lo[0]), float(al[0]))
    lat, lon, alt_m = geodetic
    if axes is None:
        axes = local_axes(np.array([lat]), np.array([lon]), origin)[0]
    lat_e7, lon_e7 = int(round(lat * 1e7)), int(round(lon * 1e7))
    w = np.asarray(wind, dtype=float).tolist()
    cg = math.cos(gam)
    gnd = (v * cg * math.cos(psi) + w[0], v * cg * math.sin(psi) + w[1], v * math.sin(gam) + w[2])
    # comms.geodetic.azimuths_deg in Python floats (one aircraft: numpy's per-call cost)
    (ex, ey), (nx, ny) = axes.tolist()  # local (east, north) = axes @ (x, y)
    cp, sp = math.cos(psi), math.sin(psi)
    hdg = math.degrees(math.atan2(ex * cp + ey * sp, nx * cp + ny * sp)) % 360.0
    gs = math.hypot(gnd[0], gnd[1])
    cog = hdg
    g_east, g_north = gnd[0], gnd[1]  # the ground velocity along the local east and north
    if gs > 0:
        le, ln = ex * gnd[0] + ey * gnd[1], nx * gnd[0] + ny * gnd[1]
        cog = math.degrees(math.atan2(le, ln)) % 360.0
        scale = gs / math.hypot(le, ln)  # the ground speed kept: axes is not quite orthonormal
        g_east, g_north = le * scale, ln * scale
    ms = int(t * 1000) & 0xFFFFFFFF
    traffic = [
        enc.heartbeat(),
        enc.frame(
            M.MAVLink_adsb_vehicle_message,
            icao_address(aircraft_id),
            lat_e7,
            lon_e7,
            M.ADSB_ALTITUDE_TYPE_GEOMETRIC,
            int(round(alt_m * 1000)),
            _clip(cog * 100, 0, 35999),
            _clip(gs * 100, 0, 65535),
            _clip(gnd[2] * 100, -32768, 32767),
            callsign(aircraft_id).encode(),
            M.ADSB_EMITTER_TYPE_HEAVY,
            1,
            ADSB_FLAGS,
            0,
        ),
    ]
    if traffic_only:
        return traffic
    yaw = math.radians(hdg)
    yaw = yaw - 2 * math.pi if yaw > math.pi else yaw
    return [
        *traffic,
        enc.frame(
            M.MAVLink_global_position_int_message,
            ms,
            lat_e7,
            lon_e7,
            int(round(alt_m * 1000)),
            int(round(z * 1000)),
            _clip(g_north * 100, -32768, 32767),
            _clip(g_east * 100, -32768, 32767),
            _clip(-gnd[2] * 100, -32768, 32767),
            _clip(hdg * 100, 0, 35999),
        ),
        enc.frame(M.MAVLink_attitude_message, ms, bank, gam + alpha, yaw, 0.0, 0.0, 0.0),
        enc.frame(
            M.MAVLink_vfr_hud_message,
            v,
            gs,
            _clip(hdg, 0, 359),
            _clip(100 * thrust_ratio, 0, 100),
            alt_m,
            gnd[2],
        ),  # fmt: skip
    ]


@dataclass
class DropCounts:
    frames: int = 0  # accepted
    dropped: dict[str, int] = field(default_factory=lambda: dict.fromkeys(DROP_REASONS, 0))

    @property
    def total_dropped(self) -> int:
        return sum(self.dropped.values())

    def as_dict(self) -> dict[str, int]:
        return {"accepted": self.frames, **self.dropped}


def split_frames(payload: bytes) -> list[bytes] | None:
    """The MAVLink frames a payload is made of, by their headers alone; None unless it is a
    clean run of whole frames (then the full parser finds and counts what is wrong)."""
    out, i, n = [], 0, len(payload)
    while i < n:
        magic = payload[i]
        if magic == 0xFD and i + 3 <= n:
            size = 12 + payload[i + 1] + (13 if payload[i + 2] & SIGNED else 0)
        elif magic == 0xFE and i + 2 <= n:
            size = 8 + payload[i + 1]
        else:
            return None
        if i + size > n:
            return None
        out.append(payload[i : i + size])
        i += size
    return out


class FrameCache:
    """Frames decoded once per process: every decoder with this cache (and the same key) that
    meets a frame another one already accepted takes that decoding, after its own check that
    the frame is not a replay on its signing stream. In a fleet every agent receives every
    other aircraft's ADSB_VEHICLE: K decodes per step instead of K^2. ``table(tag)`` memoizes
    what receivers compute from a decoded message (the TrafficReport, its ENU position). The
    cache forgets everything once it holds ``max_frames`` (frames are unique per step)."""

    def __init__(self, key: bytes | None = None, max_frames: int = 200_000) -> None:
        self.key = None if key is None else bytes(key)
        self.max_frames = int(max_frames)
        self._msgs: dict[bytes, object] = {}
        self._derived: dict[str, dict[int, object]] = {}  # tag -> id(message) -> value
        self.hits = 0
        self.misses = 0

    def put(self, frame: bytes, msg: object) -> None:
        if len(self._msgs) >= self.max_frames:
            self._msgs.clear()
            for table in self._derived.values():
                table.clear()
        self._msgs[frame] = msg

    def table(self, tag: str) -> dict[int, object]:
        """The memo of ``tag``: id(cached message) -> what was derived from it. The messages
        stay alive (and their ids unique) while the cache holds them; cleared with them."""
        return self._derived.setdefault(tag, {})

    def set_derived(self, msg: object, tag: str, value: object) -> None:
        self.remember(tag, id(msg), value)

    def remember(self, tag: str, key: object, value: object) -> None:
        """``value`` under ``key`` in memo ``tag`` (a key made of cached messages' ids), while
        the memo is under twice ``max_frames``."""
        table = self.table(tag)
        if len(table) < 2 * self.max_frames:
            table[key] = value


class MavDecoder:
    """Parses the frames of one bus payload. With ``key``, only frames signed with it (and
    newer than the last seen on their stream) are accepted. Every payload is parsed on its
    own, so a truncated frame cannot eat the next payload's. With ``cache`` (a FrameCache of
    the same key) each frame another decoder of this process accepted is taken from it."""

    def __init__(self, key: bytes | None = None, cache: FrameCache | None = None) -> None:
        self.mav = M.MAVLink(None)
        self.mav.robust_parsing = True
        if key is not None:
            self.mav.signing.secret_key = bytes(key)
            self.mav.signing.timestamp = 0
        self.signed = key is not None
        self.counts = DropCounts()
        if cache is not None and cache.key != (None if key is None else bytes(key)):
            raise ValueError("a FrameCache is shared by decoders of one signing key only")
        self.cache = cache

    def decode(self, payload: bytes) -> list:
        frames = split_frames(payload)
        if frames is None:
            return self._parse(payload)
        cache, out = self.cache, []
        known = cache._msgs if cache is not None else {}
        signed = self.signed
        sig = self.mav.signing
        streams = sig.stream_timestamps
        hits = accepted = replays = 0
        for f in frames:  # the hot loop of a fleet: every agent, every aircraft in range
            msg = known.get(f)
            if msg is None or (signed and not f[2] & SIGNED):
                if msg is None:
                    if cache is not None:
                        cache.misses += 1
                    msg = decode_frame(f, sig)  # a clean frame; None: pymavlink judges it
                    if msg is not None:
                        if cache is not None:
                            cache.put(f, msg)
                        accepted += 1
                        out.append(msg)
                        continue
                else:
                    hits += 1
                got = self._parse(f)
                if len(got) == 1 and cache is not None:
                    cache.put(f, got[0])
                out += got
                continue
            hits += 1
            if signed:
                # the replay check pymavlink's check_signature makes, on this decoder's
                # streams: the signing timestamp must be newer than the last one of its
                # stream (a new stream at most a minute behind the newest seen); the stream
                # (link id, system, component) is read from the signed MAVLink 2 frame: the
                # header's bytes 5 and 6 are msg.get_srcSystem() and get_srcComponent()
                ts = int.from_bytes(f[-12:-6], "little")
                stream = (f[-13], f[5], f[6])
                last = streams.get(stream)
                if (last is not None and ts <= last) or (
                    last is None and ts + 6_000_000 < sig.timestamp
                ):
                    replays += 1  # a replay: what pymavlink's check says of it
                    continue
                streams[stream] = ts
                if ts > sig.timestamp:
                    sig.timestamp = ts
            accepted += 1
            out.append(msg)
        if cache is not None:
            cache.hits += hits
        self.counts.frames += accepted
        if replays:
            self.counts.dropped["bad_signature"] += replays
        return out

    def drop(self, reason: str) -> None:
        self.counts.dropped[reason] += 1

    def reject(self, reason: str, n: int = 1) -> None:
        """Drop ``n`` frames ``decode`` accepted but the caller refuses (e.g.
        ``wrong_source``)."""
        self.counts.frames -= n
        self.counts.dropped[reason] += n

    def _parse(self, payload: bytes) -> list:
        m = self.mav
        m.buf, m.buf_index = bytearray(), 0
        m.expected_length = M.HEADER_LEN_V1 + 2
        m.have_prefix_error = False
        out = []
        try:
            msgs = m.parse_buffer(payload) or []
        except Exception:  # robust parsing should not raise; if it does, it is garbage
            self.drop("garbage")
            return out
        for msg in msgs:
            mid = msg.get_msgId()
            if mid == M.MAVLINK_MSG_ID_BAD_DATA:
                reason = str(getattr(msg, "reason", ""))
                data = bytes(getattr(msg, "data", b""))
                if "signature" in reason.lower():
                    signed = len(data) > 2 and data[0] == 0xFD and data[2] & SIGNED
                    self.drop("bad_signature" if signed else "unsigned")
                elif "crc" in reason.lower():
                    self.drop("bad_crc")
                else:
                    self.drop("garbage")
            elif msg.get_type().startswith("UNKNOWN"):
                self.drop("unknown")
            else:
                self.counts.frames += 1
                out.append(msg)
        if m.buf_len() > 0:  # a frame cut short at the end of the payload
            self.drop("truncated")
        return out


class IntentError(ValueError):
    """The messages of an intent do not make one (a missing, repeated or inconsistent part)."""


T = TypeVar("T")


# a TWFLEET_INTENT_PATH's columns: the positions (x, y, z), then the bounds (L, l, v)
_PATH_FIELDS = ("x", "y", "z", "h_along", "h_lateral", "h_vertical")


def assemble_intent(header: object, paths: Sequence[object], make: Callable[..., T]) -> T:
    """One aircraft's intent from its decoded TWFLEET_INTENT, TWFLEET_INTENT_PATH and
    TWFLEET_RESOLUTION messages of one step (the others in any order): ``make`` (e.g.
    agents.traffic.Intent) called with icao, step, t_s, ts_s, positions (M, 3), bounds (M, 3),
    two_norm, next_tw ((index, t, x, y, z) or None) and resolutions ((intruder, t, t_in,
    t_out, nx, ny, nz, offset, offset_rate) each). IntentError unless the paths are of the
    header's aircraft and step and cover the horizon 1..M once each, the header's first-step
    bounds are the path's, and the resolutions are as many as the header says, of distinct
    intruders, with unit normals, windows and finite planes."""
    icao, step, m = header.icao_address, header.step, header.horizon
    res_id = M.MAVLINK_MSG_ID_TWFLEET_RESOLUTION
    res = [p for p in paths if p.get_msgId() == res_id]
    paths = [p for p in paths if p.get_msgId() != res_id]
    if len(res) != (header.resolutions or 0):
        raise IntentError(f"{len(res)} resolution messages, the header says {header.resolutions}")
    resolutions = []
    for r in res:
        if r.icao_address != icao or r.step != step:
            raise IntentError("a resolution message of another aircraft or step")
        n = (r.nx, r.ny, r.nz)
        if not abs(math.hypot(*n) - 1.0) < 1e-5 or r.intruder_icao == icao:
            raise IntentError(f"a resolution with normal {n} against {r.intruder_icao}")
        if not r.t_in <= r.t_out:
            raise IntentError(f"a resolution's window {r.t_in} .. {r.t_out} is empty")
        if not (math.isfinite(r.offset) and math.isfinite(r.offset_rate)):
            raise IntentError(f"a resolution's plane {r.offset}, {r.offset_rate} is not finite")
        resolutions.append((r.intruder_icao, r.t, r.t_in, r.t_out, *n, r.offset, r.offset_rate))
    if len({r[0] for r in resolutions}) != len(resolutions):
        raise IntentError("two resolutions against one aircraft")
    if m < 1:
        raise IntentError("an empty horizon")
    if header.bound_kind not in (M.TWFLEET_BOUND_COMPONENTWISE, M.TWFLEET_BOUND_TWO_NORM):
        raise IntentError(f"unknown bound kind {header.bound_kind}")
    cover = [False] * m
    chunks = []
    for p in paths:
        if p.icao_address != icao or p.step != step:
            raise IntentError("a path message of another aircraft or step")
        i0, n = p.first - 1, p.count
        if not (1 <= n <= INTENT_CHUNK and 0 <= i0 and i0 + n <= m) or any(cover[i0 : i0 + n]):
            raise IntentError(f"path entries {p.first}..{p.first + n - 1} do not fit 1..{m} once")
        cover[i0 : i0 + n] = [True] * n
        chunks.append((i0, n, p))
    if not all(cover):
        missing = np.flatnonzero(~np.array(cover))
        raise IntentError(f"path entries missing: {missing[:3] + 1} ...")
    chunks.sort(key=lambda c: c[0])  # they cover 1..M once each: in order, end to end
    cols = np.array(
        [[v for _, n, p in chunks for v in getattr(p, f)[:n]] for f in _PATH_FIELDS], dtype=float
    )
    pos, b = np.ascontiguousarray(cols[0:3].T), np.ascontiguousarray(cols[3:6].T)
    b1 = (header.bound1_along, header.bound1_lateral, header.bound1_vertical)
    first = chunks[0][2]  # the path's step 1
    path1 = (first.h_along[0], first.h_lateral[0], first.h_vertical[0])
    if not all(x == y or (x != x and y != y) for x, y in zip(b1, path1, strict=True)):  # NaN
        raise IntentError("the header's first-step bounds are not the path's")
    tw = None
    if header.tw_index:
        tw = (header.tw_index, header.tw_t, header.tw_x, header.tw_y, header.tw_z)
    return make(
        icao=icao,
        step=step,
        t_s=header.t,
        ts_s=header.ts,
        positions=pos,
        bounds=b,
        two_norm=header.bound_kind == M.TWFLEET_BOUND_TWO_NORM,
        next_tw=tw,
        resolutions=tuple(resolutions),
    )


def traffic_report(msg: object) -> TrafficReport:
    return TrafficReport(
        icao=msg.ICAO_address,
        callsign=msg.callsign.decode(errors="replace")
        if isinstance(msg.callsign, bytes)
        else str(msg.callsign),
        lat_deg=msg.lat / 1e7,
        lon_deg=msg.lon / 1e7,
        alt_m=msg.altitude / 1000.0,
        heading_deg=msg.heading / 100.0,
        hor_velocity_ms=msg.hor_velocity / 100.0,
        ver_velocity_ms=msg.ver_velocity / 100.0,
        tslc_s=msg.tslc,
        flags=msg.flags,
    )


__all__ = [
    "ADSB_FLAGS",
    "DROP_REASONS",
    "DropCounts",
    "FrameCache",
    "INTENT_CHUNK",
    "INTENT_IDS",
    "RESOLUTIONS_MAX",
    "IntentError",
    "IntentLike",
    "M",
    "MavDecoder",
    "MavEncoder",
    "TrafficReport",
    "aircraft_frames",
    "assemble_intent",
    "callsign",
    "icao_address",
    "signing_timestamp",
    "split_frames",
    "system_ids",
    "traffic_report",
]
