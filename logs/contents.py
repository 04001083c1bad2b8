"""A run's records in memory: what logs.reader.read_mcap reads from a file, and what the
recorder (logs.recorder) keeps of a live run, in one structure that logs.reader.run_log
decodes."""

from __future__ import annotations

from dataclasses import KW_ONLY, dataclass
from pathlib import Path

SCENARIO_ATTACHMENT = "scenario.toml"
RUN_METADATA = "run"


@dataclass
class McapContents:
    """Every record of a run by topic, in order, with its metadata and attachments. ``topics``
    lists every channel of the file, ``messages`` those of ``channels`` (all when None);
    ``count`` and ``reached_ns`` count every message read, kept or not."""

    path: Path
    metadata: dict[str, dict[str, str]]
    attachments: dict[str, bytes]
    topics: dict[str, str]  # topic -> schema name
    _: KW_ONLY
    messages: dict[str, list[bytes]]  # topic -> payloads in file order
    log_ns: dict[str, list[int]]  # topic -> log times
    count: int
    complete: bool  # the footer was reached
    reached_ns: int  # largest log time read
    problem: str = ""  # why reading stopped early
    channels: frozenset[str] | None = None  # the channels read (None: all of them)

    @property
    def reached_s(self) -> float:
        return self.reached_ns / 1e9

    def warning(self) -> str | None:
        if self.complete:
            return None
        return (
            f"warning: {self.path}: the log is incomplete ({self.problem}); "
            f"its data reaches t = {self.reached_s:g} s ({self.count} messages)"
        )


__all__ = ["McapContents", "RUN_METADATA", "SCENARIO_ATTACHMENT"]
