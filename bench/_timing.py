"""Timing helpers for the benchmarks: medians and spread over many runs, single thread."""

from __future__ import annotations

import os
import statistics
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

# one thread everywhere, before numpy/numba/OpenCV start their pools
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ.setdefault(_var, "1")


@dataclass
class Timing:
    """Median and spread of one stage, in milliseconds."""

    name: str
    median_ms: float
    p10_ms: float
    p90_ms: float
    runs: int

    def row(self) -> str:
        return (
            f"| {self.name} | {self.median_ms:9.2f} | {self.p10_ms:8.2f} – {self.p90_ms:8.2f} | {self.runs} |"
        )


def measure(
    name: str,
    fn: Callable[[], Any],
    runs: int = 20,
    warmup: int = 2,
    clock: Callable[[], float] = time.perf_counter,
) -> Timing:
    """Time ``fn`` ``runs`` times after ``warmup`` calls (JIT compilation stays out of the figures);
    ``clock``: wall time by default, ``time.process_time`` for CPU time."""
    for _ in range(warmup):
        fn()
    samples = []
    for _ in range(runs):
        t0 = clock()
        fn()
        samples.append((clock() - t0) * 1e3)
    samples.sort()
    q = statistics.quantiles(samples, n=10)
    return Timing(name, statistics.median(samples), q[0], q[-1], runs)


def table(title: str, timings: list[Timing]) -> str:
    """A markdown table of timings."""
    lines = [f"**{title}**", "", "| stage | median ms | p10 – p90 ms | runs |", "|---|---:|---:|---:|"]
    lines += [t.row() for t in timings]
    return "\n".join(lines) + "\n"
