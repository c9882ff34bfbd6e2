"""Light tracing against path tracing: ``ptracer`` vs ``path`` on the shipped materials.

    python benchmarks/bench_transport.py [--res 64] [--spp-ptracer 256] [--spp-path 1024]
                                         [--materials bumps bricks] [--threads 1]
                                         [--light spot|point] [--ignore-mode]

The scene is :func:`neubtf_mi.evaluate.transport.lit_plane` (a plane seen 20°
off its normal, lit by a spot light 65° off it, direct light only). Each
material is rendered by Mitsuba's light tracer (``TransportMode.Importance``)
and its path tracer (``Radiance``), and the two images are compared on 8×8-pixel
block means: the ratio of means and the relative block difference, next to a
stock ``diffuse`` control rendered in the same run. A material passes when its
mean is within 3 % and its block difference within 2× the control's (or 0.02,
whichever is larger).

``--ignore-mode`` makes ``neubtf`` treat every call as ``Radiance`` (the
behaviour before issue 14), to show what the check catches.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--res", type=int, default=64, help="image size (a multiple of 8)")
    p.add_argument("--spp-ptracer", type=int, default=256)
    p.add_argument("--spp-path", type=int, default=1024)
    p.add_argument("--materials", nargs="+", default=["bumps", "bricks"],
                   help="names in scenes/materials/ or paths of weights files")
    p.add_argument("--threads", type=int, default=0, help="Dr.Jit threads (0: all cores)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--light", choices=("spot", "point"), default="spot",
                   help="the emitter: a spot aimed at the plane, or an isotropic point light")
    p.add_argument("--ignore-mode", action="store_true",
                   help="call the BTF as in Radiance mode under ptracer too (the old bug)")
    args = p.parse_args(argv)
    if args.res < 8 or args.res % 8:
        p.error(f"--res must be a positive multiple of 8, got {args.res}")

    import neubtf_mi
    neubtf_mi.set_variant()
    import drjit as dr
    import mitsuba as mi
    if args.threads:
        dr.set_thread_count(args.threads)
    from neubtf_mi.render import bsdf
    from neubtf_mi.evaluate import transport

    if args.ignore_mode:
        radiance_only = bsdf.btf_directions
        bsdf.btf_directions = lambda si, wo, mode=None: radiance_only(si, wo)

    def weights(name):
        path = Path(name)
        if not path.suffix:
            path = ROOT / "scenes" / "materials" / f"{name}.npz"
        if not path.is_file():
            p.error(f"material {name!r}: no weights file {path}")
        return str(path)

    rows = [("diffuse (control)", transport.DIFFUSE)]
    rows += [(name, transport.neubtf_material(weights(name))) for name in args.materials]
    print(f"lit plane {args.res}², ptracer {args.spp_ptracer} spp vs path {args.spp_path} spp, "
          f"{args.light} light, 8×8 blocks, variant {mi.variant()}, {dr.thread_count()} threads"
          + (", mode IGNORED" if args.ignore_mode else ""))
    print("| material | mean, ptracer / path | block relative difference | agrees | seconds |")
    print("|---|---|---|---|---|")
    control, failed = None, False
    for name, material in rows:
        t0 = time.perf_counter()
        pt, pa = transport.render_pair(material, args.spp_ptracer, args.spp_path, args.res,
                                       seed=args.seed, light=args.light)
        c = transport.compare(pt, pa)
        if control is None:
            control, verdict = c, "(control)"
        else:
            ok = transport.agrees(c, control)
            failed |= not ok
            verdict = "yes" if ok else f"NO (bound {transport.block_bound(control):.3f})"
        print(f"| {name} | {c.mean_ratio:.3f} | {c.block_diff:.3f} | {verdict} | "
              f"{time.perf_counter() - t0:.1f} |", flush=True)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
