"""Benchmarks print their figures side by side; run with `make bench` (not part of `make test`)."""

from __future__ import annotations

import time
from collections.abc import Callable


def best_of(fn: Callable[[], None], repeats: int = 5) -> float:
    """Best wall time of `repeats` runs: the least disturbed by this noisy machine."""
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def table(title: str, rows: list[tuple[str, str]]) -> None:
    width = max(len(r[0]) for r in rows)
    print(f"\n== {title}")
    for name, value in rows:
        print(f"  {name:<{width}}  {value}")
