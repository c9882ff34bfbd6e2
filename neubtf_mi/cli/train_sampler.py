"""``neubtf train-sampler MATERIAL.npz -o OUT.npz``: add a learned sampler to a material.

The BTF is frozen and is its own target, so no dataset is needed
(:mod:`neubtf_mi.train.sampler_fit`). ``neubtf train --sampler`` runs the same
phase right after training the BTF.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from ..model.importance_sampler import SamplerConfig
from ..train.sampler_fit import SamplerOptions


def add_sampler_arguments(parser, prefix: str = "") -> None:
    """The sampler's size and budget (``prefix`` = ``sampler-`` inside ``neubtf train``)."""
    c, o = SamplerConfig(), SamplerOptions()
    g = parser.add_argument_group("learned sampler (N x N bins on the cosine-warped square, "
                                  "each a row's probability times a column's)")
    g.add_argument(f"--{prefix}bins", dest="sampler_bins", type=int, default=c.bins,
                   help="N, for N x N bins")
    g.add_argument(f"--{prefix}bands", dest="sampler_bands", type=int, default=c.bands,
                   help="bands of rows, each with its own column probabilities (it must "
                        "divide N; the network has (1 + bands) N outputs)")
    g.add_argument(f"--{prefix}steps", dest="sampler_steps", type=int, default=o.steps,
                   help="Adam steps of the sampler")
    g.add_argument(f"--{prefix}batch", dest="sampler_batch", type=int, default=o.batch_size,
                   help="BTF evaluations per sampler step, one per bin: batch / N^2 queries")
    g.add_argument(f"--{prefix}lr", dest="sampler_lr", type=float, default=o.lr,
                   help="peak learning rate (cosine decay)")
    g.add_argument(f"--{prefix}hidden", dest="sampler_hidden", type=int, default=c.hidden,
                   help="sampler MLP hidden width")
    g.add_argument("--cosine-share", type=float, default=c.cosine_share,
                   help="fixed share of plain cosine sampling (bounds the sample weight by "
                        "pi rho / share)")


def sampler_settings(args, seed: int) -> tuple[SamplerOptions, SamplerConfig]:
    """The training options and the sampler configuration of the arguments."""
    opts = SamplerOptions(steps=args.sampler_steps, batch_size=args.sampler_batch,
                          lr=args.sampler_lr, seed=seed)
    cfg = SamplerConfig(bins=args.sampler_bins, bands=args.sampler_bands,
                        hidden=args.sampler_hidden, cosine_share=args.cosine_share, seed=seed)
    return opts, cfg


def add_arguments(parser) -> None:
    parser.add_argument("material", help="trained weights file (.npz); it is not modified "
                                         "unless it is also the output")
    parser.add_argument("-o", "--output", required=True,
                        help="weights file to write: the same BTF plus the sampler (.npz); may "
                             "be MATERIAL itself")
    parser.add_argument("--overwrite", action="store_true",
                        help="replace an existing output other than MATERIAL")
    add_sampler_arguments(parser)
    parser.add_argument("--seed", type=int, default=0, help="seed of the initial weights and "
                                                            "batches")
    r = parser.add_mutually_exclusive_group()
    r.add_argument("--resume", action="store_true",
                   help="require the output's checkpoint (<stem>.sampler.ckpt.npz) and "
                        "continue it "
                        "(default: continue it automatically if it exists)")
    r.add_argument("--restart", action="store_true", help="ignore an existing checkpoint")
    parser.add_argument("--checkpoint-every", type=int, default=100,
                        help="steps between checkpoints")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument("--json", action="store_true", help="print the sampler's record as JSON")


def run(args) -> int:
    from ..model import weights
    from ..train.sampler_fit import fit_sampler

    out, src = Path(args.output), Path(args.material)
    if out.suffix != ".npz":
        raise ValueError(f"--output {out}: weights files end in .npz")
    if out.exists() and not args.overwrite and out.resolve() != src.resolve():
        raise FileExistsError(f"--output {out}: already exists; pass --overwrite to replace "
                              "it (or name MATERIAL itself to add the sampler in place)")
    model = weights.load(src)
    if model.sampler is not None:
        print(f"{src}: replacing its sampler" if out.resolve() == src.resolve() else
              f"{src} has a sampler; {out} gets a new one ({src} is left as it is)",
              file=sys.stderr)
    opts, cfg = sampler_settings(args, args.seed)
    resume = True if args.resume else False if args.restart else "auto"
    return report(fit_sampler(model, opts, cfg, output=out, resume=resume,
                              checkpoint_every=args.checkpoint_every,
                              progress=not args.no_progress), out, args.json)


def report(result, out, as_json: bool) -> int:
    rec = result.info["sampler"]
    if as_json:
        print(json.dumps(rec, indent=1))
    else:
        rv = rec["relative_variance"]
        print(f"{out}: sampler trained in {rec['seconds']:.1f} s "
              f"({rec['steps_per_s']:.1f} steps/s); relative variance of f/pdf: cosine "
              f"{rv['cosine']:.3g}, learned {rv['learned']:.3g} "
              f"({rv['cosine'] / max(rv['learned'], 1e-30):.2f}x fewer samples for the same "
              f"error)")
    return 0
