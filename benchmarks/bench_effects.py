"""A switched-off effect costs nothing: timings of the model with and without them.

    python benchmarks/bench_effects.py [--queries 262144] [--config 4] [--threads 1]

Writes the table to ``docs/results/bench_effects.md`` (``--result``).

All numbers are ratios to a baseline measured in the same run (the machine is
shared): the *decoder alone* -- bilinear lookups of every pyramid level at one
fixed level of detail plus the decoder MLP, hand-wired from the building blocks
with no parallax and no level-of-detail code at all.

* ``parallax off``: ``NeuralBTF.eval`` of a material trained without parallax;
  the offset network is neither allocated nor traced. Expect ~1.0; what
  remains above 1 (more for the cheap ``interp`` configurations) is
  ``eval``'s own input sanitation and output clamping, which the hand-wired
  baseline skips, not an effect.
* ``parallax on``: the same with the offset module, for comparison.
* ``lod constant``: a scene-wide constant ``lod`` (as the BSDF's ``lod``
  parameter): resolved while tracing; no per-query level code. Expect ~1.0.
* ``lod per query``: a ``Float`` level of detail per query, for comparison.
"""

from __future__ import annotations

import statistics
import sys

import _common


def main(argv=None):
    p = _common.parser(__doc__, "bench_effects.md", threads=1)
    p.add_argument("--queries", type=int, default=512 * 512, help="queries per evaluation")
    p.add_argument("--config", default="4", help="poster configuration 1-4 (default 4)")
    p.add_argument("--resolution", type=int, default=256,
                   help="finest pyramid level, texels per side (default 256)")
    p.add_argument("--repeats", type=int, default=7, help="timed runs per round (default 7)")
    args = p.parse_args(argv)

    import neubtf_mi
    neubtf_mi.set_variant()
    import drjit as dr
    dr.set_thread_count(args.threads)
    from neubtf_mi.model import NeuralBTF, poster_config
    from neubtf_mi.model import mlp
    from neubtf_mi.model.pyramid import bilinear
    from neubtf_mi.timing import median_time, random_queries

    n = args.queries
    uv, wi, wo, rng = random_queries(n, seed=1)
    lod = rng.next_float32() * 3
    dr.eval(lod)

    cfg = poster_config(args.config, resolution=args.resolution)
    flat = NeuralBTF.create(cfg.replace(parallax=False))
    relief = NeuralBTF.create(cfg.replace(parallax=True))

    def decoder_alone():
        pyr = flat.decoder.pyramid
        levels = range(pyr.levels) if pyr.mode == "cat" else [0]
        feats = []
        for k in levels:
            feats += bilinear(pyr.buffer, pyr.offsets[k], pyr.sizes[k], pyr.channels,
                              uv.x, uv.y)
        return mlp.evaluate(flat.decoder.net, feats + [wi.x, wi.y, wo.x, wo.y])

    cases = {
        "decoder alone (baseline)": decoder_alone,
        "parallax off, lod constant": lambda: flat.eval(uv, wi, wo, 0.0),
        "parallax on, lod constant": lambda: relief.eval(uv, wi, wo, 0.0),
        "parallax off, lod per query": lambda: flat.eval(uv, wi, wo, lod),
        "parallax on, lod per query": lambda: relief.eval(uv, wi, wo, lod),
    }

    # interleave the cases over rounds so that machine noise hits all alike
    times = {k: [] for k in cases}
    for _ in range(3):
        for k, fn in cases.items():
            times[k].append(median_time(fn, args.repeats))
    base = statistics.median(times["decoder alone (baseline)"])
    with _common.recorded(args, argv):
        print(f"configuration {args.config} ({cfg.pyramid_mode}/{cfg.activation}), {n:,} queries, "
              f"{cfg.levels} levels from {cfg.resolution}², {args.threads} thread(s)\n")
        print("| case | ms | × baseline | M queries/s |")
        print("|---|---|---|---|")
        for k in cases:
            t = statistics.median(times[k])
            print(f"| {k} | {t * 1e3:.1f} | {t / base:.2f} | {n / t / 1e6:.1f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
