"""The MCAP recorder: a bus subscriber that writes every message of a run to one MCAP file.

Each bus key becomes an MCAP channel (topic = the key, message encoding protobuf, the schema
embedded as a FileDescriptorSet). The message's log time is its own simulation time (field
``t_s``), or that of the last ``clock`` message (the world publishes one at the start of each
step) for the Foxglove messages and the end-of-run reports. Chunks are zstd
compressed and closed at least every ``chunk_interval_s`` of simulation time, then flushed to
the OS, so a run killed midway leaves a file readable up to its last complete chunk.

Run metadata goes into MCAP metadata records ("run": scenario, seed, run id, versions, git
revision) and the scenario file into an attachment ("scenario.toml").

The recorder also keeps what it writes in memory (``contents()``, the same structure
logs.reader.read_mcap returns from the file), so that a live run's results decode the very
records the file holds: the channels a summary needs, all but the bulky Foxglove ones, the
wind samples and the traffic pictures (``MEMORY_SKIPS``). With ``path=None`` it writes no
file and only keeps them.
"""

from __future__ import annotations

import struct
import threading
import time
from pathlib import Path
from typing import BinaryIO

from mcap.writer import CompressionType, Writer
from mcap_protobuf.schema import build_file_descriptor_set

from comms.bus import Bus, Subscription
from comms.keys import everything, run_prefix
from logs.contents import RUN_METADATA, SCENARIO_ATTACHMENT, McapContents
from logs.schema import CHANNELS, Clock

PROFILE = "twfleet"
_DOUBLE = struct.Struct("<d")
MEMORY_SKIPS = frozenset({"location", "pose", "wind_samples", "traffic"})


def sim_ns(t_s: float) -> int:
    """Simulation time [s] -> MCAP log time [ns] (the run's t = 0 is log time 0)."""
    return max(0, int(round(t_s * 1e9)))


def message_time_ns(payload: bytes, default_ns: int) -> int:
    """The log time of a twfleet message: its own ``double t_s = 1`` (the first field on the
    wire, tag 0x09), so that messages from other processes arriving late keep their step's
    time; ``default_ns`` (the last clock) for messages without it (Foxglove ones, reports). A
    twfleet message at t = 0 omits the field (proto3) and gets the default: 0 at the start."""
    if len(payload) >= 9 and payload[0] == 0x09:
        (t,) = _DOUBLE.unpack_from(payload, 1)
        if t == t and t >= 0:  # not NaN
            return sim_ns(t)
    return default_ns


class McapRecorder:
    """Records ``twfleet/<run>/**`` from ``bus`` into ``path``. Use as a context manager, or call
    ``close()``: it finishes the file (summary, indexes). ``recorded`` counts messages written;
    ``unknown`` counts messages on channels without a schema, ``ignored`` the MAVLink transport
    frames under ``twfleet/<run>/mav/`` (neither is written)."""

    def __init__(
        self,
        bus: Bus,
        run_id: str,
        path: str | Path | None,
        metadata: dict[str, str],
        *,
        scenario_text: str,
        chunk_interval_s: float = 10.0,
        chunk_size: int = 4 * 1024 * 1024,
        memory_skips: frozenset[str] = MEMORY_SKIPS,
    ) -> None:
        self.path = None if path is None else Path(path)
        self.run_id = run_id
        self._prefix = run_prefix(run_id) + "/"
        self._meta = {"run_id": run_id, **metadata}
        self._text = scenario_text
        self._memory_skips = memory_skips
        self._mem: dict[str, list[bytes]] = {}
        self._mem_ns: dict[str, list[int]] = {}
        self._mem_topics: dict[str, str] = {}
        self._reached_ns = 0
        self._file: BinaryIO | None = None
        self._w: Writer | None = None
        if self.path is not None:
            self._file = open(self.path, "wb")  # noqa: SIM115 (closed in close())
            self._w = Writer(self._file, chunk_size=chunk_size, compression=CompressionType.ZSTD)
            self._w.start(profile=PROFILE, library="twfleet")
            self._w.add_metadata(RUN_METADATA, self._meta)
            self._w.add_attachment(
                log_time=0,
                create_time=0,
                name=SCENARIO_ATTACHMENT,
                media_type="application/toml",
                data=scenario_text.encode(),
            )
        self._schemas: dict[type, int] = {}
        self._channels: dict[str, int] = {}
        self._lock = threading.Lock()
        self._arrived = threading.Condition(self._lock)  # notified at each recorded message
        self._t_ns = 0
        self._chunk_ns = sim_ns(chunk_interval_s)
        self._last_flush_ns = 0
        self._seq = 0
        self.recorded = 0
        self.unknown = 0
        self.ignored = 0
        self.malformed = 0
        self.failed = 0  # messages whose recording raised
        self.busy_s = 0.0  # wall time spent recording (in the bus callbacks), for reports
        self._mav = f"{self._prefix}mav/"
        self._ctl = f"{self._prefix}ctl/"
        self.closed = False
        self._sub: Subscription = bus.subscribe(everything(run_id), self._on_message)

    def _channel(self, key: str) -> int | None:
        """The MCAP channel of ``key`` (0 without a file), None for a key without a schema."""
        cid = self._channels.get(key)
        if cid is not None:
            return cid
        cls = CHANNELS.get(key.rsplit("/", 1)[-1])
        if cls is None:
            return None
        self._mem_topics[key] = cls.DESCRIPTOR.full_name
        if self._w is None:
            self._channels[key] = 0
            return 0
        sid = self._schemas.get(cls)
        if sid is None:
            fds = build_file_descriptor_set(cls)
            sid = self._w.register_schema(
                cls.DESCRIPTOR.full_name, "protobuf", fds.SerializeToString()
            )
            self._schemas[cls] = sid
        cid = self._w.register_channel(key, "protobuf", sid)
        self._channels[key] = cid
        return cid

    def _on_message(self, key: str, payload: bytes) -> None:
        t0 = time.perf_counter()
        try:
            self._record(key, payload)
        except Exception:
            self.failed += 1  # the bus counts it too; the recording's check names it
            raise
        finally:
            self.busy_s += time.perf_counter() - t0

    def _record(self, key: str, payload: bytes) -> None:
        if key.startswith(self._mav) or key.startswith(self._ctl):
            with self._lock:
                self.ignored += 1  # MAVLink transport frames: not telemetry, not recorded
            return
        with self._lock:
            if self.closed:
                return
            if key == f"{self._prefix}clock":
                try:
                    t = sim_ns(Clock.FromString(payload).t_s)
                except Exception:  # a forged or damaged clock: recorded, but keeps no time
                    self.malformed += 1
                    t = self._t_ns
                if t - self._last_flush_ns >= self._chunk_ns and self._w is not None:
                    self._w.flush()  # close the chunk: readable after a crash
                    self._last_flush_ns = t
                self._t_ns = t
            cid = self._channel(key)
            if cid is None:
                self.unknown += 1
                return
            t = message_time_ns(payload, self._t_ns)
            if self._w is not None:
                self._w.add_message(cid, t, payload, t, self._seq)
            if key.rsplit("/", 1)[-1] not in self._memory_skips:
                self._mem.setdefault(key, []).append(payload)
                self._mem_ns.setdefault(key, []).append(t)
            self._reached_ns = max(self._reached_ns, t)
            self._seq += 1
            self.recorded += 1
            self._arrived.notify_all()

    def wait_recorded(self, n: int, timeout_s: float) -> bool:
        """Wait until ``n`` messages are recorded (those published elsewhere, or delivered on
        a transport's threads, may still be on their way); False at the timeout."""
        with self._arrived:
            return self._arrived.wait_for(lambda: self.recorded >= n, timeout_s)

    def close(self) -> None:
        with self._lock:
            if self.closed:
                return
            self.closed = True
            self._sub.undeclare()
            if self._w is not None:
                t0 = time.perf_counter()
                self._w.finish()
                self._file.close()
                self.busy_s += time.perf_counter() - t0

    def contents(self) -> McapContents:
        """What was recorded, as logs.reader.read_mcap returns it from the file (minus the
        channels of ``memory_skips``)."""
        with self._lock:
            msgs = {k: list(v) for k, v in self._mem.items()}
            return McapContents(
                path=self.path if self.path is not None else Path(f"<{self.run_id} in memory>"),
                metadata={RUN_METADATA: dict(self._meta)},
                attachments={SCENARIO_ATTACHMENT: self._text.encode()},
                topics=dict(self._mem_topics),
                messages=msgs,
                log_ns={k: list(v) for k, v in self._mem_ns.items()},
                count=sum(len(v) for v in msgs.values()),
                complete=True,
                reached_ns=self._reached_ns,
            )

    def __enter__(self) -> McapRecorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


__all__ = ["McapRecorder", "PROFILE", "RUN_METADATA", "SCENARIO_ATTACHMENT", "sim_ns"]
