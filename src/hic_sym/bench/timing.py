"""Timing: repeat a call and take its median, and print a duration in the unit that suits it."""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable

__all__ = ["measure", "format_seconds", "verdict"]


def measure(fn: Callable[[], object], min_time: float = 0.5, min_repeats: int = 5, max_repeats: int = 2000):
    """Time fn() repeatedly: (median, min, max) in seconds and the number of repeats."""
    times = []
    start = time.perf_counter()
    while len(times) < max_repeats and (len(times) < min_repeats or time.perf_counter() - start < min_time):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), min(times), max(times), len(times)


def format_seconds(seconds: float) -> str:
    """A duration in µs, ms or s, with two or three decimals."""
    if seconds < 1e-3:
        return f"{seconds * 1e6:.2f} µs"
    if seconds < 1:
        return f"{seconds * 1e3:.3f} ms"
    return f"{seconds:.3f} s"


def verdict(value: float, bound: float, at_most: bool) -> str:
    """"met" or "not met" for a bar (``value`` at most, or at least, ``bound``), decided on the value
    itself, not on its printed rounding."""
    ok = value <= bound if at_most else value >= bound
    return "met" if ok else "not met"
