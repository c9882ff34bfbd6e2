"""Reproduce the shipped preview material ``scenes/materials/bumps.npz``.

    python examples/make_preview_material.py          # ~5 minutes on 2 cores

The same as the two commands

    neubtf generate --preset bumps --out data/bumps
    neubtf train data/bumps --config 4 -o scenes/materials/bumps.npz

1. renders the ``bumps`` preset with the project's generator (64², 256 direction
   pairs, levels 0-2, parallax + shadows + one interreflection bounce);
2. trains configuration 4 (sine + cat, the poster's model) with the default
   budget of ``neubtf train`` (Adam, MAE + 10 MSE, cosine learning-rate decay);
3. writes the weights, with what they were trained on, atomically.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import neubtf_mi

ROOT = Path(__file__).resolve().parents[1]


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[1])
    p.add_argument("-o", "--out", type=Path, default=ROOT / "scenes/materials/bumps.npz")
    p.add_argument("--steps", type=int, default=None, help="default: neubtf train's")
    p.add_argument("--threads", type=int, default=None, help="Dr.Jit threads (default: all)")
    args = p.parse_args(argv)

    neubtf_mi.set_variant()
    if args.threads:
        import drjit as dr
        dr.set_thread_count(args.threads)
    from neubtf_mi.data.generate import generate_preset
    from neubtf_mi.train.trainer import train

    with tempfile.TemporaryDirectory() as tmp:
        data = generate_preset("bumps", Path(tmp) / "bumps", resolution=64)
        result = train(data, 4, steps=args.steps, output=args.out, progress=True)
    print(f"{args.out}: {result.model}, held-out PSNR {result.info.get('psnr_linear')}")


if __name__ == "__main__":
    main()
