"""Footprint level of detail on a far, grazing, tiled plane (``scenes/far_plane.xml``).

    python benchmarks/bench_lod.py [--truth-spp 1024] [--spp 4 64]
                                   [--image docs/results/far_plane.png]

Truth: Mitsuba's stock ``path`` at ``--truth-spp`` with ``lod_mode=fixed``,
``lod=0`` (the finest level: what the pixel integral converges to). At each
``--spp`` it renders, with a different seed:

* stock ``path`` at every constant lod of the material's trained range
  (``lod_mode=fixed``; the level a scene without footprints must pick);
* ``neubtf_path`` with footprint lod, for each ``lod_axis`` (minor / mean /
  major) at ``cone_scale`` 1, and the default axis at the ``--cone-scales``.

It prints PSNR (linear RGB and sRGB) against the truth and the render time
(both integrators run wavefront, in passes), as a Markdown table.
The rows go to ``docs/results/bench_lod.json`` (``--result``).
``--image`` writes a strip: truth | path lod 0 | best constant lod |
``neubtf_path``, at the first ``--spp``.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import _common

SCENE = _common.ROOT / "scenes" / "far_plane.xml"


def main(argv=None):
    p = _common.parser(__doc__, "bench_lod.json")
    p.add_argument("--truth-spp", type=int, default=1024, help="spp of the truth (default 1024)")
    p.add_argument("--spp", type=int, nargs="+", default=[4, 64],
                   help="spp of the compared renders (default 4 64)")
    p.add_argument("--cone-scales", type=float, nargs="*", default=[0.5, 2.0],
                   help="cone_scale values besides 1 (default 0.5 2)")
    p.add_argument("--width", type=int, default=160, help="image width (default 160)")
    p.add_argument("--height", type=int, default=96, help="image height (default 96)")
    p.add_argument("--material", default="materials/weave.npz",
                   help="weights file, relative to scenes/ (default materials/weave.npz)")
    p.add_argument("--image", type=Path, default=None,
                   help="also write the strip truth | path lod 0 | best constant | neubtf_path")
    args = p.parse_args(argv)

    import neubtf_mi
    neubtf_mi.set_variant()
    import mitsuba as mi
    import numpy as np

    from neubtf_mi.atomic import atomic_write_text
    from neubtf_mi.render.lod import DEFAULT_AXIS, LOD_AXES
    from neubtf_mi.render.driver import render, write_image
    from neubtf_mi.metrics import psnr_pair

    base = dict(material=args.material, width=str(args.width), height=str(args.height))

    def scene(**params):
        return neubtf_mi.load_file(SCENE, **{**base, **{k: str(v) for k, v in params.items()}})

    def shot(sc, spp, seed, integrator=None):
        image, seconds = render(sc, spp=spp, seed=seed, integrator=integrator)
        return np.array(image), seconds

    fixed = lambda lod: scene(integrator="path", lod_mode="fixed", lod=lod)
    lo, hi = fixed(0).shapes()[0].bsdf().model.lod_range
    truth, t_truth = shot(fixed(0), args.truth_spp, seed=10_000)
    print(f"truth: path, lod 0, {args.truth_spp} spp, {args.width}x{args.height}: "
          f"{t_truth:.1f} s; trained lod range {lo:g}..{hi:g}")

    cases = {f"path, lod {l:g}": (lambda l=l: (fixed(l), None))
             for l in np.arange(lo, hi + 0.5, 1.0)}
    for axis in LOD_AXES:
        cases[f"neubtf_path, {axis}"] = lambda axis=axis: (scene(lod_axis=axis), None)
    for s in args.cone_scales:
        cases[f"neubtf_path, {DEFAULT_AXIS}, cone_scale {s:g}"] = lambda s=s: (
            scene(), mi.load_dict({"type": "neubtf_path", "max_depth": 2, "cone_scale": s}))

    rows, images = [], {}
    for spp in args.spp:
        for name, make in cases.items():
            sc, integrator = make()
            shot(sc, 1, seed=1, integrator=integrator)                 # compile
            img, seconds = shot(sc, spp, seed=spp, integrator=integrator)
            q = psnr_pair(img, truth)
            rows.append({"case": name, "spp": spp, "seconds": seconds, **q})
            images[name, spp] = img
            print(f"| {name} | {spp} | {q['psnr_linear']:.2f} | {q['psnr_srgb']:.2f} | "
                  f"{seconds:.2f} |", flush=True)

    print("\n| case | spp | PSNR linear (dB) | PSNR sRGB (dB) | seconds |\n|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['case']} | {r['spp']} | {r['psnr_linear']:.2f} | {r['psnr_srgb']:.2f} | "
              f"{r['seconds']:.2f} |")
    for spp in args.spp:
        const = [r for r in rows if r["spp"] == spp and r["case"].startswith("path")]
        best = max(const, key=lambda r: r["psnr_linear"])
        ours = next(r for r in rows if r["spp"] == spp and
                    r["case"] == f"neubtf_path, {DEFAULT_AXIS}")
        print(f"{spp} spp: neubtf_path ({DEFAULT_AXIS}) {ours['psnr_linear']:.2f} dB; best "
              f"constant ({best['case']}) {best['psnr_linear']:.2f} dB; "
              f"margin {ours['psnr_linear'] - best['psnr_linear']:+.2f} dB")
    result = _common.result_path(args)
    if result is not None:
        atomic_write_text(result, json.dumps(
            {"command": _common.command_line(argv),
             "truth_spp": args.truth_spp, "truth_seconds": t_truth, "lod_range": [lo, hi],
             "rows": rows}, indent=1))
    if args.image:
        spp = args.spp[0]
        const = [r for r in rows if r["spp"] == spp and r["case"].startswith("path")]
        best = max(const, key=lambda r: r["psnr_linear"])["case"]
        strip = np.concatenate([truth, images[f"path, lod {lo:g}", spp], images[best, spp],
                                images[f"neubtf_path, {DEFAULT_AXIS}", spp]], axis=1)
        write_image(mi.TensorXf(strip.astype(np.float32)), args.image)
    return 0


if __name__ == "__main__":
    sys.exit(main())
