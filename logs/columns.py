"""Bulk protobuf decoding: many messages of one type parsed by protobuf's C code in one call,
their fields returned as numpy columns, one entry per message.

The payloads are concatenated, each preceded by a constant *prefix* that holds one sentinel
occurrence of every field, and the whole is parsed as a "columns" message: the same field
numbers, every scalar field repeated, so that every occurrence is kept in order:

    double / float (singular or repeated)   -> repeated fixed64 / fixed32 (the raw bits)
    (u)int32, bool, enum                    -> repeated uint64 (the raw varint)
    string                                  -> repeated string
    message (singular)                      -> its own columns message, singular: the
                                               occurrences merge, so its columns continue

In each column the n sentinels split the occurrences by message: a singular field's value is
the last occurrence after its message's sentinel (protobuf's rule for a field given twice),
the default where there is none; a repeated field's values are all of them, with a count per
message. A column holding more than n sentinels (a real value equal to the sentinel), any
field that the columns message does not know (a field added since, another wire type), or a
type outside the table makes the accessors (or ``decode``) return None, and the caller
decodes message by message. So the result is that of ``FromString`` on each payload.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache

import numpy as np
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from google.protobuf.descriptor import Descriptor, FieldDescriptor
from google.protobuf.unknown_fields import UnknownFieldSet

Array = np.ndarray
F = FieldDescriptor
FDP = descriptor_pb2.FieldDescriptorProto
_SENT64 = 0x7FFC_DEAD_BEEF_C0DE  # a quiet NaN with a payload: the double sentinel
_SENT32 = 0x7FE0_C0DE  # a NaN with a payload: the float sentinel
_SENTVAR = (1 << 63) | 0xC0DE  # no (u)int32, bool or enum encodes as this varint
_SENTSTR = "\x01twfleet.columns.sentinel\x01"
_VARINT = (F.TYPE_UINT32, F.TYPE_INT32, F.TYPE_BOOL, F.TYPE_ENUM)
# kind -> (column type, wire type of the sentinel, sentinel, numpy dtype of the raw column)
_KINDS = {
    "f64": (FDP.TYPE_FIXED64, 1, _SENT64, np.uint64),
    "f32": (FDP.TYPE_FIXED32, 5, _SENT32, np.uint32),
    "varint": (FDP.TYPE_UINT64, 0, _SENTVAR, np.uint64),
    "string": (FDP.TYPE_STRING, 2, _SENTSTR, object),
}


class _Unsupported(Exception):
    pass


def _kind(f: FieldDescriptor) -> str:
    if f.containing_oneof is not None:
        raise _Unsupported(f.full_name)  # a oneof: setting one field clears the others
    if f.type == F.TYPE_DOUBLE:
        return "f64"
    if f.type == F.TYPE_FLOAT:
        return "f32"
    if f.is_repeated:
        raise _Unsupported(f.full_name)  # repeated ints, strings, messages
    if f.type in _VARINT:
        return "varint"
    if f.type == F.TYPE_STRING:
        return "string"
    if f.type == F.TYPE_MESSAGE:
        return "message"
    raise _Unsupported(f.full_name)  # 64-bit ints, bytes, ...


def _varint(n: int) -> bytes:
    out = bytearray()
    while True:
        b, n = n & 0x7F, n >> 7
        out.append(b | (0x80 if n else 0))
        if not n:
            return bytes(out)


def _field(number: int, wire: int, value: int | str | bytes) -> bytes:
    tag = _varint((number << 3) | wire)
    if wire == 1:
        return tag + int(value).to_bytes(8, "little")
    if wire == 5:
        return tag + int(value).to_bytes(4, "little")
    if wire == 0:
        return tag + _varint(int(value))
    data = value.encode() if isinstance(value, str) else value
    return tag + _varint(len(data)) + data


@dataclass(frozen=True)
class _Layout:
    cls: type  # the columns message
    prefix: bytes  # one sentinel occurrence of every field
    kinds: dict[str, str]
    fields: dict[str, FieldDescriptor]
    subs: dict[str, _Layout]  # message fields


_POOL = descriptor_pool.DescriptorPool()


@cache
def _layout(desc: Descriptor) -> _Layout | None:
    """The columns message of ``desc`` (None: a field type outside the table)."""
    try:
        kinds = {f.name: _kind(f) for f in desc.fields}
    except _Unsupported:
        return None
    subs: dict[str, _Layout] = {}
    for f in desc.fields:
        if kinds[f.name] == "message":
            sub = _layout(f.message_type)
            if sub is None:
                return None
            subs[f.name] = sub
    name = "C_" + desc.full_name.replace(".", "_")
    fdp = descriptor_pb2.FileDescriptorProto(
        name=f"twfleet_columns/{name}.proto", package="twfleet_columns", syntax="proto3"
    )
    fdp.dependency.extend(sorted({s.cls.DESCRIPTOR.file.name for s in subs.values()}))
    msg = fdp.message_type.add(name=name)
    prefix = b""
    for f in desc.fields:
        kind = kinds[f.name]
        if kind == "message":
            sub = subs[f.name]
            msg.field.add(
                name=f.name,
                number=f.number,
                type=FDP.TYPE_MESSAGE,
                type_name="." + sub.cls.DESCRIPTOR.full_name,
                label=FDP.LABEL_OPTIONAL,
            )
            prefix += _field(f.number, 2, sub.prefix)
            continue
        col, wire, sentinel, _ = _KINDS[kind]
        msg.field.add(name=f.name, number=f.number, type=col, label=FDP.LABEL_REPEATED)
        if f.is_repeated:  # a packed field: one value, the sentinel
            width = 8 if kind == "f64" else 4
            prefix += _field(f.number, 2, int(sentinel).to_bytes(width, "little"))
        else:
            prefix += _field(f.number, wire, sentinel)
    _POOL.Add(fdp)
    cls = message_factory.GetMessageClass(_POOL.FindMessageTypeByName(f"twfleet_columns.{name}"))
    return _Layout(cls, prefix, kinds, {f.name: f for f in desc.fields}, subs)


def _clean(layout: _Layout, parsed: object) -> bool:
    """No field unknown to the columns messages, at any depth."""
    if len(UnknownFieldSet(parsed)):
        return False
    return all(_clean(sub, getattr(parsed, name)) for name, sub in layout.subs.items())


class Columns:
    """n messages of one type, field by field (see the module's docstring); an accessor
    returns None where its column cannot be split exactly (decode by message then)."""

    def __init__(self, layout: _Layout, parsed: object, n: int) -> None:
        self._l, self._m, self.n = layout, parsed, n

    def _column(self, name: str) -> tuple[Array, Array, Array] | None:
        """The raw column's non-sentinel entries, their message index and whether each is
        the last of its message."""
        kind = self._l.kinds[name]
        _, _, sentinel, dtype = _KINDS[kind]
        col = getattr(self._m, name)
        if dtype is object:
            raw = np.array(list(col), dtype=object)
            s = np.asarray(raw == np.array(sentinel, dtype=object), dtype=bool)
        else:
            raw = np.array(col, dtype=dtype)
            s = raw == sentinel
        if int(s.sum()) != self.n or (self.n and not s[0]):
            return None
        grp = np.cumsum(s) - 1
        keep = ~s
        last = np.append(s[1:], True)[keep]
        return raw[keep], grp[keep], last

    def scalar(self, name: str) -> Array | None:
        """A singular numeric field: float64 / float32 / int64 / bool per message."""
        f = self._l.fields[name]
        kind = self._l.kinds[name]
        if f.is_repeated or kind not in ("f64", "f32", "varint"):
            raise TypeError(f"{f.full_name} is not a singular number")
        c = self._column(name)
        if c is None:
            return None
        vals, grp, last = c
        out = np.zeros(self.n, vals.dtype)
        out[grp[last]] = vals[last]
        if kind == "f64":
            return out.view(np.float64)
        if kind == "f32":
            return out.view(np.float32)
        low = out.astype(np.uint32)  # a 32-bit field keeps the varint's low 32 bits
        if f.type == F.TYPE_BOOL:
            return out != 0
        if f.type == F.TYPE_UINT32:
            return low.astype(np.int64)
        return low.view(np.int32).astype(np.int64)

    def strings(self, name: str) -> list[str] | None:
        """A singular string field."""
        if self._l.kinds[name] != "string":
            raise TypeError(f"{self._l.fields[name].full_name} is not a string")
        c = self._column(name)
        if c is None:
            return None
        vals, grp, last = c
        out = np.full(self.n, "", dtype=object)
        out[grp[last]] = vals[last]
        return out.tolist()

    def repeated(self, name: str) -> tuple[Array, Array] | None:
        """A repeated double or float field: (all values in order as float64, the count of
        each message)."""
        f = self._l.fields[name]
        if not f.is_repeated:
            raise TypeError(f"{f.full_name} is not repeated")
        c = self._column(name)
        if c is None:
            return None
        vals, grp, _ = c
        values = vals.view(np.float64 if self._l.kinds[name] == "f64" else np.float32)
        return values.astype(np.float64), np.bincount(grp, minlength=self.n)

    def message(self, name: str) -> Columns:
        """A singular message field, as the columns of its n values (the default message's
        where a message has none)."""
        if self._l.kinds[name] != "message":
            raise TypeError(f"{self._l.fields[name].full_name} is not a message")
        return Columns(self._l.subs[name], getattr(self._m, name), self.n)


def decode(desc: Descriptor | type, payloads: list[bytes]) -> Columns | None:
    """The columns of ``payloads`` (encodings of messages of type ``desc``, a descriptor or
    a message class), or None where they cannot be decoded in bulk. Raises what protobuf
    raises on a payload that is not a message."""
    if isinstance(desc, type):
        desc = desc.DESCRIPTOR
    layout = _layout(desc)
    if layout is None:
        return None
    pre = layout.prefix
    parsed = layout.cls.FromString(pre + pre.join(payloads) if payloads else b"")
    if not _clean(layout, parsed):
        return None
    return Columns(layout, parsed, len(payloads))


__all__ = ["Columns", "decode"]
