"""The full ablation benchmark behind docs/ablation.md.

Generates the preset suite (32² texels, 192 direction pairs, levels 0-2, 16 spp)
under ``out/ablation/data`` if missing, runs ``neubtf ablate`` on it with the
quick CPU budget on one thread, and copies the tables to ``docs/results/``:

    python benchmarks/ablation.py            # ~10 min on one core of the dev machine
    python benchmarks/ablation.py --steps 1000 --out out/ablation-1000
"""

from __future__ import annotations

import argparse
import shutil
import sys
from pathlib import Path

from neubtf_mi.cli import main as neubtf


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="out/ablation")
    ap.add_argument("--steps", default="300")
    ap.add_argument("--batch", default="16384")
    ap.add_argument("--threads", default="1")
    ap.add_argument("--docs", default="docs/results", help="where the tables are copied")
    args = ap.parse_args(argv)
    rc = neubtf(["--threads", args.threads, "ablate", "--out", args.out,
                 "--suite", str(Path(args.out) / "data"), "--steps", args.steps,
                 "--batch", args.batch, "--no-progress"])
    if rc == 0:
        docs = Path(args.docs)
        docs.mkdir(parents=True, exist_ok=True)
        for name in ("ablation.md", "ablation.json"):
            shutil.copyfile(Path(args.out) / name, docs / name)
    return rc


if __name__ == "__main__":
    sys.exit(main())
