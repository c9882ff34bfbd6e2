"""Where a learned sampler's time goes, per BSDF ``sample`` call.

    python benchmarks/bench_sampler_cost.py --threads 1 scenes/materials/bumps.npz [more.npz]

For each material with a sampler: ``--queries`` random queries (uv on the tile,
views cosine-distributed), the fastest of ``--repeats`` evaluations (after two
warm-up ones) of each part, and ``neubtf``'s whole ``sample`` with
``sampling="learned"`` against ``"cosine"`` (interleaved). Parts: the decoder's
feature lookup, the decoder given the features, the sampler's MLP, its parameters
(the MLP plus the softmax) and a whole ``sampler.sample``.
"""

from __future__ import annotations

import argparse
import sys
import time


def once(fn) -> float:
    """Seconds of one run of ``fn``, its outputs evaluated."""
    import drjit as dr
    t = time.perf_counter()
    dr.eval(*fn())
    return time.perf_counter() - t


def fastest(fn, repeats: int) -> float:
    """The fastest of ``repeats`` runs of ``fn``, after two warm-up runs (they compile)."""
    return min([once(fn) for _ in range(repeats + 2)][2:])


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("materials", nargs="+", help="weights files with a sampler")
    p.add_argument("--queries", type=int, default=1 << 18)
    p.add_argument("--repeats", type=int, default=11)
    p.add_argument("--threads", type=int, default=None)
    args = p.parse_args(argv)
    import drjit as dr
    import mitsuba as mi
    import numpy as np
    mi.set_variant("llvm_ad_rgb")
    if args.threads:
        dr.set_thread_count(args.threads)
    import neubtf_mi  # noqa: F401  (registers the plugins)
    from neubtf_mi.model import weights

    n = args.queries
    rng = np.random.default_rng(0)
    point = lambda: mi.Point2f(*rng.random((2, n)).astype(np.float32))
    uv, view, s2 = point(), mi.warp.square_to_cosine_hemisphere(point()), point()
    s1 = mi.Float(rng.random(n).astype(np.float32))
    si = dr.zeros(mi.SurfaceInteraction3f, n)
    si.uv, si.wi, si.sh_frame = uv, view, mi.Frame3f(mi.Vector3f(0, 0, 1))
    dr.eval(uv, view, s1, s2, si)
    ctx = mi.BSDFContext()
    for path in args.materials:
        model = weights.load(path)
        if model.sampler is None:
            raise SystemExit(f"{path}: has no sampler (add one with `neubtf train-sampler`)")
        sampler, lod = model.sampler, model.lod_range[0]
        features = model.lookup(uv, view, lod)
        dr.eval(*features)
        parts = {
            "lookup": lambda: model.lookup(uv, view, lod),
            "decoder (features given)": lambda: [model.reflectance(uv, view, view, lod,
                                                                   features=features)[0]],
            "sampler MLP": lambda: sampler.logits(features, view),
            "sampler parameters": lambda: [sampler(features, view)],
            "sampler.sample": lambda: list(sampler.sample(sampler(features, view), view,
                                                          s1, s2)),
        }
        print(f"{path}: {sampler!r}, {n} queries, 1 call each")
        for name, fn in parts.items():
            print(f"  {name:28s} {fastest(fn, args.repeats) * 1e3:8.1f} ms")
        bsdfs = {s: mi.load_dict({"type": "neubtf", "weights": str(path), "sampling": s})
                 for s in ("cosine", "learned")}
        times = {s: [] for s in bsdfs}
        for _ in range(args.repeats + 2):           # interleaved; the first two compile
            for s, bsdf in bsdfs.items():
                times[s].append(once(lambda: list(bsdf.sample(ctx, si, s1, s2))))
        best = {s: min(v[2:]) for s, v in times.items()}
        print(f"  bsdf.sample: cosine {best['cosine'] * 1e3:.1f} ms, learned "
              f"{best['learned'] * 1e3:.1f} ms ({best['learned'] / best['cosine']:.2f}x)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
