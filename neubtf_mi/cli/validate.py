"""``neubtf validate MATERIAL.npz DATA``: the material in a render against its micro-geometry.

    neubtf validate scenes/materials/bumps.npz data/bumps
    neubtf validate bumps.npz data/bumps --view 60,0 --light 30,180 --out cmp.png --json
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from ..evaluate.validate import SPHERE_TILES, SPHERE_VIEW, Setup

DESCRIPTION = """\
Path-traces the dataset's own micro-geometry with stock Mitsuba (a tiled triangle mesh
with vertices at texel centres, z = height_scale * (h - mean h), the recorded albedo and
base BSDF; `path` with max_depth = 2 + the data's interreflections) and renders the
neural material on the flat reference plane z = 0 with the same orthographic camera,
sun (a directional light of irradiance 1) and tiling. It also renders the plain textured
plane (base BSDF + albedo, no geometry) as a baseline, and the reference a second time
with another seed: the PSNR between the two is the comparison's noise floor. On the
plane, the oracle is the data's ceiling: the generator's own BTF image of the render's
one (light, view) pair on the same flat plane, what a perfect fit of the data would
score; the network's own error is what the neural material adds to it.

PSNR (linear and sRGB, peak 1), the scale-free relative RMSE (RMSE / mean reference) and
mean ratio (mean / mean reference), and, when the package flip-evaluator is installed
(pip install neubtf_mi[validate]), NVIDIA's HDR-FLIP are over the interior after a box
downsample (sphere: an equatorial band); the relative RMSE also per rendered pixel, on
the same area. PSNR at peak 1 flatters dim materials; the scale-free numbers do not. Writes a
side-by-side PNG with an error map. Needs a dataset made by `neubtf generate` (it
records its micro-geometry); measured data (e.g. converted with convert-ubo) has no
geometry to compare with and is refused saying so.
"""


def _angles(text: str) -> tuple[float, float]:
    try:
        theta, phi = (float(t) for t in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"takes THETA,PHI in degrees (e.g. 30,60), got {text!r}") from None
    return theta, phi


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.description = DESCRIPTION
    d = Setup()
    p.add_argument("weights", type=Path, help="trained material (.npz)")
    p.add_argument("data", type=Path,
                   help="the dataset it was trained on (directory made by neubtf generate)")
    p.add_argument("--view", type=_angles, default=None, metavar="THETA,PHI",
                   help=f"camera direction in degrees from the normal / from +u "
                        f"(default: {d.view[0]:g},{d.view[1]:g}; sphere: "
                        f"{SPHERE_VIEW[0]:g},{SPHERE_VIEW[1]:g}, facing the equator)")
    p.add_argument("--light", type=_angles, default=d.light, metavar="THETA,PHI",
                   help=f"sun direction, the same way (default: {d.light[0]:g},{d.light[1]:g})")
    p.add_argument("--sphere", action="store_true",
                   help="a sphere instead of the plane: the reference is a sphere mesh "
                        "displaced by the height field, the neural render the smooth sphere; "
                        "the view is fixed and every local (light, view) pair shows at once")
    p.add_argument("--tiles", type=int, default=None,
                   help=f"plane: copies of the patch per side; sphere: patches from pole "
                        f"to pole, twice that around (default: plane {d.tiles}, sphere "
                        f"{SPHERE_TILES})")
    p.add_argument("--spp", type=int, default=d.spp,
                   help=f"samples per pixel of every render (default: {d.spp})")
    p.add_argument("--resolution", type=int, default=d.resolution,
                   help=f"rendered pixels per side (default: {d.resolution})")
    p.add_argument("--downsample", type=int, default=d.downsample,
                   help=f"box filter before the PSNR, k x k pixels (default: {d.downsample})")
    p.add_argument("--seed", type=int, default=d.seed, help="sampler seed (default: 0)")
    p.add_argument("--out", type=Path, default=None,
                   help="side-by-side PNG (default: <material>_validate.png here)")
    p.add_argument("--json", action="store_true", help="print the report as JSON")
    p.add_argument("--no-progress", dest="progress", action="store_false",
                   help="no progress bar")


def run(args) -> int:
    from ..evaluate.oracle import add_oracle
    from ..evaluate.validate import validate
    from ..evaluate.validate_image import write_comparison

    setup = Setup.for_surface(args.sphere, tiles=args.tiles, view=args.view, light=args.light,
                              spp=args.spp, resolution=args.resolution,
                              downsample=args.downsample, seed=args.seed)
    report = add_oracle(validate(args.weights, args.data, setup, progress=args.progress),
                        args.data, setup)
    out = args.out or Path(f"{args.weights.stem}_validate.png")
    write_comparison(report, out)
    report.pop("images")
    report.pop("mask")
    report["image"] = str(out)
    if args.json:
        print(json.dumps(report, indent=1))
        return 0
    v, l = setup.view, setup.light
    print(f"{args.weights} vs micro-geometry of {args.data} ({report['base_bsdf']['type']}, "
          f"{report['bounces']} bounce(s)); view {v[0]:g},{v[1]:g}, light {l[0]:g},{l[1]:g}, "
          f"{setup.spp} spp, {'sphere' if setup.sphere else f'{setup.tiles}x{setup.tiles} tiles'}")
    for key, label in (("neural", "neural material"), ("textured", "textured plane"),
                       ("oracle", "oracle (the data)"), ("noise_floor", "reference, 2nd seed")):
        if key not in report:          # the sphere has no oracle
            continue
        r = report[key]
        flip = f"  FLIP {r['flip']:.4f}" if "flip" in r else ""
        print(f"  {label:<20} PSNR {r['psnr_linear']:7.2f} dB linear  "
              f"{r['psnr_srgb']:7.2f} dB sRGB  rel. RMSE {r['rel_rmse']:.4f} "
              f"(per pixel {r['rel_rmse_pixel']:.4f})  mean ratio {r['ratio']:.3f}{flip}")
    for note in report["notes"]:
        print(f"  note: {note}")
    print(f"  {report['seconds']:.1f} s -> {out}")
    return 0
