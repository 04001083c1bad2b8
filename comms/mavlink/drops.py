"""Why a MAVLink frame was dropped (the decoder's counters, the AgentReport's fields)."""

DROP_REASONS = (
    "garbage",  # not a frame: bad prefix, bad header, bad length
    "truncated",  # a frame cut short at the end of its payload
    "bad_crc",
    "unsigned",  # signing is on and the frame is not signed
    "bad_signature",  # wrong key, or a replayed (not newer) timestamp
    "unknown",  # a message id outside the dialect
    # signed with the run key, but from another system id than its key names (an intent:
    # than the aircraft it claims)
    "wrong_source",
    "bad_intent",  # a part of an intent that does not make one: a part missing or repeated
)

__all__ = ["DROP_REASONS"]
