"""Zenoh-style key expressions: '/'-separated chunks, ``*`` = one chunk, ``**`` = any number of
chunks (zero included), ``$*`` = any run of characters inside one chunk.

Concrete keys (those that are published) contain no wildcard. See the Zenoh key-expression
specification; the matching here follows it for the three wildcards.
"""

from __future__ import annotations

import re
from functools import lru_cache

_FORBIDDEN = set("#?")


class KeyExprError(ValueError):
    pass


def _chunks(expr: str) -> list[str]:
    if not isinstance(expr, str) or not expr:
        raise KeyExprError(f"key expression must be a non-empty string, got {expr!r}")
    if expr.startswith("/") or expr.endswith("/"):
        raise KeyExprError(f"key expression {expr!r} must not start or end with '/'")
    bad = _FORBIDDEN.intersection(expr)
    if bad:
        raise KeyExprError(f"key expression {expr!r} contains forbidden {''.join(sorted(bad))!r}")
    chunks = expr.split("/")
    if any(c == "" for c in chunks):
        raise KeyExprError(f"key expression {expr!r} has an empty chunk")
    for c in chunks:
        if c not in ("*", "**") and "*" in c.replace("$*", ""):
            raise KeyExprError(f"key expression {expr!r}: '*' must be a whole chunk or '$*'")
    return chunks


def validate_key(key: str) -> str:
    """A concrete key (no wildcards); raises KeyExprError otherwise."""
    if "*" in key:
        raise KeyExprError(f"published key {key!r} must not contain wildcards")
    _chunks(key)
    return key


@lru_cache(maxsize=1024)
def _compiled(expr: str) -> tuple[str | re.Pattern[str], ...]:
    """Chunks of ``expr``: the strings "*" / "**", or a compiled chunk pattern."""
    out: list[str | re.Pattern[str]] = []
    for c in _chunks(expr):
        if c in ("*", "**"):
            out.append(c)
        else:
            out.append(re.compile("[^/]*".join(re.escape(s) for s in c.split("$*")) + r"\Z"))
    return tuple(out)


@lru_cache(maxsize=16384)
def matches(expr: str, key: str) -> bool:
    """Does the key expression ``expr`` match the concrete ``key``? (DP over chunks.)"""
    pat = _compiled(expr)
    keys = key.split("/")
    # reach[j]: the first i pattern chunks can match the first j key chunks
    reach = [True] + [False] * len(keys)
    for p in pat:
        new = [False] * (len(keys) + 1)
        if p == "**":
            seen = False
            for j in range(len(keys) + 1):
                seen = seen or reach[j]
                new[j] = seen
        else:
            for j in range(len(keys)):
                if reach[j] and (p == "*" or p.match(keys[j]) is not None):
                    new[j + 1] = True
        reach = new
    return reach[len(keys)]
