"""``neubtf bench``: render time of a scene with neubtf, as ratios to diffuse."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from ..render.passes import MODES


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("scene", type=Path, nargs="?", default=Path("scenes/preview.xml"),
                   help="scene with neubtf materials")
    p.add_argument("--spp", type=int, default=16, help="samples per pixel")
    p.add_argument("--res", type=int, default=256,
                   help="image size (the scene's 'res' parameter)")
    p.add_argument("--repeats", type=int, default=3, help="timed renders per measurement")
    p.add_argument("--modes", nargs="+", choices=MODES, default=list(MODES),
                   help=f"execution modes to measure (default: {' '.join(MODES)})")
    p.add_argument("--json", type=Path, default=None, help="also write the results as JSON")


def run(args) -> int:
    from ..evaluate.render_bench import bench_render, format_results

    if not args.scene.is_file():
        raise FileNotFoundError(f"scene file {args.scene} not found")
    r = bench_render(args.scene, spp=args.spp, repeats=args.repeats, modes=args.modes,
                     res=str(args.res))
    print(format_results(r))
    if args.json:
        args.json.write_text(json.dumps(r, indent=1))
    return 0
