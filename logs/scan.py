"""Reading an MCAP file's records sequentially, fast: the top-level records and the records
inside each chunk are walked with ``struct.unpack_from`` on one buffer (the ``mcap`` package's
StreamReader builds a Python object per record through a stream, 5-10x slower), and only the
payloads of the channels asked for are kept.

It checks what StreamReader(validate_crcs=True) checks: the magic, each chunk's uncompressed
CRC and the data section's CRC (when the writer set them, i.e. non-zero), zstd / lz4 / no
compression. A record that ends past the end of the file (a file cut short) raises
``CutShort``; anything else that cannot be parsed raises ``ValueError`` (or the decompressor's
error), as damage.
"""

from __future__ import annotations

import struct
import zlib
from collections import deque
from collections.abc import Callable, Iterator
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from functools import partial
from operator import itemgetter
from pathlib import Path

import numpy as np

MAGIC = b"\x89MCAP0\r\n"
_U16 = struct.Struct("<H").unpack_from
_U32 = struct.Struct("<I").unpack_from
_U64 = struct.Struct("<Q").unpack_from
_REC = struct.Struct("<BQ").unpack_from  # opcode, length
_MSG = struct.Struct("<HIQ").unpack_from  # channel id, sequence, log time
_CHUNK = struct.Struct("<QQQI").unpack_from  # start, end, uncompressed size and CRC

HEADER, FOOTER, SCHEMA, CHANNEL, MESSAGE, CHUNK = 0x01, 0x02, 0x03, 0x04, 0x05, 0x06
CHUNK_INDEX, ATTACHMENT, METADATA, DATA_END = 0x08, 0x09, 0x0C, 0x0F


class CutShort(Exception):
    """The file ends inside a record; ``args[0]``: the Scan up to the last complete one."""


class Damaged(ValueError):
    """Bytes that cannot be read (``args[0]``: the Scan so far, ``args[1]``: the error)."""


@dataclass
class Scan:
    """What ``scan`` read. ``messages``/``log_ns`` hold the kept channels' payloads and log
    times by topic, in file order; ``count`` and ``reached_ns`` cover every message."""

    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    attachments: dict[str, bytes] = field(default_factory=dict)
    topics: dict[str, str] = field(default_factory=dict)  # topic -> schema name
    messages: dict[str, list[bytes]] = field(default_factory=dict)
    log_ns: dict[str, list[int]] = field(default_factory=dict)
    count: int = 0
    reached_ns: int = 0
    complete: bool = False
    problem: str = ""


def _string(buf: bytes | memoryview, at: int) -> tuple[str, int]:
    (n,) = _U32(buf, at)
    end = at + 4 + n
    if end > len(buf):
        raise ValueError("string past the end of its record")
    return bytes(buf[at + 4 : end]).decode(), end


def _map(buf: bytes | memoryview, at: int) -> tuple[dict[str, str], int]:
    (n,) = _U32(buf, at)
    end = at + 4 + n
    out: dict[str, str] = {}
    at += 4
    while at < end:
        k, at = _string(buf, at)
        v, at = _string(buf, at)
        out[k] = v
    if at != end:
        raise ValueError("map past the end of its record")
    return out, end


def _decompress(kind: str, data: bytes, size: int) -> bytes:
    if kind == "zstd":
        import zstandard

        return zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
    if kind == "lz4":
        import lz4.frame

        return lz4.frame.decompress(data)
    if kind == "":
        return data
    raise ValueError(f"unsupported chunk compression {kind!r}")


class _Reader:
    def __init__(self, keep: Callable[[str], bool] | None) -> None:
        self.out = Scan()
        self.keep = keep
        self.schemas: dict[int, str] = {}
        self.channels: dict[int, str] = {}
        self.known = np.zeros(1 << 16, dtype=bool)  # channel ids seen
        self.kept = np.zeros(1 << 16, dtype=bool)  # ... whose payloads are kept
        self.payloads: list[bytes] = []  # kept payloads in file order
        self.cids: list[np.ndarray] = []  # their channel ids, per chunk
        self.times: list[np.ndarray] = []  # their log times, per chunk

    def schema(self, buf: bytes | memoryview, at: int) -> None:
        (sid,) = _U16(buf, at)
        name, _ = _string(buf, at + 2)
        self.schemas[sid] = name

    def channel(self, buf: bytes | memoryview, at: int) -> None:
        cid, sid = struct.unpack_from("<HH", buf, at)
        topic, _ = _string(buf, at + 4)
        self.channels[cid] = topic
        self.known[cid] = True
        self.out.topics[topic] = self.schemas.get(sid, "")
        self.kept[cid] = self.keep is None or self.keep(topic)

    def records(self, buf: bytes, start: int, end: int) -> None:
        """The records of a chunk's decompressed data (Schema, Channel, Message): the walk
        from record to record is the only loop per record; the messages' fields are then
        gathered with numpy."""
        offs: list[int] = []
        app = offs.append
        at = start
        try:
            while at < end:
                app(at)
                at += 9 + _U64(buf, at + 1)[0]
        except struct.error as exc:
            raise ValueError(f"a record cut inside its chunk ({exc})") from exc
        if at > end:
            raise ValueError("a record past the end of its chunk")
        if not offs:
            return
        o = np.array(offs, dtype=np.int64)
        b = np.frombuffer(buf, np.uint8)
        ops = b[o]
        msg = ops == MESSAGE
        for j in np.flatnonzero(~msg).tolist():
            if ops[j] == CHANNEL:
                self.channel(buf, offs[j] + 9)
            elif ops[j] == SCHEMA:
                self.schema(buf, offs[j] + 9)
        om = o[msg]
        if not len(om):
            return
        n = _gather(b, om + 1, 8).view("<u8").ravel()
        if np.any(n < 22):
            raise ValueError("a message record shorter than its header")
        cid = _gather(b, om + 9, 2).view("<u2").ravel()
        t = _gather(b, om + 15, 8).view("<u8").ravel().astype(np.int64)
        if not self.known[cid].all():
            bad = int(cid[~self.known[cid]][0])
            raise ValueError(f"message on unknown channel {bad}")
        out = self.out
        out.count += len(om)
        out.reached_ns = max(out.reached_ns, int(t.max()))
        keep = self.kept[cid]
        if keep.any():
            st = om[keep] + 31
            en = om[keep] + 9 + n[keep].astype(np.int64)
            self.payloads.extend([buf[s:e] for s, e in zip(st.tolist(), en.tolist(), strict=True)])
            self.cids.append(cid[keep])
            self.times.append(t[keep])

    def finish(self) -> Scan:
        """Group the kept payloads by topic (in file order within each)."""
        out = self.out
        for cid, topic in self.channels.items():
            if self.kept[cid]:
                out.messages.setdefault(topic, [])
                out.log_ns.setdefault(topic, [])
        if self.cids:
            cid = np.concatenate(self.cids)
            t = np.concatenate(self.times)
            order = np.argsort(cid, kind="stable")
            cut = np.flatnonzero(np.diff(cid[order])) + 1
            pay = self.payloads
            for grp in np.split(order, cut):
                c = int(cid[grp[0]])
                topic = self.channels[c]
                idx = grp.tolist()
                out.messages[topic].extend(
                    [pay[idx[0]]] if len(idx) == 1 else itemgetter(*idx)(pay)
                )
                out.log_ns[topic].extend(t[grp].tolist())
        self.payloads, self.cids, self.times = [], [], []
        return out


def _gather(b: np.ndarray, at: np.ndarray, width: int) -> np.ndarray:
    """(n, width) bytes of b at the offsets ``at``, contiguous (to view as one number each)."""
    return np.ascontiguousarray(b[at[:, None] + np.arange(width)])


WINDOW = 4  # chunks decompressed ahead of the one being walked


def scan(path: str | Path, keep: Callable[[str], bool] | None = None) -> Scan:
    """Every record of the MCAP file, in order; of the messages, the payloads of the topics
    ``keep`` accepts (all when None). Raises CutShort or Damaged, each with what was read
    before (OSError when the file cannot be read). Chunks are decompressed (and CRCs
    computed) in two threads ahead of the walk, which takes them in file order."""
    data = Path(path).read_bytes()
    r = _Reader(keep)
    pending: deque = deque()

    def drain(limit: int) -> None:
        while len(pending) > limit:
            job = pending.popleft()
            if isinstance(job, Future):
                raw = job.result()
                r.records(raw, 0, len(raw))
            else:
                job()

    try:
        with ThreadPoolExecutor(2) as pool:
            try:
                for job in _walk(data, r, pool):
                    pending.append(job)
                    drain(WINDOW)
            except BaseException:
                drain(0)  # what precedes the damage or the cut, in order
                raise
            drain(0)
    except CutShort:
        raise CutShort(r.finish()) from None
    except Exception as exc:
        for job in pending:
            if isinstance(job, Future):
                job.cancel()
        raise Damaged(r.finish(), exc) from exc
    return r.finish()


def _inflate(kind: str, data: memoryview, size: int, crc: int) -> bytes:
    raw = _decompress(kind, data, size)
    if len(raw) != size:
        raise ValueError(f"chunk decompressed to {len(raw)} bytes, not {size}")
    if crc and zlib.crc32(raw) != crc:
        raise ValueError(f"chunk CRC mismatch (expected {crc})")
    return raw


def _check_crc(fut: Future, want: int) -> Callable[[], None]:
    def check() -> None:
        if fut.result() != want:
            raise ValueError("data section CRC mismatch")

    return check


def _chunk_ends(data: bytes) -> dict[int, int]:
    """From the summary's chunk indexes: each chunk's offset -> the end of the message
    indexes that follow it (skipped: the reader does not need them). Empty without a
    summary (a file cut short) or when it cannot be parsed."""
    size = len(data)
    foot = size - 8 - 29
    if size < 8 + 29 + 8 or data[size - 8 :] != MAGIC or data[foot] != FOOTER:
        return {}
    try:
        (start,) = _U64(data, foot + 9)
        out: dict[int, int] = {}
        at = start
        while start and at < foot:
            op, n = _REC(data, at)
            if op == CHUNK_INDEX:
                _, _, c_at, c_len = struct.unpack_from("<QQQQ", data, at + 9)
                (m,) = _U32(data, at + 9 + 32)
                (mi_len,) = _U64(data, at + 9 + 36 + m)
                out[c_at] = c_at + c_len + mi_len  # c_len: the whole chunk record
            at += 9 + n
        return out
    except struct.error:
        return {}


def _walk(data: bytes, r: _Reader, pool: ThreadPoolExecutor) -> Iterator[object]:
    """The top-level records in order, as jobs: a chunk's decompression (a Future) or a
    callable that takes a record into ``r``."""
    if data[:8] != MAGIC:
        raise ValueError(f"not an MCAP file (bad magic {data[:8]!r})")
    out = r.out
    view = memoryview(data)
    ends = _chunk_ends(data)
    at, size = 8, len(data)
    try:
        while True:
            if at + 9 > size:
                raise CutShort
            op, n = _REC(data, at)
            body = at + 9
            nxt = body + n
            if nxt > size:
                raise CutShort
            if op == CHUNK:
                _, _, usize, ucrc = _CHUNK(data, body)
                kind, p = _string(data, body + 28)
                (clen,) = _U64(data, p)
                p += 8
                if p + clen > nxt:
                    raise ValueError("chunk data past the end of its record")
                yield pool.submit(_inflate, kind, view[p : p + clen], usize, ucrc)
                end = ends.get(at, nxt)
                nxt = end if nxt <= end <= size else nxt
            elif op == MESSAGE:
                yield partial(r.records, data, at, nxt)
            elif op == CHANNEL:
                yield partial(r.channel, data, body)
            elif op == SCHEMA:
                yield partial(r.schema, data, body)
            elif op == METADATA:
                name, p = _string(data, body)
                out.metadata[name], _ = _map(data, p)
            elif op == ATTACHMENT:
                p = body + 16
                name, p = _string(data, p)
                _, p = _string(data, p)
                (alen,) = _U64(data, p)
                blob = data[p + 8 : p + 8 + alen]
                (acrc,) = _U32(data, p + 8 + alen)
                if acrc and zlib.crc32(view[body : p + 8 + alen]) != acrc:
                    raise ValueError(f"attachment {name!r} CRC mismatch")
                out.attachments[name] = blob
            elif op == DATA_END:
                (dcrc,) = _U32(data, body)
                if dcrc:
                    yield _check_crc(pool.submit(zlib.crc32, view[:at]), dcrc)
            elif op == FOOTER:
                if data[nxt : nxt + 8] != MAGIC:
                    raise CutShort
                yield partial(setattr, out, "complete", True)
                return
            at = nxt
    except struct.error as exc:
        raise ValueError(f"a record cut inside itself ({exc})") from exc


__all__ = ["CutShort", "Damaged", "Scan", "scan"]
