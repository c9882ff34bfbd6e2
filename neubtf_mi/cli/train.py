"""``neubtf train DATA --config 4 --steps N -o material.npz``."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from ..model.config import ANGULAR_INPUTS
from ..train.loss import LOSSES
from ..train.trainer import SCHEDULES, TrainOptions
from . import resume_mode, weights_output

CUSTOM = (("resolution", int, "neural texture texels per side (default: the dataset's)"),
          ("levels", int, "pyramid levels (default: down to 1x1)"),
          ("channels", int, "feature channels per texel (default: 7 interp, 4 cat)"),
          ("hidden", int, "MLP hidden width (default: 32)"),
          ("depth", int, "MLP hidden layers (default: 2)"))


def add_model_arguments(parser) -> None:
    """--config plus the custom-size options (shared with ``neubtf ablate``)."""
    g = parser.add_argument_group("model (a poster configuration, optionally resized)")
    g.add_argument("--config", default="4",
                   help="poster configuration: 1/neumip, 2/sin, 3/cat, 4/sincat")
    for name, tp, text in CUSTOM:
        g.add_argument(f"--{name}", type=tp, default=None, help=text)
    g.add_argument("--activation", choices=("relu", "sine"), default=None,
                   help="override the configuration's activation")
    g.add_argument("--sampling", choices=("interp", "cat"), default=None,
                   help="override the configuration's pyramid sampling")
    g.add_argument("--parallax", choices=("auto", "on", "off"), default="auto",
                   help="offset (parallax) module: auto = on iff the data has parallax")
    g.add_argument("--angular", choices=tuple(ANGULAR_INPUTS), default=None,
                   help="directions the MLPs see: xy = wi.xy, wo.xy (the poster, default); "
                        "xyz = the full vectors; half = xy plus the half vector's h.xy")
    g.add_argument("--shadow", action="store_true", default=None,
                   help="add the visibility module: rho times a light-only factor "
                        "sigmoid(MLP(own pyramid at uv', wi.xy)), for cast shadows "
                        "(docs/fidelity.md)")


def model_overrides(args) -> dict:
    out = {name: getattr(args, name) for name, _, _ in CUSTOM if getattr(args, name) is not None}
    for name in ("activation", "sampling", "angular", "shadow"):
        if getattr(args, name) is not None:
            out[name] = getattr(args, name)
    if args.parallax != "auto":
        out["parallax"] = args.parallax == "on"
    return out


def add_budget_arguments(parser) -> None:
    d = TrainOptions()
    g = parser.add_argument_group("budget and optimiser")
    g.add_argument("--steps", type=int, default=None, help=f"Adam steps (default {d.steps}; "
                   f"--full: {TrainOptions.full().steps})")
    g.add_argument("--batch", type=int, default=None, help=f"queries per step (default "
                   f"{d.batch_size}; --full: {TrainOptions.full().batch_size})")
    g.add_argument("--lr", type=float, default=None,
                   help="peak learning rate (default: 1e-3 for the sine configurations 2 "
                        "and 4, 3e-3 for the ReLU ones 1 and 3; --full: 1e-3)")
    g.add_argument("--schedule", choices=SCHEDULES, default=None,
                   help=f"learning-rate schedule (default {d.schedule})")
    g.add_argument("--lr-final", type=float, default=None,
                   help=f"final lr as a fraction of --lr for cosine/step (default {d.lr_final})")
    g.add_argument("--seed", type=int, default=0, help="seed of the initial weights and batches")
    g.add_argument("--uv", choices=("centre", "jitter"), default="centre",
                   help="uv of a sample: texel centre (how the data was rendered) or jittered")
    g.add_argument("--loss", choices=tuple(LOSSES), default=None,
                   help="training loss: mse = 10 MSE on linear RGB (default: it fits the "
                        "mean of noisy Monte Carlo targets, not their median; docs/fidelity.md); "
                        "poster = MAE + 10 MSE (the poster's and NeuMIP's, biased dark on "
                        "glossy data; neubtf ablate's); log = the poster's on sign(x) "
                        "log(1 + |x|) (HDR-aware); relative = MSE over the local radiance "
                        "(RawNeRF's; unbiased too); cosine = MSE of B / cos(light angle), "
                        "grazing lights weighed as much as the rest (unbiased)")
    g.add_argument("--blur-anneal", action="store_true",
                   help="blur-anneal the neural textures in the first half of training "
                        "(NeuMIP's trick; docs/training.md)")
    g.add_argument("--full", action="store_true",
                   help="the poster's budget: 15,000 steps of 4 x 512^2 queries (hours on a CPU)")


def options_from_args(args) -> TrainOptions:
    base = TrainOptions.full() if args.full else TrainOptions()
    changes = {k: v for k, v in (("steps", args.steps), ("batch_size", args.batch),
                                 ("lr", args.lr), ("schedule", args.schedule),
                                 ("lr_final", args.lr_final), ("loss", args.loss))
               if v is not None}
    import dataclasses
    return dataclasses.replace(base, seed=args.seed, uv_mode=args.uv,
                               blur_anneal=args.blur_anneal, **changes)


def add_loop_arguments(parser, every: int, evaluation: str) -> None:
    """The training loop's options (checkpoints, resumption, progress), for every
    command that runs it (``train``, ``fit-images``)."""
    g = parser.add_argument_group("checkpoints and progress")
    r = g.add_mutually_exclusive_group()
    r.add_argument("--resume", action="store_true",
                   help="require the output's checkpoint (<stem>.ckpt.npz) and continue it "
                        "(default: continue it automatically if it exists)")
    r.add_argument("--restart", action="store_true", help="ignore an existing checkpoint")
    g.add_argument("--checkpoint-every", type=int, default=every,
                   help="steps between checkpoints")
    g.add_argument("--eval-every", type=int, default=every, help=f"steps between {evaluation}")
    g.add_argument("--no-progress", action="store_true", help="no progress bar")
    g.add_argument("--json", action="store_true", help="print the run's record as JSON")


def add_arguments(parser) -> None:
    parser.add_argument("data", help="dataset directory (neubtf generate / convert-ubo)")
    parser.add_argument("-o", "--output", required=True, help="weights file to write (.npz)")
    parser.add_argument("--overwrite", action="store_true",
                        help="replace an existing output (a run that continues the "
                             "output's own checkpoint needs no --overwrite)")
    add_model_arguments(parser)
    add_budget_arguments(parser)
    add_loop_arguments(parser, every=100, evaluation="held-out PSNR measurements")
    parser.add_argument("--sampler", action="store_true",
                        help="then train a learned importance sampler with the BTF frozen (a "
                             "second phase, as `neubtf train-sampler`; the output carries both "
                             "where the sampler pays in image space)")
    from .train_sampler import add_sampler_arguments
    add_sampler_arguments(parser, prefix="sampler-")


def run(args) -> int:
    from ..data import load_dataset
    from ..model import config_name
    from ..model import weights
    from ..train.trainer import dataset_config, train

    resume = resume_mode(args)
    weights_output(args.output, args.overwrite, continues=bool(resume) and _continues(args))
    dataset = load_dataset(args.data)
    cfg = dataset_config(dataset, args.config, seed=args.seed, **model_overrides(args))
    opts = options_from_args(args)
    print(f"training {config_name(cfg)} ({cfg.sampling}/{cfg.activation}, {cfg.channels} ch x "
          f"{cfg.levels} levels from {cfg.resolution}^2, MLP {cfg.depth}x{cfg.hidden}, "
          f"parallax={cfg.parallax}) on {dataset.path}: {opts.steps} steps of "
          f"{opts.batch_size} queries", file=sys.stderr)
    if args.sampler and resume and _sampler_phase_pending(args.output):
        return _train_sampler(args, weights.load(args.output), resume)
    result = train(dataset, cfg, options=opts, output=args.output, resume=resume,
                   eval_every=args.eval_every, checkpoint_every=args.checkpoint_every,
                   progress=not args.no_progress)
    info = result.info
    if args.json:
        print(json.dumps(info, indent=1))
    else:
        print(f"{args.output}: PSNR {info['psnr_linear']:.2f} dB linear, "
              f"{info['psnr_srgb']:.2f} dB sRGB ({info['eval_split']} split), "
              f"{result.model.megabytes:.3f} MB, {info['seconds']:.1f} s")
    if args.sampler:
        return _train_sampler(args, result.model, resume, info=result.info)
    return 0


def _sampler_phase_pending(output) -> bool:
    """The BTF phase finished (``output`` written) and the sampler's was interrupted."""
    from ..train.sampler_fit import sampler_checkpoint_path
    return Path(output).is_file() and sampler_checkpoint_path(output).is_file()


def _continues(args) -> bool:
    """Whether this run continues an interrupted run of the same output (its checkpoint,
    or with ``--sampler`` its sampler phase's), which then writes the output."""
    from ..train.checkpoint import checkpoint_path
    return (checkpoint_path(args.output).is_file()
            or (args.sampler and _sampler_phase_pending(args.output)))


def _train_sampler(args, model, resume, info=None) -> int:
    """The second phase of ``--sampler``: the sampler of the BTF just trained."""
    from .train_sampler import image_gate, report, sampler_settings
    from ..train.sampler_fit import fit_sampler
    opts, scfg = sampler_settings(args, args.seed)
    print(f"training the sampler ({scfg.shape}; {opts.steps} steps of {opts.batch_size} BTF "
          "evaluations)", file=sys.stderr)
    return report(fit_sampler(model, opts, scfg, output=args.output, resume=resume,
                              checkpoint_every=args.checkpoint_every,
                              progress=not args.no_progress, info=info,
                              gate=image_gate(args.sampler_force)),
                  args.output, args.json)
