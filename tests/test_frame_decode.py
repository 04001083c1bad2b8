"""comms.mavlink.frame_decode against pymavlink's own MAVLink.decode: the same message objects
and signing state for every kind of frame the fleet sends, and None (pymavlink judges) for
every frame pymavlink would refuse or classify."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from agents.traffic import Intent, NextTW, horizon_bounds
from comms.mavlink.codec import (
    MavDecoder,
    MavEncoder,
    aircraft_frames,
    icao_address,
    split_frames,
    system_ids,
)
from comms.mavlink.dialect import mavlink as M
from comms.mavlink.frame_decode import decode_frame

KEY = bytes(range(32))
ORIGIN = (45.46, 9.19, 0.0)


def _frames(key: bytes | None) -> list[bytes]:
    """One frame of every kind a run sends: the world's (state, ADS-B and the standard
    messages), an agent's (plan, intent with arrays and resolutions, status, command)."""
    enc = MavEncoder(*system_ids(7), key=key, link_id=1)
    enc.sync()
    state = np.array([12e3, -40e3, 8000.0, 230.0, 0.4, 0.01, 7.1e4])
    out = split_frames(enc.state(12, 24.0, state))
    out += aircraft_frames(enc, "AC7", 24.0, state, np.array([5.0, -3.0, 0.2]), 0.6, 0.1,
                           0.05, ORIGIN)  # fmt: skip
    out += split_frames(enc.tw(2, 5, 300.0, np.array([1e3, 2e3, 8e3]), 500.0, 100.0))
    rng = np.random.default_rng(3)
    b, two = horizon_bounds(rng.uniform(0, 300, (20, 3)), 20)
    it = Intent(icao=icao_address("AC7"), step=12, t_s=24.0, ts_s=2.0,
                positions=rng.normal(0, 1e4, (20, 3)), bounds=b, two_norm=two,
                next_tw=NextTW(3, 400.0, 1e3, 2e3, 8e3),
                resolutions=((icao_address("AC2"), 20.0, 30.0, 90.0, 0.6, -0.8, 0.0, 12.5,
                              -0.25),))  # fmt: skip
    out += split_frames(enc.intent(it))
    out += split_frames(enc.intent(dataclasses.replace(it, next_tw=None, resolutions=())))
    out += split_frames(enc.mpc_status(12, 3.5, 40.0, 20, 2, 17, 0))
    out += split_frames(enc.command(12, np.array([0.5, 0.1, 0.05, 0.0]), np.zeros(3), 0))
    out += split_frames(enc.heartbeat())
    assert all(f is not None for f in out)
    return out


def _pymavlink(key: bytes | None) -> M.MAVLink:
    mav = M.MAVLink(None)
    if key is not None:
        mav.signing.secret_key = key
        mav.signing.timestamp = 0
    return mav


@pytest.mark.parametrize("key", [KEY, None], ids=["signed", "unsigned"])
def test_decoded_as_pymavlink_decodes(key: bytes | None) -> None:
    frames = _frames(key)
    kinds = {f[7] | f[8] << 8 | f[9] << 16 for f in frames}
    assert {M.MAVLINK_MSG_ID_ADSB_VEHICLE, M.MAVLINK_MSG_ID_TWFLEET_INTENT_PATH,
            M.MAVLINK_MSG_ID_TWFLEET_RESOLUTION} <= kinds  # fmt: skip
    ref, mine = _pymavlink(key), _pymavlink(key)
    for f in frames:
        want = ref.decode(bytearray(f))
        got = decode_frame(f, mine.signing)
        assert got is not None and type(got) is type(want)
        assert got.to_dict() == want.to_dict()
        a, b = vars(got), vars(want)
        assert set(a) == set(b)
        for name in set(a) - {"_header"}:
            assert a[name] == b[name], name
        assert vars(got._header) == vars(want._header)
    assert mine.signing.timestamp == ref.signing.timestamp
    assert mine.signing.stream_timestamps == ref.signing.stream_timestamps
    if key is not None:
        assert ref.signing.timestamp > 0 and ref.signing.stream_timestamps


def _flip(f: bytes, i: int) -> bytes:
    return f[:i] + bytes((f[i] ^ 0x01,)) + f[i + 1 :]


def test_what_pymavlink_must_judge_is_left_to_it() -> None:
    """Each refused frame gives None and leaves the signing state as it was; the decoder
    that falls back to pymavlink counts each as pymavlink classifies it."""
    f = _frames(KEY)[1]  # an ADSB_VEHICLE
    n = f[1]
    unsigned = _frames(None)[1]
    cases = {
        "bad_crc": _flip(f, 12),  # a payload byte
        "bad_signature": _flip(f, len(f) - 1),
        "unsigned": unsigned,
        "unknown": f[:7] + b"\x01\x00\x0f" + f[10:],  # message id 0x0f0001: none
    }
    for reason, frame in cases.items():
        mav = _pymavlink(KEY)
        assert decode_frame(frame, mav.signing) is None, reason
        assert mav.signing.stream_timestamps == {} and mav.signing.timestamp == 0
        dec = MavDecoder(KEY)
        assert dec.decode(frame) == []
        assert dec.counts.dropped[reason] == 1, (reason, dec.counts.as_dict())
    # other flags, a wrong length, MAVLink 1: never decoded here
    mav = _pymavlink(KEY)
    assert decode_frame(f[:2] + b"\x03" + f[3:], mav.signing) is None
    assert decode_frame(f[:-1], mav.signing) is None
    assert decode_frame(f[:1] + bytes((n - 1,)) + f[2:], mav.signing) is None
    assert decode_frame(b"\xfe" + f[1:], mav.signing) is None
    # a replay: accepted once, then refused with the state unchanged
    assert decode_frame(f, mav.signing) is not None
    before = (mav.signing.timestamp, dict(mav.signing.stream_timestamps))
    assert decode_frame(f, mav.signing) is None
    assert (mav.signing.timestamp, mav.signing.stream_timestamps) == before
    dec = MavDecoder(KEY)
    assert len(dec.decode(f)) == 1 and dec.decode(f) == []
    assert dec.counts.dropped["bad_signature"] == 1 and dec.counts.frames == 1


def test_a_stream_far_behind_the_newest_is_refused() -> None:
    """A new stream more than a minute behind the newest timestamp seen: pymavlink's rule."""
    old, new = MavEncoder(*system_ids(3), key=KEY), MavEncoder(*system_ids(4), key=KEY)
    old.mav.signing.timestamp = 1_000_000  # the signing clocks, set (sync only moves up)
    new.mav.signing.timestamp = 1_000_000 + 6_000_001
    late = split_frames(old.heartbeat())[0]
    mav = _pymavlink(KEY)
    assert decode_frame(split_frames(new.heartbeat())[0], mav.signing) is not None
    assert decode_frame(late, mav.signing) is None
    ref = _pymavlink(KEY)
    ref.decode(bytearray(split_frames(new.heartbeat())[0]))
    with pytest.raises(M.MAVError):
        ref.decode(bytearray(late))
