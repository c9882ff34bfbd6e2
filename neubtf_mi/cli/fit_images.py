"""``neubtf fit-images SCENE.xml IMAGE.exr [SCENE.xml IMAGE.exr ...] --material IN.npz -o OUT.npz``.

Fits a material to images through differentiable rendering
(:mod:`neubtf_mi.render.fit_images`; ``neubtf_path`` by default, with its
footprint level of detail; ``--integrator`` takes Mitsuba's own, e.g.
``prb``): each scene (its first sensor, its lights,
a surface with a ``neubtf`` BSDF; other objects allowed) comes with the image
its sensor should see. The scenes' ``neubtf`` BSDF renders the ``--material``
being fitted (whatever its ``weights`` names, that file must load and have
the same configuration, e.g. ``--material`` itself). Images are linear RGB
(EXR, HDR, PFM); an sRGB PNG/JPEG needs ``--srgb``; with ``--alpha-mask`` the
pixels of alpha 0 do not count. The output has no learned
sampler: one trained for the material before the fit no longer matches it
(``neubtf train-sampler`` trains one for the fitted material).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from ..train.options import FIT_CHOICES, IMAGE_LOSSES
from . import add_loop_arguments, resume_mode, weights_output
from .recipe_options import RECIPE_HELP, add_recipe_arguments, material_recipe, recipe_from_args


def add_arguments(parser) -> None:
    parser.add_argument("pairs", nargs="+", metavar="SCENE.xml IMAGE",
                        help="scenes, each followed by its target image (linear EXR/HDR/PFM; "
                             "PNG/JPEG with --srgb), as many pairs as there are views")
    parser.add_argument("--material", required=True,
                        help="weights file to start from (.npz): a trained material or a "
                             "fresh one of any configuration")
    parser.add_argument("-o", "--output", required=True, help="weights file to write (.npz)")
    parser.add_argument("--overwrite", action="store_true",
                        help="replace an existing output (a run that continues the "
                             "output's own checkpoint needs no --overwrite)")
    parser.add_argument("--bsdf-id", default=None,
                        help="the neubtf BSDF to fit where a scene has several: its id, or "
                             "its mi.traverse prefix (e.g. plane.bsdf)")
    parser.add_argument("--srgb", action="store_true",
                        help="the PNG/JPEG images are sRGB-encoded: decode them to linear "
                             "radiance (without it they are refused)")
    parser.add_argument("--alpha-mask", action="store_true",
                        help="each image's alpha channel is its mask: pixels of alpha 0 do "
                             "not count in the loss")
    add_recipe_arguments(parser, default=None, config="", steps="image_fit.steps",
                         recipe_help=f"the recipe whose image_fit section fits: {RECIPE_HELP} "
                                     "(default: the one MATERIAL records, else default); --set "
                                     "image_fit.KEY=VALUE for lr, lr_final, spp, max_paths, "
                                     "images_per_step, loss (" + "/".join(IMAGE_LOSSES) +
                                     "), fit (" + "/".join(FIT_CHOICES) + "), integrator, "
                                     "max_depth, hinge_queries, seed")
    add_loop_arguments(parser, every=50, evaluation="image-loss measurements over every image")


def scene_image_pairs(words: list[str]) -> list[tuple[Path, Path]]:
    """``SCENE IMAGE SCENE IMAGE ...`` as pairs; one-line errors for a wrong count or order."""
    if len(words) % 2:
        raise ValueError(f"expected SCENE.xml IMAGE pairs, got {len(words)} paths (an odd "
                         "number)")
    pairs = [(Path(words[i]), Path(words[i + 1])) for i in range(0, len(words), 2)]
    for scene, image in pairs:
        if scene.suffix.lower() != ".xml":
            raise ValueError(f"{scene}: expected a scene (.xml) before each image")
        if not scene.is_file():
            raise FileNotFoundError(f"{scene}: no such scene file")
    return pairs


def run(args) -> int:
    from ..model import weights
    from ..render.fit_images import Target, choose_bsdf, fit_images, load_target_image
    from ..render.xml import load_file
    from ..train.checkpoint import checkpoint_path

    resume = resume_mode(args)
    out = weights_output(args.output, args.overwrite,
                         continues=bool(resume) and checkpoint_path(Path(args.output)).is_file())
    pairs = scene_image_pairs(args.pairs)
    model = weights.load(args.material)
    recipe = recipe_from_args(args, material_recipe(model, args.material, args.recipe),
                              steps_key="image_fit.steps")
    options = recipe.image_fit
    targets = []
    for scene_path, image_path in pairs:
        image, alpha = load_target_image(image_path, args.srgb)
        mask = None
        if args.alpha_mask:
            if alpha is None:
                raise ValueError(f"{image_path}: --alpha-mask, but the image has no alpha "
                                 "channel")
            mask = alpha > 0
        scene = load_file(scene_path)
        targets.append(Target(scene, image, mask, name=str(image_path),
                              bsdf=choose_bsdf(scene, str(scene_path), args.bsdf_id)))
        targets[-1].check()
    print(f"fitting {args.material} ({options.fit}) to {len(targets)} image(s): "
          f"{options.steps} steps of {min(options.images_per_step, len(targets))} render(s) "
          f"at {options.spp} spp", file=sys.stderr)
    if model.sampler is not None:
        print(f"{args.material} has a learned sampler: {out} is written without it (it was "
              "trained for the material before the fit and no longer matches it; retrain one "
              f"with `neubtf train-sampler {out} -o {out}`)", file=sys.stderr)
    result = fit_images(model, targets, options, output=out, resume=resume,
                        eval_every=args.every, checkpoint_every=args.every,
                        progress=not args.no_progress,
                        info={**(model.info or {}), "recipe": recipe.to_dict()})
    record = result.info["image_fit"]
    if args.json:
        print(json.dumps(record, indent=1))
        return 0
    print(f"{out}: fitted in {record['seconds']:.1f} s ({record['steps_per_s']:.2f} steps/s); "
          f"image loss ({options.loss}, every image at a fixed seed) {record['image_loss']:.4g}")
    return 0
