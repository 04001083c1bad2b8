"""Named random streams derived from the scenario seed.

Every random draw of a run comes from ``stream(seed, purpose, ...)``: a Generator whose
SeedSequence has the scenario seed as entropy and a spawn key derived from the purpose path.
Streams are independent of each other and of the order in which they are created.
"""

from __future__ import annotations

import zlib

import numpy as np


def _key(part: str | int) -> int:
    if isinstance(part, int) and not isinstance(part, bool) and part >= 0:
        return part
    return zlib.crc32(str(part).encode("utf-8"))


def seed_sequence(seed: int, *path: str | int) -> np.random.SeedSequence:
    return np.random.SeedSequence(entropy=int(seed), spawn_key=tuple(_key(p) for p in path))


def stream(seed: int, *path: str | int) -> np.random.Generator:
    """The Generator for ``path`` (e.g. ``("wind", "field")`` or ``("aircraft", "AC1", "mpc")``)."""
    return np.random.Generator(np.random.PCG64(seed_sequence(seed, *path)))
