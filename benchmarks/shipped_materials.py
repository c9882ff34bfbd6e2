"""Train the materials shipped in scenes/materials/ (rendered by scenes/gallery.xml).

For each preset: generate its dataset with the generator's defaults (64² texels,
256 pairs, every level 0-6 down to one texel, 8 spp; under out/shipped/data,
skipped if present), train configuration 4 with `neubtf train`'s default budget,
evaluate, and write scenes/materials/<preset>.npz (a checkpoint makes an interrupted run resume).

    python benchmarks/shipped_materials.py --threads 1
    python benchmarks/shipped_materials.py --presets rocks --steps 3000
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from neubtf_mi.cli import main as neubtf

PRESETS = ("bumps", "bricks", "leather", "weave", "grooves")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--presets", default=",".join(PRESETS))
    ap.add_argument("--data", default="out/shipped/data")
    ap.add_argument("--out", default="scenes/materials")
    ap.add_argument("--threads", default="1")
    ap.add_argument("--steps", default=None, help="default: neubtf train's")
    args = ap.parse_args(argv)
    for name in args.presets.split(","):
        data = Path(args.data) / name
        if not (data / "meta.json").is_file():
            rc = neubtf(["--threads", args.threads, "generate", "--preset", name,
                         "--out", str(data), "--no-progress"])
            if rc:
                return rc
        extra = ["--steps", args.steps] if args.steps else []
        rc = neubtf(["--threads", args.threads, "train", str(data), "--config", "4",
                     "--no-progress", "-o", str(Path(args.out) / f"{name}.npz"), *extra])
        if rc:
            return rc
    return 0


if __name__ == "__main__":
    sys.exit(main())
