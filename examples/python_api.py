"""The whole pipeline from Python: generate data, train, evaluate, add a sampler, render.

    python examples/python_api.py [--preset weave] [--steps 600] [--out out/example]
    python examples/python_api.py --threads 1 --resolution 8 --directions 16 --steps 5 \
        --sampler-steps 5 --res 16 --spp 1             # a smoke test: 20 s

Takes a minute or two on 2 cores at the defaults below (32² texels, 600 steps, a
256² render at 32 spp).
The shipped materials are made the same way, with larger budgets, by
``python scripts/shipped_materials.py`` (64², ``neubtf train``'s defaults).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import neubtf_mi
from neubtf_mi.cli import positive_int

ROOT = Path(__file__).resolve().parents[1]


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--preset", default="weave", help="material preset (neubtf generate)")
    p.add_argument("--resolution", type=positive_int, default=32, help="dataset texels per side")
    p.add_argument("--directions", type=positive_int, default=128,
                   help="(wi, wo) pairs per level")
    p.add_argument("--steps", type=positive_int, default=600, help="training steps")
    p.add_argument("--sampler-steps", type=positive_int, default=300,
                   help="sampler training steps")
    p.add_argument("--res", type=positive_int, default=256, help="rendered pixels per side")
    p.add_argument("--spp", type=positive_int, default=32, help="samples per pixel")
    p.add_argument("--threads", type=positive_int, default=None,
                   help="Dr.Jit worker threads (default: all cores)")
    p.add_argument("--out", type=Path, default=Path("out/example"), help="output folder")
    args = p.parse_args(argv)

    neubtf_mi.set_variant()                      # $NEUBTF_VARIANT, else llvm_ad_rgb; registers neubtf
    import drjit as dr
    import mitsuba as mi
    if args.threads is not None:
        dr.set_thread_count(args.threads)
    from neubtf_mi.data.generate import generate_preset
    from neubtf_mi.render.driver import render, write_image
    from neubtf_mi.data import load_dataset
    from neubtf_mi.train.heldout import evaluate
    from neubtf_mi.train.trainer import train
    from neubtf_mi.train.options import SamplerOptions
    from neubtf_mi.train.sampler_fit import fit_sampler

    # 1. data: a Mitsuba-rendered micro-geometry BTF (docs/generator.md)
    data = args.out / "data" / f"{args.preset}_{args.resolution}px_{args.directions}"
    if not (data / "meta.json").is_file():
        generate_preset(args.preset, data, resolution=args.resolution,
                        directions=args.directions)
    # 2. training: configuration 4 (sine + cat), checkpointed, resumable
    weights = args.out / f"{args.preset}.npz"
    result = train(data, "sincat", steps=args.steps, output=weights, progress=True)
    # 3. evaluation on the held-out direction pairs
    report = evaluate(result.model, load_dataset(data), "test")
    print(f"{weights}: {report['psnr_linear']:.2f} dB linear PSNR, "
          f"{result.model.megabytes:.3f} MB")
    # 3b. a learned importance sampler, with the BTF frozen (no data needed)
    sampled = fit_sampler(result.model, SamplerOptions(steps=args.sampler_steps), output=weights,
                          info=result.info, progress=True)
    rv = sampled.info["sampler"]["relative_variance"]
    print(f"sampler: relative variance of f/pdf {rv['learned']:.3g} (cosine {rv['cosine']:.3g})")
    # 4. rendering: the preview scene with this material
    scene = mi.load_file(str(ROOT / "scenes/preview.xml"), material=str(weights.resolve()),
                         res=str(args.res), spp=str(args.spp))
    image, seconds = render(scene)
    files = write_image(image, args.out / f"{args.preset}_preview")
    print(f"rendered in {seconds:.1f} s -> {', '.join(map(str, files))}")


if __name__ == "__main__":
    main()
