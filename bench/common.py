"""Timing helpers for the benchmarks."""

from __future__ import annotations

import time
from collections.abc import Callable


def best_of(fn: Callable[[], object], repeat: int = 7, number: int = 1) -> float:
    """Best wall time of ``fn`` [s] over ``repeat`` rounds of ``number`` calls."""
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(number):
            fn()
        best = min(best, (time.perf_counter() - t0) / number)
    return best


def row(name: str, value_s: float, goal_s: float | None = None, note: str = "") -> str:
    goal = (
        ""
        if goal_s is None
        else f"  goal <= {goal_s * 1e3:g} ms: {'ok' if value_s <= goal_s else 'MISSED'}"
    )
    return f"  {name:<48} {value_s * 1e3:10.3f} ms{goal}{('  ' + note) if note else ''}"
