"""``neubtf convert-ubo FILE.btf --out DIR``: a UBO2014 BTF -> our dataset format.

Reads the factorised Bonn ``.btf`` (``!DFMF08FC``, ``!FMF06FC``, ``!FMF12FCE``) with
:mod:`neubtf_mi.data.ubo2014` and writes lod-0 images in our radiometric convention
(cos(theta_i) included). See ``docs/ubo2014.md``.
"""

from __future__ import annotations

import argparse
import sys


def _resolution(text: str):
    parts = text.lower().replace("x", " ").split()
    if len(parts) == 1:
        return int(parts[0])
    if len(parts) == 2:
        return int(parts[0]), int(parts[1])
    raise argparse.ArgumentTypeError(f"resolution must be R or HxW, not {text!r}")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", metavar="FILE.btf", help="UBO2014 .btf file")
    parser.add_argument("--out", required=True, metavar="DIR", help="output dataset directory")
    parser.add_argument("--pairs", type=int, default=None, metavar="N",
                        help="convert N random (view, light) pairs; all if omitted")
    parser.add_argument("--resolution", type=_resolution, default=None, metavar="R",
                        help="area-downsample to R x R (or HxW) texels; as stored if omitted")
    parser.add_argument("--seed", type=int, default=0, help="seed for --pairs and the split")
    parser.add_argument("--scale", type=float, default=1.0,
                        help="factor on the stored ABRDF (1: read it as a BRDF in 1/sr; "
                             "see docs/ubo2014.md)")
    parser.add_argument("--flip-rows", action="store_true",
                        help="reverse the texel rows (btf.hh / btf-extractor orientation)")
    parser.add_argument("--dtype", choices=("float16", "float32"), default="float16",
                        help="storage type of the images")
    parser.add_argument("--per-texel", action="store_true",
                        help="every texel of every training image its own (view, light) pair, "
                             "drawn from all 151 x 151 measured pairs; "
                             "--pairs is then the number of images (default 2000), the "
                             "held-out ones whole fixed-pair images")
    parser.add_argument("--overwrite", action="store_true", help="replace an existing dataset")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    from ..data import ubo2014, ubo_convert

    btf = ubo2014.read_btf(args.file)
    if args.per_texel:
        n = ubo_convert.PER_TEXEL_IMAGES if args.pairs is None else args.pairs
        print(f"{btf}\nconverting {n} images, one (view, light) pair per texel -> {args.out}")
    else:
        n = len(ubo_convert.select_pairs(btf.num_views, btf.num_lights, args.pairs, args.seed))
        print(f"{btf}\nconverting {n} (view, light) pairs -> {args.out}")
    bar = None
    if not args.no_progress:
        from tqdm import tqdm
        bar = tqdm(total=n, unit="img", file=sys.stderr)
    try:
        meta = ubo_convert.convert(args.file, args.out, pairs=args.pairs, resolution=args.resolution,
                               seed=args.seed, overwrite=args.overwrite, scale=args.scale,
                               flip_rows=args.flip_rows, dtype=args.dtype,
                               per_texel=args.per_texel,
                               progress=None if bar is None else bar.update)
    finally:
        if bar is not None:
            bar.close()
    h, w = meta["resolution"]
    print(f"wrote {n} images of {h}x{w} to {args.out}")
    return 0
