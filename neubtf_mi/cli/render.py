"""``neubtf render``: render a Mitsuba scene (XML) that uses ``neubtf`` materials.

    neubtf render scenes/preview.xml -o preview          # preview.png + preview.exr
    neubtf render scenes/preview.xml -o out.png --spp 16 -D res=256
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..render.passes import DEFAULT_MAX_PATHS, MODES
from . import add_scene_defines


def _not_positive(value: str) -> bool:
    try:
        return int(value) < 1
    except ValueError:
        return False


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("scene", type=Path, help="Mitsuba 3 scene file (.xml)")
    p.add_argument("-o", "--output", type=Path, default=None,
                   help="output image: .png or .jpg (sRGB 8 bit), .exr (linear float), or "
                        "a name without suffix for .png and .exr (default: the scene's name, "
                        "both formats); another suffix is an error")
    p.add_argument("--spp", type=int, default=None,
                   help="samples per pixel (default: the scene's sampler)")
    add_scene_defines(p)
    p.add_argument("--mode", choices=MODES, default="wavefront",
                   help="Dr.Jit execution mode: 'wavefront' runs the network as "
                        "straight-line kernels (fast; memory bounded by --max-paths), "
                        "'symbolic' records one megakernel (low memory, slower)")
    p.add_argument("--max-paths", type=int, default=DEFAULT_MAX_PATHS,
                   help="wavefront mode: paths (pixels x spp) per pass; lower it to save memory")
    p.add_argument("--seed", type=int, default=0, help="sampler seed")


def run(args) -> int:
    from ..render.driver import FilmSizeError, image_targets, render, write_image
    from ..render.emitter_choice import stock_estimator_note
    from ..render.xml import load_file

    if not args.scene.is_file():
        raise FileNotFoundError(f"scene file {args.scene} not found")
    if args.spp is not None and args.spp < 1:
        raise ValueError(f"--spp must be >= 1, got {args.spp}")
    if args.max_paths < 1:
        raise ValueError(f"--max-paths must be >= 1, got {args.max_paths}")
    output = args.output or Path(args.scene.stem)
    image_targets(output)                 # an unwritable suffix fails before the render
    scene = load_file(args.scene, **dict(args.defines))
    note = stock_estimator_note(scene)
    if note:
        print(f"note: {args.scene}: {note}", file=sys.stderr)
    try:
        image, seconds = render(scene, spp=args.spp, mode=args.mode, seed=args.seed,
                                max_paths=args.max_paths)
    except FilmSizeError as exc:
        given = [f"-D {n}={v}" for n, v in args.defines if _not_positive(v)]
        raise FilmSizeError(f"{args.scene}: {exc}"
                            + (f" (check {', '.join(given)})" if given else "")) from None
    files = write_image(image, output)
    print(f"rendered {args.scene} in {seconds:.2f} s ({args.mode}) -> "
          + ", ".join(str(f) for f in files))
    return 0
