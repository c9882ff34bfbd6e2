"""``neubtf bench``: render time of a scene with neubtf, as ratios to diffuse; or of
any materials (neural, tabulated, PBR) side by side on the validation plane.

    neubtf bench scenes/preview.xml -D material=materials/bricks.npz   # under neubtf_path
    neubtf bench --materials A.npz B.npz                              # stock path, a plane
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from ..render.passes import MODES
from . import add_scene_defines, positive_int


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("scene", type=Path, nargs="?", default=Path("scenes/preview.xml"),
                   help="scene with neubtf materials")
    p.add_argument("--materials", type=Path, nargs="+", default=None, metavar="MATERIAL",
                   help="instead of a scene: time each material on the validation plane "
                        "beside a grey diffuse (a neubtf weights .npz, a btftable .npz from "
                        "`neubtf factorise`, or a `neubtf fit-pbr` folder)")
    p.add_argument("--spp", type=positive_int, default=16, help="samples per pixel")
    p.add_argument("--res", type=positive_int, default=None,
                   help="image size (the scene's 'res' parameter; default 256, and 128 for "
                        "--materials)")
    p.add_argument("--repeats", type=positive_int, default=3, help="timed renders per measurement")
    p.add_argument("--modes", nargs="+", choices=MODES, default=list(MODES),
                   help=f"execution modes to measure (default: {' '.join(MODES)})")
    p.add_argument("--json", type=Path, default=None, help="also write the results as JSON")
    add_scene_defines(p)


def run(args) -> int:
    from ..atomic import atomic_write_text
    from ..evaluate import render_bench as rb

    defines = dict(args.defines)
    if args.materials and defines:
        raise ValueError("-D sets a parameter of the scene; with --materials there is none "
                         "(the materials go on the validation plane)")
    if "res" in defines and args.res is not None:
        raise ValueError(f"--res {args.res} and -D res={defines['res']}: give the image size "
                         "once")
    if args.materials:
        materials = {str(p): rb.material_bsdf(p) for p in args.materials}
        r = rb.bench_materials(materials, spp=args.spp, res=args.res or 128,
                               repeats=args.repeats, modes=args.modes)
        text = rb.format_materials(r)
    else:
        if not args.scene.is_file():
            raise FileNotFoundError(f"scene file {args.scene} not found")
        defines.setdefault("res", str(args.res or 256))
        r = rb.bench_render(args.scene, spp=args.spp, repeats=args.repeats, modes=args.modes,
                            **defines)
        text = rb.format_results(r)
    print(text)
    if args.json:
        atomic_write_text(args.json, json.dumps(r, indent=1))
    return 0
