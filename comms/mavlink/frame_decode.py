"""One whole MAVLink 2 frame decoded as pymavlink's ``MAVLink.decode`` decodes it, in about
half its time: the same message object (fields, ``_header``, ``_signed``, ``_link_id``,
``_msgbuf``, ``_payload``, ``_crc``) and the same signing state afterwards (the stream's
timestamp, the link's newest timestamp). Only the frames pymavlink accepts without a word
are decoded here: anything else (MAVLink 1, unknown flags or message, a wrong length, CRC or
signature, a replay, an unsigned frame where signing is on) gives None, and the caller hands
the frame to pymavlink's parser, which classifies and counts it. A fleet decodes every
aircraft's ADSB_VEHICLE and intent frames every step: this is its hot loop."""

from __future__ import annotations

import hashlib
from collections.abc import Callable
from dataclasses import dataclass

from comms.mavlink.dialect import mavlink as M

_V2 = 0xFD
_SIG_LEN = M.MAVLINK_SIGNATURE_BLOCK_LEN  # link id (1), timestamp (6), signature (6)
_NEW_STREAM_S = 6_000_000  # a new stream at most a minute behind (10 us units), as pymavlink


def _crc16(data: bytes) -> int:
    """X.25 (CRC-16/MCRF4XX) as pymavlink computes it (its C routine when it has one)."""
    fast = getattr(M, "mcrf4xx", None)
    return fast(data, 0xFFFF) if fast is not None else M.x25crc(data).crc


@dataclass(frozen=True)
class _Layout:
    """How a message type's payload becomes its constructor's arguments (MAVLink.decode's
    reordering, arrays as lists, char arrays stripped of NULs), worked out once per type."""

    cls: type
    size: int
    crc_extra: bytes
    # the unpacked wire values -> the arguments, one expression per type (_arguments_of:
    # ~2.5 x faster than walking the arguments' spans for every frame)
    build: Callable[[tuple], list]

    @classmethod
    def of(cls, msgtype: type) -> _Layout:
        lens, orders = msgtype.lengths, msgtype.orders
        wire = msgtype.unpacker.unpack(bytes(msgtype.unpacker.size))  # the wire's types
        spans, text = [], []  # (wire index, length; 0: a scalar) of each argument; char arrays
        for i, o in enumerate(orders):
            tip, n = sum(lens[:o]), lens[o]
            if isinstance(wire[tip], bytes):
                text.append(i)
            # decode's rule: a length-1 field or a char array is one value, others a list
            spans.append((tip, 0 if n == 1 or isinstance(wire[tip], bytes) else n))
        return cls(msgtype, msgtype.unpacker.size, bytes((msgtype.crc_extra,)),
                   _arguments_of(spans, text))  # fmt: skip

    def arguments(self, payload: bytes) -> list:
        return self.build(self.cls.unpacker.unpack(payload))


def _arguments_of(spans: list[tuple[int, int]], text: list[int]) -> Callable[[tuple], list]:
    """``lambda v: [v[i], list(v[j:j + n]), v[k].rstrip(NUL), ...]`` for a layout: scalars as
    they are, arrays as lists, char arrays stripped of NULs (what the loop over ``spans`` did).
    Made from the dialect's integer offsets only."""
    parts = [
        f"v[{tip}].rstrip(b'\\x00')" if i in text else f"v[{tip}]" if not n
        else f"list(v[{tip}:{tip + n}])"
        for i, (tip, n) in enumerate(spans)
    ]  # fmt: skip
    return eval(f"lambda v: [{', '.join(parts)}]")  # noqa: S307 (integers of the dialect)


_LAYOUTS: dict[int, _Layout | None] = {}


def _layout(msgid: int) -> _Layout | None:
    try:
        return _LAYOUTS[msgid]
    except KeyError:
        t = M.mavlink_map.get(msgid)
        _LAYOUTS[msgid] = lay = None if t is None else _Layout.of(t)
        return lay


def decode_frame(frame: bytes, signing: object) -> object | None:
    """The message of one whole frame (``frame`` holds exactly it), checked against
    ``signing`` (a pymavlink MAVLink's ``signing``; its secret key None: no check) and
    updating it as pymavlink's check does; None where pymavlink is to judge the frame."""
    if len(frame) < 12 or frame[0] != _V2:
        return None
    n, flags = frame[1], frame[2]
    if flags & ~M.MAVLINK_IFLAG_SIGNED:
        return None
    lay = _layout(frame[7] | frame[8] << 8 | frame[9] << 16)
    if lay is None:
        return None
    end = 10 + n
    signed = bool(flags & M.MAVLINK_IFLAG_SIGNED)
    if len(frame) != end + 2 + (_SIG_LEN if signed else 0):
        return None
    crc = frame[end] | frame[end + 1] << 8
    if _crc16(frame[1:end] + lay.crc_extra) != crc:
        return None
    key = signing.secret_key
    if key is not None:
        if not signed:
            return None
        ts = int.from_bytes(frame[-12:-6], "little")
        stream = (frame[-13], frame[5], frame[6])
        streams = signing.stream_timestamps
        last = streams.get(stream)
        if (ts <= last) if last is not None else (ts + _NEW_STREAM_S < signing.timestamp):
            return None
        if hashlib.sha256(key + frame[:-6]).digest()[:6] != frame[-6:]:
            return None
        streams[stream] = ts
        if ts > signing.timestamp:
            signing.timestamp = ts
    payload = frame[10:end]
    if len(payload) != lay.size:  # MAVLink 2 drops trailing zeros: put them back
        payload = (payload + bytes(lay.size))[: lay.size]
    msg = lay.cls(*lay.arguments(payload))
    sig_ok = key is not None
    msg._signed = sig_ok
    if sig_ok:
        msg._link_id = frame[-13]
    buf = bytearray(frame)
    msg._msgbuf = buf
    msg._payload = buf[6 : -(2 + (_SIG_LEN if signed else 0))]
    msg._crc = crc
    msg._header = M.MAVLink_header(
        frame[7] | frame[8] << 8 | frame[9] << 16, flags, frame[3], n, frame[4], frame[5],
        frame[6],
    )  # fmt: skip
    return msg


__all__ = ["decode_frame"]
