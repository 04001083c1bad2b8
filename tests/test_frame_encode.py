"""comms.mavlink.frame_encode against pymavlink's own msg.pack: the same bytes for every
message type the fleet sends, random field values (zeros at the end included: MAVLink 2
drops trailing zero bytes), unsigned and signed (and the same signing timestamp after)."""

from __future__ import annotations

import random

import pytest

from comms.mavlink.dialect import mavlink as M
from comms.mavlink.frame_encode import encode_frame

TYPES = ("heartbeat", "adsb_vehicle", "global_position_int", "attitude", "vfr_hud",
         "twfleet_state", "twfleet_command", "twfleet_mpc_status", "twfleet_tw",
         "twfleet_intent", "twfleet_intent_path", "twfleet_resolution")  # fmt: skip


def _arguments(msgtype: type, rng: random.Random) -> list:
    """Constructor arguments of ``msgtype`` (fieldnames order) for random field values; a
    third of the numbers are zeros."""
    arrays = dict(zip(msgtype.ordered_fieldnames, msgtype.array_lengths, strict=True))

    def number(kind: str) -> float | int:
        if rng.random() < 1 / 3:
            return 0.0 if kind in ("float", "double") else 0
        if kind in ("float", "double"):
            return rng.uniform(-1e4, 1e4)
        bits = int("".join(c for c in kind if c.isdigit()))
        if kind.startswith("u"):
            return rng.randrange(2**bits)
        return rng.randrange(-(2 ** (bits - 1)), 2 ** (bits - 1))

    out: list = []
    for name, kind in zip(msgtype.fieldnames, msgtype.fieldtypes, strict=True):
        n = arrays[name]
        if kind == "char":
            out.append(bytes(rng.randrange(65, 91) for _ in range(rng.randrange(n + 1))))
        elif n:
            out.append([number(kind) for _ in range(n)])
        else:
            out.append(number(kind))
    return out


@pytest.mark.parametrize("signed", [False, True])
def test_frames_are_pymavlinks_byte_for_byte(signed: bool) -> None:
    rng = random.Random(11)
    ours, theirs = (M.MAVLink(None, srcSystem=42, srcComponent=1) for _ in range(2))
    ours.seq = theirs.seq = 17
    if signed:
        for mav in (ours, theirs):
            mav.signing.secret_key = bytes(range(32))
            mav.signing.sign_outgoing = True
            mav.signing.link_id = 3
            mav.signing.timestamp = 123_456_789
    for name in TYPES:
        msgtype = getattr(M, f"MAVLink_{name}_message")
        for _ in range(60):
            args = _arguments(msgtype, rng)
            want = bytes(msgtype(*args).pack(theirs))
            got = encode_frame(ours, msgtype, *args)
            assert got == want, (name, args)
    assert ours.signing.timestamp == theirs.signing.timestamp
    assert ours.signing.timestamp == (123_456_789 + 60 * len(TYPES) if signed else 0)
    assert ours.seq == 17  # pack reads the sequence; only MAVLink.send moves it


def test_defaults_are_those_of_pymavlinks_encode() -> None:
    """HEARTBEAT's mavlink_version and TWFLEET_INTENT's resolutions (an extension) default as
    MAVLink.heartbeat_encode and twfleet_intent_encode default them; too few or too many
    arguments are refused."""
    ours, theirs = (M.MAVLink(None, srcSystem=3, srcComponent=1) for _ in range(2))
    want = bytes(theirs.heartbeat_encode(1, 8, 128, 0, 4).pack(theirs))
    assert encode_frame(ours, M.MAVLink_heartbeat_message, 1, 8, 128, 0, 4) == want
    args = (7, 3, 6.0, 2.0, 20, 0, 1.0, 2.0, 3.0, 0, 0.0, 0.0, 0.0, 0.0)
    want = bytes(theirs.twfleet_intent_encode(*args).pack(theirs))
    assert encode_frame(ours, M.MAVLink_twfleet_intent_message, *args) == want
    with pytest.raises(TypeError, match="has 6 fields, got 3"):
        encode_frame(ours, M.MAVLink_heartbeat_message, 1, 8, 128)
    with pytest.raises(TypeError, match="got 7"):
        encode_frame(ours, M.MAVLink_heartbeat_message, 1, 8, 128, 0, 4, 3, 9)


def test_all_zero_payloads_and_nuls_in_char_fields() -> None:
    """A payload of zeros keeps one byte (MAVLink 2 trims to 1, not 0); a callsign with NULs
    inside and at its end goes as pymavlink packs it."""
    ours, theirs = (M.MAVLink(None, srcSystem=9, srcComponent=1) for _ in range(2))
    for name in TYPES:
        t = getattr(M, f"MAVLink_{name}_message")
        zeros = _arguments(t, random.Random(0))
        zeros = [[0] * len(v) if isinstance(v, list) else (b"" if isinstance(v, bytes) else 0)
                 for v in zeros]  # fmt: skip
        want = bytes(t(*zeros).pack(theirs))
        assert encode_frame(ours, t, *zeros) == want and want[1] == 1, name
    args = [0x4B1D, 1, 2, 0, 3, 4, 5, 6, b"AB\x00C\x00\x00", 7, 1, 3, 0]
    t = M.MAVLink_adsb_vehicle_message
    assert encode_frame(ours, t, *args) == bytes(t(*args).pack(theirs))
