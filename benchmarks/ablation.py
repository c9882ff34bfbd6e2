"""The ablation of docs/ablation.md: the poster's Table 1 on the preset suite.

Generates the suite under ``<out>/data`` if missing (32² texels, 192 direction
pairs, levels 0-2, 16 spp; ``--per-image`` for one pair per image instead of one
per texel), runs ``neubtf ablate`` on it at ``neubtf train``'s default budget
(5,000 steps × 16,384 queries, lr 1e-3 for every configuration) and copies its
table to ``docs/results/ablation.md`` (``--result``):

    python benchmarks/ablation.py                        # its time: docs/ablation.md
    python benchmarks/ablation.py --per-image --out out/ablation-img --result -
    python benchmarks/ablation.py --ray                  # the runs as Ray tasks (docs/cluster.md)
    python benchmarks/ablation.py --ray auto --materials bricks,bumps,grooves,leather,weave
"""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

import _common


def main(argv=None) -> int:
    ap = _common.parser(__doc__, "ablation.md", threads=1)
    ap.add_argument("--out", default="out/ablation", help="suite, weights and tables")
    ap.add_argument("--materials", default="bricks,bumps,leather", help="presets of the suite")
    ap.add_argument("--steps", default="5000", help="steps per run (default 5000)")
    ap.add_argument("--batch", default="16384", help="queries per step (default 16384)")
    ap.add_argument("--lr", default="1e-3", help="peak learning rate (default 1e-3)")
    ap.add_argument("--per-image", action="store_true",
                    help="one (wi, wo) pair per image instead of one per texel")
    ap.add_argument("--ray", nargs="?", const="", default=None, metavar="ADDRESS",
                    help="run the runs as Ray tasks (neubtf ablate --ray), one thread each")
    args = ap.parse_args(argv)
    from neubtf_mi.cli import main as neubtf
    ray = [] if args.ray is None else ["--ray"] + ([args.ray] if args.ray else [])
    texel = [] if args.per_image else ["--set", "data.per_texel=true"]
    rc = neubtf(["--threads", str(args.threads), "ablate", "--out", args.out,
                 "--suite", str(Path(args.out) / "data"), "--materials", args.materials,
                 "--steps", args.steps, "--set", f"train.batch_size={args.batch}",
                 "--set", f"train.lr={args.lr}", *texel,
                 "--no-progress", "--job-threads", str(args.threads), *ray])
    result = _common.result_path(args)
    if rc == 0 and result is not None:
        result.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(Path(args.out) / "ablation.md", result)
    return rc


if __name__ == "__main__":
    sys.exit(main())
