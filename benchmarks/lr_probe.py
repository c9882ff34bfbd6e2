"""Learning-rate sensitivity of the four configurations (one material, fixed budget).

    python benchmarks/lr_probe.py --data out/ablation/data/bricks --lrs 3e-4,1e-3,3e-3,1e-2
Prints a Markdown table of held-out PSNR (linear) per configuration and peak lr.
"""

from __future__ import annotations

import argparse
import sys

import neubtf_mi

neubtf_mi.set_variant()

import drjit as dr  # noqa: E402

from neubtf_mi.data import load_dataset  # noqa: E402
from neubtf_mi.train.ablation import ABLATION_OPTIONS  # noqa: E402
from neubtf_mi.train.trainer import train  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", required=True)
    ap.add_argument("--lrs", default="3e-4,1e-3,3e-3,1e-2")
    ap.add_argument("--configs", default="1,2,3,4")
    ap.add_argument("--steps", type=int, default=ABLATION_OPTIONS.steps)
    ap.add_argument("--batch", type=int, default=ABLATION_OPTIONS.batch_size)
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args(argv)
    dr.set_thread_count(args.threads)
    ds = load_dataset(args.data)
    lrs = [float(x) for x in args.lrs.split(",")]
    print(f"| config | " + " | ".join(f"lr {lr:g}" for lr in lrs) + " |")
    print("|---|" + "---|" * len(lrs))
    for c in args.configs.split(","):
        cells = []
        for lr in lrs:
            r = train(ds, c, steps=args.steps, batch_size=args.batch, lr=lr,
                      eval_every=args.steps)
            cells.append(f"{r.info['psnr_linear']:.2f}")
        print(f"| {c} | " + " | ".join(cells) + " |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
