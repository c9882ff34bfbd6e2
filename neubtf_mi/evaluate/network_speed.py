"""Inference speed of a neural BTF's networks alone, outside any renderer
(``neubtf eval --speed``, the ablation's it/s)."""

from __future__ import annotations

import drjit as dr

from ..timing import median_time, random_queries


def inference_speed(model, n: int = 512 * 512, repeats: int = 5, lod=0.0, seed: int = 0) -> dict:
    """Queries per second of ``model.eval`` on ``n`` random queries (default 512²).

    ``lod``: a Python float (one level for all queries, resolved while tracing),
    or ``("uniform", a, b)`` for a per-query level drawn uniformly in ``[a, b]``
    (a multi-scale scene: the poster's queries vary "UV, light, view and
    distance per pixel").
    One warm-up evaluation (kernel compilation) is excluded; each timed repeat
    evaluates the full batch and waits for it (``dr.sync_thread``); the median
    repeat is reported. ``it/s`` is
    batches of ``n`` per second, the poster's unit.
    """
    uv, wi, wo, rng = random_queries(n, seed)
    if isinstance(lod, tuple):
        lod = lod[1] + (lod[2] - lod[1]) * rng.next_float32()
        dr.eval(lod)
    t = median_time(lambda: model.eval(uv, wi, wo, lod), repeats)
    return {"queries": n, "seconds": t, "it_per_s": 1.0 / t, "queries_per_s": n / t}
