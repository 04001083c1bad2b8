"""One MAVLink 2 frame packed as pymavlink's ``msg.pack(mav)`` packs it, byte for byte, in
about half its time: from the message's constructor arguments, with no message object.
The payload goes through the message type's own struct (so floats round to float32 as there),
loses its trailing zeros, and gets pymavlink's header, CRC (with the type's CRC extra) and,
when ``mav`` signs, its signature; the signing timestamp moves on by one as pymavlink moves it.
The sequence number is ``mav.seq``, which pymavlink's pack reads and only ``send`` moves.
A fleet packs five frames per aircraft and its intent's every step: this is the world's and
the agents' hot loop (tests/test_frame_encode.py pins it against pymavlink's pack)."""

from __future__ import annotations

import hashlib
import inspect
import struct
from dataclasses import dataclass

from comms.mavlink.dialect import mavlink as M
from comms.mavlink.frame_decode import _crc16

_HEADER = struct.Struct("<BBBBBBBHB")
_SIGN = struct.Struct("<BQ")


@dataclass(frozen=True)
class _Packing:
    """How a message type's constructor arguments become its wire payload (MAVLink_*.pack's
    reordering and array expansion), worked out once per type."""

    packer: struct.Struct
    crc_extra: bytes
    msgid: int
    wire: tuple[tuple[int, int], ...]  # (constructor argument, array length; 0: a scalar)
    fields: int  # constructor arguments
    defaults: tuple  # the last arguments' defaults, as MAVLink.<name>_encode has them

    @classmethod
    def of(cls, msgtype: type) -> _Packing:
        orders, lengths = msgtype.orders, msgtype.lengths
        # constructor argument i sits at wire field orders[i]; lengths are the wire's struct
        # counts (a char array is one bytes value there)
        arg_at = {o: i for i, o in enumerate(orders)}
        wire = [(arg_at[o], n if n > 1 else 0) for o, n in enumerate(lengths)]
        encode = getattr(M.MAVLink, f"{msgtype.msgname.lower()}_encode", msgtype.__init__)
        defaults = tuple(p.default for p in inspect.signature(encode).parameters.values()
                         if p.default is not inspect.Parameter.empty)  # fmt: skip
        return cls(msgtype.unpacker, bytes((msgtype.crc_extra,)), msgtype.id, tuple(wire),
                   len(orders), defaults)  # fmt: skip

    def payload(self, args: tuple) -> bytes:
        short = self.fields - len(args)
        if 0 < short <= len(self.defaults):
            args = args + self.defaults[len(self.defaults) - short :]
        elif short:
            raise TypeError(f"message id {self.msgid} has {self.fields} fields, got {len(args)}")
        flat: list = []
        for i, n in self.wire:
            if n:
                flat.extend(args[i][:n])
            else:
                flat.append(args[i])
        return self.packer.pack(*flat)


_PACKINGS: dict[type, _Packing] = {}


def encode_frame(mav: object, msgtype: type, *args: object) -> bytes:
    """The frame ``msgtype(*args).pack(mav)`` gives (``mav`` a pymavlink MAVLink; its signing
    timestamp moves on by one when it signs)."""
    lay = _PACKINGS.get(msgtype)
    if lay is None:
        lay = _PACKINGS[msgtype] = _Packing.of(msgtype)
    payload = lay.payload(args)
    n = len(payload)
    while n > 1 and payload[n - 1] == 0:  # MAVLink 2 drops trailing zeros
        n -= 1
    sig = mav.signing
    signed = bool(sig.sign_outgoing)
    head = _HEADER.pack(
        0xFD, n, M.MAVLINK_IFLAG_SIGNED if signed else 0, 0, mav.seq, mav.srcSystem,
        mav.srcComponent, lay.msgid & 0xFFFF, lay.msgid >> 16,
    )  # fmt: skip
    body = head + payload[:n]
    frame = body + struct.pack("<H", _crc16(body[1:] + lay.crc_extra))
    if not signed:
        return frame
    frame += _SIGN.pack(sig.link_id, sig.timestamp)[:7]
    sig.timestamp += 1
    return frame + hashlib.sha256(sig.secret_key + frame).digest()[:6]
