"""One run's recording, as a context manager: the bus (given, or an in-process one), the MCAP
recorder (a file, or memory only), the protobuf publisher, and on a clean exit the check that
every message published reached the record.

    with Recording("run-1", ids, origin, metadata, scenario_text, path="out/run.mcap") as rec:
        ...  # fly: the world and the agents publish through rec.publisher on rec.bus
    log = rec.log()  # the records, decoded as logs.reader decodes the file

Messages published in other processes (agent processes over Zenoh) are counted by their
publishers, who say so in their AgentReport: ``expect(n)`` adds them. When such an agent is
lost its count is unknown; ``allow_short()`` then checks only that nothing counted is missing.
A clean exit first waits (``drain``) for the messages still on their way: a bus such as Zenoh
delivers on its own threads.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from comms.bus import Bus, InProcessBus
from logs.publisher import Publisher
from logs.reader import RunLog, run_log
from logs.recorder import MEMORY_SKIPS, McapRecorder


class RecordingError(RuntimeError):
    """Published messages missing from the record (names the file and the counts)."""


class Recording:
    def __init__(
        self,
        run_id: str,
        aircraft_ids: list[str],
        origin: tuple[float, float, float],
        metadata: dict[str, str],
        *,
        scenario_text: str,
        bus: Bus | None = None,
        path: str | Path | None = None,
        chunk_s: float = 5.0,
        wind_samples: int = 4,
        on_event: Callable[[float, str, str, str], None] | None = None,
        memory_skips: frozenset[str] = MEMORY_SKIPS,
    ) -> None:
        self.run_id = run_id
        self.bus: Bus = bus if bus is not None else InProcessBus()
        self._own_bus = bus is None
        self.recorder = McapRecorder(
            self.bus, run_id, path, {"aircraft": ",".join(aircraft_ids), **metadata},
            scenario_text=scenario_text, chunk_interval_s=chunk_s, memory_skips=memory_skips,
        )  # fmt: skip
        self.publisher = Publisher(
            self.bus, run_id, aircraft_ids, origin, wind_samples=wind_samples, on_event=on_event
        )
        self.extra = 0  # messages published elsewhere, by their publishers' reports
        self.short_ok = False
        self.closed = False

    @property
    def path(self) -> Path | None:
        return self.recorder.path

    def expect(self, n: int) -> None:
        """Messages that other processes published to this run's record."""
        self.extra += int(n)

    def allow_short(self) -> None:
        """A remote publisher was lost: its own count cannot be known."""
        self.short_ok = True

    @property
    def expected(self) -> int:
        return self.publisher.published + self.extra

    def drain(self, timeout_s: float = 10.0) -> bool:
        """Wait (up to ``timeout_s``) until the record holds every message published: a bus
        such as Zenoh delivers on its own threads, so the last ones (the reports) may still be
        on their way when the run ends. False at the timeout (``check`` then names the counts)."""
        return self.recorder.wait_recorded(self.expected, timeout_s)

    def close(self) -> None:
        """Finish the file (its summary and indexes) and close an owned bus."""
        if self.closed:
            return
        self.closed = True
        self.recorder.close()
        if self._own_bus:
            self.bus.close()

    def check(self) -> None:
        """RecordingError unless the record holds every message published (and none without a
        schema, and none whose recording failed)."""
        rec, want = self.recorder, self.expected
        short = rec.recorded < want if self.short_ok else rec.recorded != want
        if short or rec.unknown or rec.failed:
            where = rec.path if rec.path is not None else f"run {self.run_id}"
            raise RecordingError(
                f"{where}: {want} messages published, {rec.recorded} recorded "
                f"({rec.unknown} without schema, {rec.failed} failed to record)"
            )

    def log(self) -> RunLog:
        """The recorded run (what a summary needs), decoded as logs.reader decodes its file."""
        return run_log(self.recorder.contents())

    def __enter__(self) -> Recording:
        return self

    def __exit__(self, exc_type: object, *exc: object) -> None:
        if exc_type is None and not self.closed:
            self.drain()
        self.close()
        if exc_type is None:
            self.check()


__all__ = ["Recording", "RecordingError"]
