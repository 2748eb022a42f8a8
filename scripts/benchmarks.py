"""Timing helpers shared by the benchmark scripts: interleaved repeats, best-of medians."""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np


def time_per_call(fn: Callable[[], object], calls: int) -> float:
    """Seconds per call of `fn` over `calls` calls."""
    start = time.perf_counter()
    for _ in range(calls):
        fn()
    return (time.perf_counter() - start) / calls


def interleaved(fns: dict[str, Callable[[], object]], calls: int, rounds: int = 5
                ) -> dict[str, float]:
    """Median seconds per call of each function, measured in alternating rounds.

    Alternating the candidates round by round exposes them to the same machine load, so their
    ratio is meaningful even when absolute times drift.
    """
    samples: dict[str, list[float]] = {name: [] for name in fns}
    for _ in range(rounds):
        for name, fn in fns.items():
            samples[name].append(time_per_call(fn, calls))
    return {name: float(np.median(v)) for name, v in samples.items()}
