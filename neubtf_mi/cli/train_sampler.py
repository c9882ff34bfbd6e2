"""``neubtf train-sampler MATERIAL.npz -o OUT.npz``: add a learned sampler to a material.

The BTF is frozen and is its own target, so no dataset is needed
(:mod:`neubtf_mi.train.sampler_fit`). ``neubtf train --sampler`` runs the same
phase right after training the BTF.

The trained sampler is kept only where it pays: where it renders a standard
scene (:mod:`neubtf_mi.evaluate.sampler_gain`: a tiled plane under a sky
gradient, alone and with a small lamp) at lower error than cosine sampling in
the same CPU time, in both. Otherwise the output has no sampler (renders sample
the cosine) and the command prints the numbers; ``--force`` attaches it anyway.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from ..model.importance_sampler import SamplerConfig
from ..train.sampler_fit import SamplerOptions
from . import resume_mode, weights_output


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
    g.add_argument(f"--{prefix}force", dest="sampler_force", action="store_true",
                   help="attach the sampler even where it does not pay in image space (by "
                        "default it is attached only if it renders the standard scene, sky "
                        "alone and sky with a lamp, at lower error in equal CPU time than "
                        "cosine sampling in both)")


def sampler_settings(args, seed: int) -> tuple[SamplerOptions, SamplerConfig]:
    """The training options and the sampler configuration of the arguments."""
    opts = SamplerOptions(steps=args.sampler_steps, batch_size=args.sampler_batch,
                          lr=args.sampler_lr, seed=seed)
    cfg = SamplerConfig(bins=args.sampler_bins, bands=args.sampler_bands,
                        hidden=args.sampler_hidden, cosine_share=args.cosine_share, seed=seed)
    return opts, cfg


def image_gate(force: bool):
    """The gate of :func:`~neubtf_mi.train.sampler_fit.fit_sampler`: measure the trained
    sampler's gain in image space (:mod:`neubtf_mi.evaluate.sampler_gain`, at its
    ``DEFAULT_SETTINGS``); keep it where it pays in both scenes, or with ``force``."""
    from ..evaluate import sampler_gain

    def gate(model):
        s = sampler_gain.DEFAULT_SETTINGS
        print(f"measuring the sampler's gain in image space (stock path, wavefront, "
              f"{s.resolution}^2, {s.spp} spp x {s.seeds} seeds, reference {s.reference_spp} "
              "spp)", file=sys.stderr)
        record = sampler_gain.measure(model, s)
        record["pays"] = sampler_gain.pays(record)
        record["forced"] = bool(force and not record["pays"])
        return record["pays"] or force, record
    return gate


def add_arguments(parser) -> None:
    parser.add_argument("material", help="trained weights file (.npz); it is not modified "
                                         "unless it is also the output")
    parser.add_argument("-o", "--output", required=True,
                        help="weights file to write: the same BTF plus the sampler where it pays "
                             "(.npz); may be MATERIAL itself")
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

    src = Path(args.material)
    out = weights_output(args.output, args.overwrite,
                         continues=Path(args.output).resolve() == src.resolve(),
                         hint=" (or name MATERIAL itself to add the sampler in place)")
    model = weights.load(src)
    in_place = out.resolve() == src.resolve()
    if model.sampler is not None:
        print(f"{src}: replacing its sampler (removing it if the new one does not pay)"
              if in_place else
              f"{src} has a sampler; {out} gets a new one ({src} is left as it is)",
              file=sys.stderr)
    opts, cfg = sampler_settings(args, args.seed)
    resume = resume_mode(args)
    return report(fit_sampler(model, opts, cfg, output=out, resume=resume,
                              checkpoint_every=args.checkpoint_every,
                              progress=not args.no_progress,
                              gate=image_gate(args.sampler_force)), out, args.json)


def report(result, out, as_json: bool) -> int:
    """Print what the sampler phase wrote to ``out``: the sampler's training, and its
    gain in image space with whether it was attached."""
    from ..evaluate.sampler_gain import describe
    attached = "sampler" in result.info
    rec = result.info["sampler" if attached else "sampler_refused"]
    if as_json:
        print(json.dumps(rec, indent=1))
        return 0
    rv = rec["relative_variance"]
    print(f"{out}: sampler trained in {rec['seconds']:.1f} s "
          f"({rec['steps_per_s']:.1f} steps/s); relative variance of f/pdf: cosine "
          f"{rv['cosine']:.3g}, learned {rv['learned']:.3g} "
          f"({rv['cosine'] / max(rv['learned'], 1e-30):.2f}x fewer samples for the same "
          f"error)")
    gain = rec.get("image_gain")
    if gain is None:
        return 0
    losing = [name for name, m in gain["scenes"].items() if m["gain"] < 1.0]
    if not attached:
        print(f"{out}: written WITHOUT the sampler (renders sample the cosine): it does not "
              f"pay in image space in {' and '.join(losing)} (gain = efficiency learned / "
              "cosine at equal CPU time, < 1); --force attaches it anyway")
    elif losing:
        print(f"{out}: sampler attached (forced), though it does not pay in "
              f"{' and '.join(losing)}")
    else:
        print(f"{out}: sampler attached: it pays in image space in both scenes (gain = "
              "efficiency learned / cosine at equal CPU time, >= 1)")
    print("\n".join(describe(gain)))
    return 0
