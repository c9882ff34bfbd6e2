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

from ..train.options import FIT_CHOICES, IMAGE_LOSSES, FitOptions
from . import add_loop_arguments, resume_mode, weights_output


def add_arguments(parser) -> None:
    d = FitOptions()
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
    g = parser.add_argument_group("budget and optimiser")
    g.add_argument("--steps", type=int, default=d.steps, help="Adam steps")
    g.add_argument("--lr", type=float, default=d.lr, help="peak learning rate (cosine decay)")
    g.add_argument("--lr-final", type=float, default=d.lr_final,
                   help="final learning rate as a fraction of --lr")
    g.add_argument("--spp", type=int, default=d.spp, help="samples per pixel of each render")
    g.add_argument("--max-paths", type=int, default=d.max_paths,
                   help="camera paths per render pass: a render of more is split into "
                        "passes (bounds memory)")
    g.add_argument("--images-per-step", type=int, default=d.images_per_step,
                   help="images rendered per step, drawn at random")
    g.add_argument("--fit", choices=tuple(FIT_CHOICES), default=d.fit,
                   help="parameters to optimise: all, only the neural textures (pyramids) "
                        "or only the MLPs")
    g.add_argument("--loss", choices=IMAGE_LOSSES, default=d.loss,
                   help="poster = MAE + 10 MSE on linear radiance; mse = 10 MSE alone")
    g.add_argument("--integrator", default=d.integrator,
                   help="differentiable integrator the fit renders with: neubtf_path "
                        "(default: wavefront, footprint level of detail; faster), a "
                        "Mitsuba AD integrator (prb, prb_projective, direct_projective, ...), "
                        "or 'scene': the scene's own")
    g.add_argument("--max-depth", type=int, default=d.max_depth,
                   help="its max_depth (2: direct light only; -1: unbounded)")
    g.add_argument("--seed", type=int, default=d.seed, help="seed of the renders and image "
                                                            "draws")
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
    options = FitOptions(steps=args.steps, lr=args.lr, lr_final=args.lr_final, spp=args.spp,
                         max_paths=args.max_paths, images_per_step=args.images_per_step,
                         loss=args.loss, fit=args.fit, integrator=args.integrator,
                         max_depth=args.max_depth, seed=args.seed)
    model = weights.load(args.material)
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
                        progress=not args.no_progress)
    record = result.info["image_fit"]
    if args.json:
        print(json.dumps(record, indent=1))
        return 0
    print(f"{out}: fitted in {record['seconds']:.1f} s ({record['steps_per_s']:.2f} steps/s); "
          f"image loss ({options.loss}, every image at a fixed seed) {record['image_loss']:.4g}")
    return 0
