"""Why a MAVLink frame was dropped (the decoder's counters, the AgentReport's fields)."""

DROP_REASONS = (
    "garbage",  # not a frame: bad prefix, bad header, bad length
    "truncated",  # a frame cut short at the end of its payload
    "bad_crc",
    "unsigned",  # signing is on and the frame is not signed
    "bad_signature",  # wrong key, or a replayed (not newer) timestamp
    "unknown",  # a message id outside the dialect
    "wrong_source",  # signed with the run key, but from another system id than its key names
)

__all__ = ["DROP_REASONS"]
