"""``neubtf train DATA -o material.npz [--recipe R] [--config N] [--steps N] [--set K=V]``."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from . import add_loop_arguments, resume_mode, weights_output
from .recipe_options import BUILTIN_NAMES, add_recipe_arguments, recipe_from_args
from .train_sampler import train_sampler_phase


def add_arguments(parser) -> None:
    parser.description = (
        "Train a neural BTF on a dataset. What is trained is a recipe (model, training, "
        f"importance sampler): a built-in one ({BUILTIN_NAMES}), a .toml file, or the recipe a "
        "weights file records; --config, --steps and --set change it. The output records "
        "the recipe, so `neubtf train DATA --recipe OUT.npz -o AGAIN.npz` trains it again.")
    parser.add_argument("data", help="dataset directory (neubtf generate / convert-ubo)")
    parser.add_argument("-o", "--output", required=True, help="weights file to write (.npz)")
    parser.add_argument("--overwrite", action="store_true",
                        help="replace an existing output (continuing its own checkpoint "
                             "needs none)")
    add_recipe_arguments(parser)
    parser.add_argument("--sampler", action="store_true", default=None,
                        help="then train a learned importance sampler with the BTF frozen "
                             "(sampler.train; `neubtf train-sampler`)")
    add_loop_arguments(parser, every=100, evaluation="held-out PSNR measurements")


def run(args) -> int:
    from ..data import load_dataset
    from ..model import config_name
    from ..model import weights
    from ..train.trainer import train

    recipe = recipe_from_args(args, changes={"sampler.train": True} if args.sampler else None)
    resume = resume_mode(args)
    weights_output(args.output, args.overwrite,
                   continues=bool(resume) and _continues(args.output, recipe))
    dataset = load_dataset(args.data)
    cfg = recipe.model_config(dataset)
    opts = recipe.options(cfg)
    print(f"training recipe {recipe.name}: {config_name(cfg)} ({cfg.pyramid_mode}/"
          f"{cfg.activation}, {cfg.channels} ch x {cfg.levels} levels from {cfg.resolution}^2, "
          f"MLP {cfg.depth}x{cfg.hidden}, parallax={cfg.parallax}) on {dataset.path}: "
          f"{opts.steps} steps of {opts.batch_size} queries, loss {opts.loss}", file=sys.stderr)
    if recipe.sampler.train and resume and _sampler_phase_pending(args.output):
        return train_sampler_phase(args, weights.load(args.output), recipe, resume)
    result = train(dataset, recipe, output=args.output, resume=resume,
                   eval_every=args.every, checkpoint_every=args.every,
                   progress=not args.no_progress)
    info = result.info
    if args.json:
        print(json.dumps(info, indent=1))
    else:
        print(f"{args.output}: PSNR {info['psnr_linear']:.2f} dB linear, "
              f"{info['psnr_srgb']:.2f} dB sRGB ({info['eval_split']} split), "
              f"{result.model.megabytes:.3f} MB, {info['seconds']:.1f} s")
    rc = 0
    if recipe.sampler.train:
        rc = train_sampler_phase(args, result.model, recipe, resume, info=result.info)
    if rc == 0 and not args.json:
        out = Path(args.output)
        print(f"look at it in a browser: neubtf view {out} -o {out.with_suffix('.html')}",
              file=sys.stderr)
    return rc


def _sampler_phase_pending(output) -> bool:
    """The BTF phase finished (``output`` written) and the sampler's was interrupted."""
    from ..train.sampler_fit import sampler_checkpoint_path
    return Path(output).is_file() and sampler_checkpoint_path(output).is_file()


def _continues(output, recipe) -> bool:
    """Whether this run continues an interrupted run of the same output (its checkpoint,
    or with a sampler phase its sampler's), which then writes the output."""
    from ..train.checkpoint import checkpoint_path
    return (checkpoint_path(output).is_file()
            or (recipe.sampler.train and _sampler_phase_pending(output)))
