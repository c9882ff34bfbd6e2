"""``neubtf train-sampler MATERIAL.npz -o OUT.npz``: add a learned sampler to a material.

The BTF is frozen and is its own target, so no dataset is needed
(:mod:`neubtf_mi.train.sampler_fit`). ``neubtf train --sampler`` runs the same
phase right after training the BTF.

The trained sampler is kept only where it pays: where it renders a standard
scene (:mod:`neubtf_mi.evaluate.sampler_gain`: a tiled plane under a sky
gradient, alone and with a small lamp) at lower error than cosine sampling in
the same CPU time, in both. Otherwise the output has no sampler (renders sample
the cosine) and the command prints the numbers; ``--set sampler.force=true``
attaches it anyway. The sampler's size and budget are the recipe's ``sampler``
section (``--set sampler.bins=8``), the recipe the material records unless
``--recipe`` names another.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from . import add_loop_arguments, resume_mode, weights_output
from .recipe_options import RECIPE_HELP, add_recipe_arguments, material_recipe, recipe_from_args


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
    add_recipe_arguments(parser, default=None, config="", steps="sampler.steps",
                         recipe_help=f"the recipe whose sampler section is trained: {RECIPE_HELP} "
                                     "(default: the one MATERIAL records, else default)")
    add_loop_arguments(parser, every=100, evaluation="variance-gain measurements")


def run(args) -> int:
    from ..model import weights

    src = Path(args.material)
    out = weights_output(args.output, args.overwrite,
                         continues=Path(args.output).resolve() == src.resolve(),
                         hint=" (or name MATERIAL itself to add the sampler in place)")
    model = weights.load(src)
    recipe = recipe_from_args(args, material_recipe(model, src, args.recipe),
                              steps_key="sampler.steps", changes={"sampler.train": True})
    in_place = out.resolve() == src.resolve()
    if model.sampler is not None:
        print(f"{src}: replacing its sampler (removing it if the new one does not pay)"
              if in_place else
              f"{src} has a sampler; {out} gets a new one ({src} is left as it is)",
              file=sys.stderr)
    return train_sampler_phase(args, model, recipe, resume_mode(args), output=out)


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
              "cosine at equal CPU time, < 1); --set sampler.force=true attaches it anyway")
    elif losing:
        print(f"{out}: sampler attached (forced), though it does not pay in "
              f"{' and '.join(losing)}")
    else:
        print(f"{out}: sampler attached: it pays in image space in both scenes (gain = "
              "efficiency learned / cosine at equal CPU time, >= 1)")
    print("\n".join(describe(gain)))
    return 0


def train_sampler_phase(args, model, recipe, resume, info=None, output=None) -> int:
    """The importance sampler of ``model`` as ``recipe.sampler`` says, written to
    ``output`` (default ``--output``) where it pays (``neubtf train --sampler`` and
    ``neubtf train-sampler``)."""
    from ..train.sampler_fit import fit_sampler
    output = args.output if output is None else output
    info = {**(info if info is not None else getattr(model, "info", None) or {}),
            "recipe": recipe.to_dict()}
    seed = recipe.train.seed
    opts, scfg = recipe.sampler.options(seed), recipe.sampler.config(seed)
    print(f"training the sampler ({scfg.shape}; {opts.steps} steps of {opts.batch_size} BTF "
          "evaluations)", file=sys.stderr)
    return report(fit_sampler(model, opts, scfg, output=output, resume=resume,
                              eval_every=args.every, checkpoint_every=args.every,
                              progress=not args.no_progress,
                              info=info, gate=image_gate(recipe.sampler.force)),
                  output, args.json)
