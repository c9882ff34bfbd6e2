"""``neubtf fit-pbr DATA -o DIR``: a normal-mapped PBR material fitted to a dataset.

Per-texel albedo, normal and specular or roughness maps under stock Mitsuba's
``normalmap`` around ``roughplastic``, ``principled`` or ``roughconductor``, fitted by
autodiff through that BSDF (:mod:`neubtf_mi.train.pbr_fit`); writes EXR maps,
``DIR/material.xml`` and ``DIR/scene.xml`` that plain Mitsuba loads (docs/baselines.md).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from . import positive_int, resume_mode

#: How the fit's summary (``PBRFit.finish``) is printed.
SUMMARY_LABELS = {"alpha": "GGX alpha", "alpha_median": "median GGX alpha",
                  "specular": "specular"}


def add_arguments(p: argparse.ArgumentParser) -> None:
    from ..train.pbr_fit import BSDFS, PBROptions
    o = PBROptions()
    p.add_argument("data", metavar="DATA", help="dataset directory")
    p.add_argument("-o", "--output", required=True, metavar="DIR",
                   help="folder to write: the EXR maps, material.xml, scene.xml, fit.json")
    p.add_argument("--bsdf", choices=BSDFS, default=o.bsdf,
                   help="stock BSDF inside normalmap: roughplastic (one GGX alpha for the "
                        "material, a specular map), principled (metallic 0: a roughness "
                        "map, one specular value) or roughconductor (a mirror tinted by "
                        "the albedo map, a GGX alpha map)")
    p.add_argument("--steps", type=positive_int, default=o.steps, help="optimisation steps")
    p.add_argument("--batch", type=positive_int, default=o.batch_size,
                   help="texel queries per step")
    p.add_argument("--lr", type=float, default=o.lr, help="Adam's peak learning rate")
    p.add_argument("--loss", default=o.loss, help="training loss (mse, poster, log, relative, "
                                                  "cosine)")
    p.add_argument("--no-normals", action="store_true",
                   help="no normal map (the BSDF alone)")
    p.add_argument("--seed", type=int, default=0, help="seed of the batches")
    p.add_argument("--overwrite", action="store_true", help="replace an existing DIR")
    r = p.add_mutually_exclusive_group()
    r.add_argument("--resume", action="store_true",
                   help="require the checkpoint (DIR.pbr.ckpt.npz) and continue it "
                        "(default: continue it automatically if it exists)")
    r.add_argument("--restart", action="store_true", help="ignore an existing checkpoint")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--json", action="store_true", help="print the fit's record as JSON")


def run(args) -> int:
    from ..data import load_dataset
    from ..train.checkpoint import checkpoint_path
    from ..train.pbr_fit import PBRFit, PBROptions, fit_pbr

    out = Path(args.output)
    ckpt = checkpoint_path(out, PBRFit.checkpoint_tag)
    if out.exists() and not args.overwrite and not ckpt.exists():
        raise FileExistsError(f"--output {out}: already exists; pass --overwrite to replace it")
    if out.exists() and not out.is_dir():
        raise FileExistsError(f"--output {out}: exists and is not a folder")
    options = PBROptions(bsdf=args.bsdf, steps=args.steps, batch_size=args.batch, lr=args.lr,
                         loss=args.loss, seed=args.seed, normals=not args.no_normals)
    dataset = load_dataset(args.data)
    result = fit_pbr(dataset, options, output=out, resume=resume_mode(args),
                     progress=not args.no_progress)
    info = result.info
    if args.json:
        print(json.dumps(info, indent=1))
        return 0
    what = ", ".join(f"{label} {info[key]:.4g}" for key, label in SUMMARY_LABELS.items()
                     if key in info)
    print(f"{out}: {args.bsdf} maps fitted in {info['seconds']:.1f} s ({what}); held-out "
          f"relative RMSE {info['heldout_rel_rmse']:.4f}")
    print(f"  render with stock Mitsuba: {out / 'scene.xml'} (the material alone: "
          f"{out / 'material.xml'})")
    return 0
