"""Timing: repeat a call and take its median, and print a duration in the unit that suits it."""

from __future__ import annotations

import math
import statistics
import time
from collections.abc import Callable

import numpy as np

__all__ = ["measure", "format_seconds", "verdict", "STEADY"]

#: A bar's verdict is flagged as not reliable where the C floor's samples around its measurement
#: differ by more than this ratio (slowest over fastest): the machine's speed changed under it. Set
#: between the spread of a quiet machine's samples and that of a machine whose speed moves within
#: seconds (docs/benchmarks.md has both). A spread below it can still swing a bar with a 5 % margin:
#: the tables print the spread beside the verdict.
STEADY = 1.25


def measure(fn: Callable[[], object], min_time: float = 0.5, min_repeats: int = 5,
            max_repeats: int = 2000):
    """Time fn() repeatedly: (median, min, max) in seconds and the number of repeats."""
    times = []
    start = time.perf_counter()
    while len(times) < max_repeats and (len(times) < min_repeats or time.perf_counter() - start
                                        < min_time):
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


def verdict(value: float, bound: float, at_most: bool, floor_samples=(),
            samples_of: str = "the C floor") -> str:
    """"met" or "not met" for a bar (``value`` at most, or at least, ``bound``), decided on the
    value itself, not on its printed rounding ("not decided" for a value that is not finite).
    ``floor_samples``: the C floor's times (or rates) sampled around the measurement (or, named by
    ``samples_of``, another reference's); where they spread by more than ``STEADY``, or one of them
    is not a positive finite number, the verdict says it is not reliable, and why."""
    if not isinstance(at_most, bool):
        raise ValueError(f"at_most must be True or False, got {at_most!r}")
    value = float(value)
    if not math.isfinite(value):
        return f"not decided (the value is {value})"
    word = "met" if (value <= bound if at_most else value >= bound) else "not met"
    samples = [float(x) for x in np.atleast_1d(np.asarray(floor_samples, dtype=float))]
    bad = [x for x in samples if not (math.isfinite(x) and x > 0)]
    if bad:
        return word + (
            f" (not reliable: {len(bad)} of the {len(samples)} samples of "
            f"{samples_of} around it are not positive finite numbers: {bad[0]!r})")
    if len(samples) >= 2 and max(samples) / min(samples) > STEADY:
        word += (
            f" (not reliable: the {len(samples)} samples of {samples_of} around it differ by up to "
            f"{max(samples) / min(samples):.3f}x, more than {STEADY}x: the machine's speed "
            f"changed under it)")
    return word
