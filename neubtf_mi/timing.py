"""Timing helpers shared by the benchmarks and ``neubtf eval --speed``.

Dr.Jit launches kernels asynchronously: a timing must wait for them
(``dr.sync_thread``), and the first call of a traced function includes its
compilation, so it is excluded as a warm-up.
"""

from __future__ import annotations

import statistics
import time

import drjit as dr
import mitsuba as mi


def wall_times(fn, repeats: int = 5, warmup: int = 1, sync=dr.sync_thread) -> list[float]:
    """Wall times of ``repeats`` calls of ``fn()`` after ``warmup`` untimed ones.

    Each call starts and ends with ``sync()`` (Dr.Jit's by default; another
    framework's for a peer), so queued work is neither charged nor missed.
    """
    times = []
    for r in range(warmup + repeats):
        sync()
        t0 = time.perf_counter()
        fn()
        sync()
        if r >= warmup:
            times.append(time.perf_counter() - t0)
    return times


def median_time(fn, repeats: int = 5, warmup: int = 1) -> float:
    """Median wall time of ``fn()`` (its result evaluated and waited for)."""
    return statistics.median(wall_times(lambda: dr.eval(fn()), repeats, warmup))


def random_queries(n: int, seed: int = 0):
    """``n`` evaluated random queries ``(uv, wi, wo, rng)``: uv in the unit tile,
    directions uniform on the upper hemisphere; ``rng`` can draw more."""
    rng = mi.PCG32(n, seed)
    square = lambda: mi.Point2f(rng.next_float32(), rng.next_float32())
    uv = square()
    wi = mi.warp.square_to_uniform_hemisphere(square())
    wo = mi.warp.square_to_uniform_hemisphere(square())
    dr.eval(uv, wi, wo)
    return uv, wi, wo, rng
