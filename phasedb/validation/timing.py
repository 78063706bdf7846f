"""How phasedb times a call: the best of interleaved rounds, on a machine others share.

The benchmarks (:mod:`phasedb.bench`) and the speed-against-error experiment
(:mod:`phasedb.validation.tradeoff`) time their calls with these; speeds are then read as
ratios of times measured side by side, never as absolute numbers.
"""

from __future__ import annotations

import time
from typing import Callable

import numpy as np

__all__ = ["best_time_s", "best_times_s", "throughput_per_s"]


def best_time_s(fn: Callable[[], object], *, repeat: int = 5, number: int = 1) -> float:
    """Best wall time in seconds of ``number`` calls of ``fn``, over ``repeat`` rounds.

    The minimum is the least noisy estimate of the cost on a shared machine.
    """
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(number):
            fn()
        best = min(best, (time.perf_counter() - t0) / number)
    return float(best)


def best_times_s(fns: dict, *, repeat: int = 7, self_timed=()) -> dict:
    """Best wall time in seconds of each callable, measured in interleaved rounds.

    Every round runs each function once, in turn, so a burst of load from elsewhere on the
    machine slows all of them alike and their ratios stay meaningful; and each finds the
    caches as the others left them. The callables named in ``self_timed`` return their own
    time (a peer that must prepare its inputs outside the clock).
    """
    best = {k: np.inf for k in fns}
    for _ in range(repeat):
        for k, fn in fns.items():
            t0 = time.perf_counter()
            got = fn()
            elapsed = got if k in self_timed else time.perf_counter() - t0
            best[k] = min(best[k], elapsed)
    return {k: float(v) for k, v in best.items()}


def throughput_per_s(fn: Callable[[], object], n_items: int, **kw) -> float:
    """Items per second of ``fn``, which processes ``n_items`` per call."""
    return n_items / best_time_s(fn, **kw)
