"""Cost of each generator effect: time per 1 M samples, relative to the all-off baseline.

    python benchmarks/bench_generate.py [--preset bumps] [--resolution 64] [--pairs 8]
                                        [--spp 8] [--repeats 3] [--threads 1]

A "sample" is one jittered point of one texel of one level of one (wi, wo) pair, i.e.
one primary ray plus whatever the switched-on effects add. The first call of each
setting compiles its kernel (reported separately); the timed calls reuse it.
Writes the table to ``docs/results/bench_generate.md`` (``--result``).
"""

from __future__ import annotations

import time

import _common

#: (label, (parallax, shadows, interreflection bounces, prefilter), levels)
SETTINGS = (
    ("baseline: all off", (False, False, 0, False), [0]),
    ("+ parallax/masking", (True, False, 0, False), [0]),
    ("+ shadows", (False, True, 0, False), [0]),
    ("+ interreflections 1", (False, False, 1, False), [0]),
    ("+ interreflections 2", (False, False, 2, False), [0]),
    ("+ prefilter (levels 0-2)", (False, False, 0, True), [0, 1, 2]),
    ("all on, 1 bounce", (True, True, 1, True), [0, 1, 2]),
    ("all on, 2 bounces", (True, True, 2, True), [0, 1, 2]),
)


def main(argv=None) -> int:
    p = _common.parser(__doc__, "bench_generate.md", threads=1)
    p.add_argument("--preset", default="bumps", help="generator preset (default bumps)")
    p.add_argument("--resolution", type=int, default=64, help="texels per side (default 64)")
    p.add_argument("--pairs", type=int, default=8, help="(wi, wo) pairs (default 8)")
    p.add_argument("--spp", type=int, default=8, help="samples per texel (default 8)")
    p.add_argument("--repeats", type=int, default=3, help="timed renders per setting")
    args = p.parse_args(argv)

    import neubtf_mi  # noqa: F401  (first: libLLVM for Dr.Jit)
    from neubtf_mi.variant import ensure_variant
    from neubtf_mi.data.generate import Effects, PatchRenderer, direction_pairs
    from neubtf_mi.data.presets import PRESETS
    if args.preset not in PRESETS:
        p.error(f"--preset: {args.preset!r} is not one of {', '.join(sorted(PRESETS))}")
    ensure_variant()
    import drjit as dr
    dr.set_thread_count(args.threads)
    preset = PRESETS[args.preset]
    height, albedo = preset(args.resolution, 0)
    renderer = PatchRenderer(height, albedo, height_scale=preset.height_scale,
                             bsdf=preset.bsdf, roughness=preset.roughness)
    wi, wo = direction_pairs(args.pairs, "stratified", seed=0)
    with _common.recorded(args, argv):
        print(f"preset {args.preset} ({preset.bsdf}), {args.resolution}² texels, "
              f"{args.pairs} pairs, spp {args.spp}, {dr.thread_count()} thread(s)\n")
        print("| setting | samples | compile s | s / 1M | M samples/s | × baseline |")
        print("|---|---|---|---|---|---|")
        _measure(renderer, wi, wo, args, Effects)
    return 0


def _measure(renderer, wi, wo, args, Effects) -> None:
    """Print one table row per setting."""
    base = None
    for label, switches, levels in SETTINGS:
        effects = Effects(*switches)
        n = args.pairs * len(levels) * args.resolution ** 2 * args.spp
        t0 = time.perf_counter()
        renderer.render(wi, wo, levels, args.spp, 0, effects)
        first = time.perf_counter() - t0
        times = []
        for r in range(args.repeats):
            t0 = time.perf_counter()
            renderer.render(wi, wo, levels, args.spp, r + 1, effects)
            times.append(time.perf_counter() - t0)
        per_m = min(times) / n * 1e6
        base = base or per_m
        print(f"| {label} | {n:,} | {max(first - per_m * n / 1e6, 0):.2f} | {per_m:.3f} | "
              f"{1 / per_m:.2f} | {per_m / base:.2f} |")


if __name__ == "__main__":
    raise SystemExit(main())
