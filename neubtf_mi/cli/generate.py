"""``neubtf generate``: render a synthetic BTF dataset of a height-field patch.

    neubtf generate --preset bricks --out data/bricks
    neubtf generate --preset all --out data/suite          # one sub-directory per preset
    neubtf generate --height H.png --albedo A.png --resolution 64 --directions 256 --out DIR
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from ..data.directions import DISTRIBUTIONS
from ..data.geometry import BSDFS
from ..data.presets import PRESETS


def _levels(text: str):
    """'3' -> 3 levels (0, 1, 2); '0,2,4' -> those levels; 'all' -> None (down to 1 texel)."""
    if text.strip() == "all":
        return None
    try:
        if "," in text:
            return [int(t) for t in text.split(",") if t.strip()]
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"--lods takes a count (e.g. 3) or a list of levels (e.g. 0,1,3), got {text!r}")


def _directions(text: str):
    if text == "auto":
        return text
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--directions: {text!r} is neither 'auto' nor a "
                                         "number of pairs") from None
    if n < 1:
        raise argparse.ArgumentTypeError(f"--directions must be >= 1, got {n}")
    return n


def _positive(kind):
    def parse(text):
        value = kind(text)
        if value < 0:
            raise argparse.ArgumentTypeError(f"must be >= 0, got {text}")
        return value
    return parse


def add_arguments(p: argparse.ArgumentParser) -> None:
    src = p.add_argument_group("material (a preset, or a height map and an albedo map)")
    src.add_argument("--preset", choices=sorted(PRESETS) + ["all"], default=None,
                     help="built-in procedural material; 'all' makes one sub-directory of "
                          "--out per preset. Presets: " + "; ".join(
                              f"{n}: {pr.description}" for n, pr in sorted(PRESETS.items())))
    src.add_argument("--height", type=Path, default=None,
                     help="height map: a grey-level PNG/EXR of any size (white = high), "
                          "resampled periodically to --resolution")
    src.add_argument("--albedo", type=Path, default=None,
                     help="albedo map: RGB PNG (sRGB-encoded) or EXR (linear), any size; "
                          "default with --height: constant 0.5 grey")
    src.add_argument("--height-scale", type=float, default=None,
                     help="height of white above black, in units of the patch width "
                          "(default: the preset's, or 0.05)")
    src.add_argument("--bsdf", choices=BSDFS, default=None,
                     help="base BSDF of the micro-geometry; the albedo drives its "
                          "(diffuse/specular) reflectance (default: the preset's, or diffuse)")
    src.add_argument("--roughness", type=float, default=None,
                     help="GGX alpha of roughplastic/roughconductor (default: preset's or 0.3)")

    smp = p.add_argument_group("sampling")
    smp.add_argument("--resolution", type=int, default=64, help="texels per side of the patch")
    smp.add_argument("--directions", type=_directions, default="auto",
                     help="images per level: the number of (wi, wo) pairs, or of per-texel "
                          "designs with --per-texel; auto (default): by the base BSDF, 1024 "
                          "for glossy plastics (roughplastic alpha <= 0.3: their highlights "
                          "need them, docs/fidelity.md), else 256")
    how = smp.add_mutually_exclusive_group()
    how.add_argument("--per-texel", dest="per_texel", action="store_const", const=True,
                     default="auto",
                     help="every texel of every training image draws its own (wi, wo) (a "
                          "Latin hypercube per texel): millions of "
                          "distinct pairs for the same samples; held-out images keep fixed "
                          "pairs (the ones the per-image dataset of this seed holds out). "
                          "Default: per texel for the glossy bases (roughplastic, "
                          "roughconductor: docs/fidelity.md), per image for diffuse")
    how.add_argument("--per-image", dest="per_texel", action="store_const", const=False,
                     help="one (wi, wo) pair per image, whatever the base BSDF")
    smp.add_argument("--distribution", choices=DISTRIBUTIONS,
                     default="stratified",
                     help="stratified: Latin hypercube over both hemispheres (theta <= 80 "
                          "deg); specular: half of them near the mirror configuration; "
                          "ubo2003: pairs drawn from the fixed "
                          "81-direction Bonn UBO2003 set (convert-ubo reads UBO2014's 151)")
    smp.add_argument("--lods", type=_levels, default=None,
                     help="levels of detail: a count N (levels 0..N-1), a list like 0,2,4, or "
                          "'all'; level k = footprint of 2^k texels (default: all, every level "
                          "down to one texel: 7 at 64²)")
    smp.add_argument("--spp", type=int, default=8,
                     help="samples per texel (stratified in the footprint when a square)")
    smp.add_argument("--seed", type=int, default=0, help="seed for directions, split, noise")

    eff = p.add_argument_group("effects (switched-off effects cost nothing)")
    eff.add_argument("--no-parallax", dest="parallax", action="store_false",
                     help="flat textured plane (patch albedo and normals): no parallax or "
                          "masking")
    eff.add_argument("--no-shadows", dest="shadows", action="store_false",
                     help="no cast shadows")
    eff.add_argument("--interreflections", type=_positive(int), default=1, metavar="N",
                     help="indirect bounces between micro-facets (0 = direct light only)")
    eff.add_argument("--no-prefilter", dest="prefilter", action="store_false",
                     help="render level 0 only (no multi-scale prefiltering)")

    out = p.add_argument_group("output")
    out.add_argument("--out", type=Path, required=True, help="dataset directory to create")
    out.add_argument("--dtype", choices=("float16", "float32"), default="float16",
                     help="storage type of rgb.npy")
    out.add_argument("--test-fraction", type=float, default=0.1,
                     help="fraction of direction pairs held out for testing")
    out.add_argument("--overwrite", action="store_true",
                     help="replace an existing dataset at --out")
    out.add_argument("--no-progress", dest="progress", action="store_false",
                     help="no progress bar")


def _check(args) -> None:
    if (args.preset is None) == (args.height is None):
        raise ValueError("give either --preset NAME or --height H.png (with --albedo A.png)")
    if args.albedo is not None and args.height is None:
        raise ValueError("--albedo needs --height (or use --preset)")
    if args.height_scale is not None and args.height_scale < 0:
        raise ValueError(f"--height-scale must be >= 0, got {args.height_scale}")
    if args.resolution < 2:
        raise ValueError(f"--resolution must be >= 2, got {args.resolution}")
    if args.spp < 1:
        raise ValueError(f"--spp must be >= 1, got {args.spp}")
    if args.roughness is not None and not 0 < args.roughness <= 1:
        raise ValueError(f"--roughness must be in (0, 1], got {args.roughness}")


def run(args) -> int:
    _check(args)
    from ..data.generate import generate, generate_preset

    common = dict(resolution=args.resolution, directions=args.directions,
                  distribution=args.distribution, lods=args.lods, spp=args.spp,
                  seed=args.seed, parallax=args.parallax, shadows=args.shadows,
                  interreflections=args.interreflections, prefilter=args.prefilter,
                  dtype=args.dtype, test_fraction=args.test_fraction,
                  overwrite=args.overwrite, progress=args.progress,
                  per_texel=args.per_texel)
    jobs = []
    if args.preset == "all":
        jobs = [(name, args.out / name) for name in sorted(PRESETS)]
    elif args.preset is not None:
        jobs = [(args.preset, args.out)]
    for name, out in jobs:
        t0 = time.perf_counter()
        path = generate_preset(name, out, height_scale=args.height_scale, bsdf=args.bsdf,
                               roughness=args.roughness, **common)
        _report(path, time.perf_counter() - t0)
    if args.height is not None:
        import numpy as np
        from ..data.images import load_albedo, load_height
        height = load_height(args.height)
        albedo = (load_albedo(args.albedo) if args.albedo is not None
                  else np.full(height.shape + (3,), 0.5, np.float32))
        meta = {"material": args.out.resolve().name,      # the dataset's, not the map's
                "producer": {"height_map": str(args.height),
                             "albedo_map": None if args.albedo is None else str(args.albedo)}}
        t0 = time.perf_counter()
        path = generate(height, albedo, args.out,
                        height_scale=0.05 if args.height_scale is None else args.height_scale,
                        bsdf=args.bsdf or "diffuse",
                        roughness=0.3 if args.roughness is None else args.roughness,
                        meta=meta, **common)
        _report(path, time.perf_counter() - t0)
    return 0


def _report(path: Path, seconds: float) -> None:
    from ..data.dataset import read_meta
    meta = read_meta(path)
    gen = meta.get("generation", {})
    size = sum(f.stat().st_size for f in path.iterdir() if f.is_file())
    print(f"{path}: {meta['n_images']} images of {meta['resolution'][0]}x"
          f"{meta['resolution'][1]}, levels {meta['lods']}, effects {meta['effects']}, "
          f"{size / 2**20:.1f} MiB, {seconds:.1f} s "
          f"({gen.get('samples_per_second', 0) / 1e6:.2f} M samples/s)")
