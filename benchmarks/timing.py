"""Timing helpers: medians over repeated batches (this machine is noisy; 2 cores)."""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable


def median_seconds(fn: Callable[[], object], *, batch: int = 200, repeats: int = 15) -> float:
    """Median over ``repeats`` batches of the mean time of one call of ``fn``."""
    fn()  # warm-up
    samples = []
    for _ in range(repeats):
        start = time.perf_counter()
        for _ in range(batch):
            fn()
        samples.append((time.perf_counter() - start) / batch)
    return statistics.median(samples)
