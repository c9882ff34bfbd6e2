"""Fit a material to renders of its micro-geometry, and measure it on views it never saw.

    python examples/fit_to_images.py [--materials rocks-plastic-0.2,bricks-diffuse]
    python examples/fit_to_images.py --quick          # a smoke test: about a minute

For each material (named as in the fidelity suite, ``neubtf_mi/jobs/fidelity.py``):

1. generate a *sparse* dataset of it (``--pairs`` direction pairs, 16 by default,
   each an image of every texel; level 0 only) and train a start material on it
   (configuration 4, ``--train-steps``);
2. render its micro-geometry (stock Mitsuba path-tracing the displaced mesh,
   ``neubtf_mi.evaluate.validate``) with 8 perspective cameras under 4 point lights
   (each image holds a range of view and light directions): the images the fit
   sees; and with 3 other cameras under 2 other lights, between them: the
   held-out images;
3. fit the start to the 32 images (``neubtf_mi.render.fit_images``, under
   ``neubtf_path``: what ``neubtf fit-images`` runs);
4. print, before and after the fit, the relative RMSE against the micro-geometry
   (RMSE / mean of the reference, over the image) on the fit's images and on the
   held-out ones, the reference's own noise there (a
   second seed), and the held-out gain in dB, ``20 log10(before / after)``.

The table goes to ``--out``/fit_to_images.md. Everything is cached under ``--out``:
a rerun reuses the datasets, start materials and reference renders.
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import shlex
import sys
import time
from pathlib import Path

import numpy as np

import neubtf_mi
from neubtf_mi.cli import positive_int

#: (theta, phi) in degrees of the cameras and point lights (seen from the patch's
#: centre): the fit's, and the held-out ones, between them
FIT_VIEWS = [(t, p) for t in (20.0, 50.0) for p in (0.0, 90.0, 180.0, 270.0)]
FIT_LIGHTS = [(30.0, 45.0), (30.0, 225.0), (60.0, 135.0), (60.0, 315.0)]
HELD_VIEWS = [(35.0, 45.0), (35.0, 225.0), (10.0, 135.0)]
HELD_LIGHTS = [(45.0, 90.0), (45.0, 270.0)]


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--materials", default="rocks-plastic-0.2,bricks-diffuse",
                   help="fidelity-suite materials, comma-separated")
    p.add_argument("--resolution", type=positive_int, default=32, help="texels per side")
    p.add_argument("--pairs", type=positive_int, default=16,
                   help="direction pairs of the sparse dataset (default 16)")
    p.add_argument("--train-steps", type=positive_int, default=1500,
                   help="training steps of the start material")
    p.add_argument("--res", type=positive_int, default=64, help="image pixels per side")
    p.add_argument("--ref-spp", type=positive_int, default=256,
                   help="samples per pixel of the micro-geometry renders and the evaluation")
    p.add_argument("--fit-steps", type=positive_int, default=300, help="image-fit steps")
    p.add_argument("--fit-spp", type=positive_int, default=4, help="samples per pixel a step")
    p.add_argument("--images-per-step", type=positive_int, default=4)
    p.add_argument("--lr", type=float, default=1e-3,
                   help="the fit's learning rate (default 1e-3; a start trained on more "
                        "pairs keeps more with less: 5e-4 for 64, docs/inverse_rendering.md)")
    p.add_argument("--fit", default="all", choices=("all", "pyramids", "mlps"),
                   help="what the fit optimises (neubtf fit-images --fit)")
    p.add_argument("--loss", default="mse", choices=("mse", "poster"), help="the fit's loss")
    p.add_argument("--threads", type=positive_int, default=None,
                   help="Dr.Jit worker threads (default: all cores)")
    p.add_argument("--out", type=Path, default=Path("out/fit_to_images"), help="work folder")
    p.add_argument("--quick", action="store_true",
                   help="a smoke test: 16 texels, 16 pairs, 32 pixels, short budgets")
    args = p.parse_args(argv)
    if args.quick:
        args.resolution, args.pairs, args.train_steps, args.res = 16, 16, 100, 32
        args.ref_spp, args.fit_steps = 32, 20

    neubtf_mi.set_variant()
    import drjit as dr
    if args.threads is not None:
        dr.set_thread_count(args.threads)
    from neubtf_mi.jobs.fidelity import MATERIALS, SuiteOptions, generate_material
    from neubtf_mi.train.recipe import DataRecipe
    from neubtf_mi.model.weights import load
    from neubtf_mi.render.fit_images import Target, fit_images
    from neubtf_mi.train.options import FitOptions
    from neubtf_mi.train.trainer import train

    known = {m.name: m for m in MATERIALS}
    rows = []
    for name in args.materials.split(","):
        if name not in known:
            p.error(f"--materials: unknown material {name!r} (known: {', '.join(known)})")
        material, out = known[name], args.out / name
        # 1. the sparse dataset and the start material
        data = out / f"data-{args.resolution}px-{args.pairs}pairs"
        if not (data / "meta.json").is_file():
            generate_material(material, data, SuiteOptions(resolution=args.resolution),
                              DataRecipe(directions=args.pairs, per_texel=False), progress=True)
        start = out / f"start-{args.train_steps}.npz"
        if not start.is_file():
            train(data, 4, steps=args.train_steps, output=start, progress=True)
        # 2. the micro-geometry's images
        views = {"fit": list(itertools.product(FIT_VIEWS, FIT_LIGHTS)),
                 "held-out": list(itertools.product(HELD_VIEWS, HELD_LIGHTS))}
        refs = {kind: [reference(data, v, l, args, out) for v, l in pairs]
                for kind, pairs in views.items()}
        # 3. the fit
        fitted = out / (f"fitted-{args.res}px-{args.fit_steps}-{args.fit}-{args.loss}"
                        f"-lr{args.lr:g}-{args.images_per_step}x{args.fit_spp}.npz")
        model = load(start)
        opts = FitOptions(steps=args.fit_steps, spp=args.fit_spp, lr=args.lr, loss=args.loss,
                          fit=args.fit,
                          images_per_step=args.images_per_step,
                          max_depth=2 + refs["fit"][0]["bounces"])
        t0 = time.perf_counter()
        if not fitted.is_file():
            targets = [Target(neural(start, data, r), r["image"], name=f"view {v} light {l}")
                       for r, (v, l) in zip(refs["fit"], views["fit"])]
            fit_images(model, targets, opts, output=fitted, progress=True, eval_every=100)
        seconds = time.perf_counter() - t0
        # 4. the errors, before and after
        row = {"material": name, "fit_seconds": round(seconds, 1)}
        for kind in views:
            floor = [rel_rmse(r["seed2"], r["image"], r["mask"]) for r in refs[kind]]
            row[kind] = {"floor": float(np.mean(floor))}
            for label, weights in (("before", start), ("after", fitted)):
                errs = [rel_rmse(render_neural(weights, data, r, opts.max_depth),
                                 r["image"], r["mask"]) for r in refs[kind]]
                row[kind][label] = float(np.mean(errs))
                row[kind][label + "_worst"] = float(np.max(errs))
        held = row["held-out"]
        row["gain_db"] = 20 * math.log10(held["before"] / held["after"])
        rows.append(row)
        print(json.dumps(row))
    table = markdown(rows, args)
    print(table)
    args.out.mkdir(parents=True, exist_ok=True)
    from neubtf_mi.atomic import atomic_write_text
    atomic_write_text(args.out / "fit_to_images.md", table)


#: camera and point-light distances from the patch's centre, in patch widths
CAMERA_DISTANCE, LIGHT_DISTANCE = 1.75, 1.25


def sensor_and_lights(view, light, args, tiles: int) -> tuple[dict, dict]:
    """A perspective camera at ``view`` and a point light at ``light`` (theta, phi),
    both looking at the centre of the ``tiles x tiles`` patch: across the image the
    view and light directions change by tens of degrees, as under a light stage.
    The field of view keeps 90 % of the patch in view; the light gives irradiance 1
    at the centre, facing it."""
    import mitsuba as mi
    from neubtf_mi.evaluate.validate import direction
    centre = np.array([tiles / 2, tiles / 2, 0.0])
    d, l = CAMERA_DISTANCE * tiles, LIGHT_DISTANCE * tiles
    wo = direction(*view)
    half = 0.45 * tiles * math.cos(math.radians(view[0]))
    up = [0, 1, 0] if abs(wo[1]) < 0.9 else [-1, 0, 0]
    sensor = {"type": "perspective", "fov": 2 * math.degrees(math.atan(half / d)),
              "to_world": mi.ScalarTransform4f().look_at(origin=(centre + d * wo).tolist(),
                                                         target=centre.tolist(), up=up),
              "film": {"type": "hdrfilm", "width": args.res, "height": args.res,
                       "rfilter": {"type": "box"}, "pixel_format": "rgb"},
              "sampler": {"type": "independent", "sample_count": args.ref_spp}}
    lamp = {"lamp": {"type": "point", "position": (centre + l * direction(*light)).tolist(),
                     "intensity": {"type": "rgb", "value": [l * l] * 3}}}
    return sensor, lamp


def reference(data, view, light, args, out: Path) -> dict:
    """The micro-geometry at ``view``, ``light``: two seeds (the second: the noise
    floor), kept in ``out``/references."""
    from neubtf_mi.atomic import atomic_savez, read_npz
    from neubtf_mi.data.geometry import MicroGeometry
    from neubtf_mi.evaluate.validate import Setup, reference_scene, render_image
    setup = Setup(resolution=args.res, downsample=1, spp=args.ref_spp)
    geometry = MicroGeometry.from_dataset(data)
    bounces = int(geometry.meta.get("effects", {}).get("interreflections", 0))
    sensor, lights = sensor_and_lights(view, light, args, setup.tiles)
    path = out / "references" / (f"{args.res}px-{args.ref_spp}spp-view{view[0]:g}-{view[1]:g}"
                                 f"-light{light[0]:g}-{light[1]:g}.npz")
    if path.is_file():
        images = read_npz(path)
    else:
        scene = reference_scene(geometry, setup, bounces, sensor, lights)
        images = {"reference": render_image(scene, setup, 1, "symbolic"),
                  "seed2": render_image(scene, setup, 2, "symbolic")}
        path.parent.mkdir(parents=True, exist_ok=True)
        atomic_savez(path, images)
    return {"setup": setup, "bounces": bounces, "sensor": sensor, "lights": lights,
            "image": images["reference"].astype(np.float32), "seed2": images["seed2"],
            "mask": np.ones(images["reference"].shape[:2], bool)}


def neural(weights, data, ref: dict):
    from neubtf_mi.data.geometry import MicroGeometry
    from neubtf_mi.evaluate.validate import neural_scene
    return neural_scene(weights, ref["setup"], ref["bounces"],
                        MicroGeometry.from_dataset(data).height.shape, ref["sensor"],
                        ref["lights"])


def render_neural(weights, data, ref: dict, max_depth: int) -> np.ndarray:
    """The material on the smooth plane under ``neubtf_path``, at the reference's
    camera, light and spp (another seed)."""
    import mitsuba as mi
    integrator = mi.load_dict({"type": "neubtf_path", "max_depth": max_depth})
    return np.asarray(mi.render(neural(weights, data, ref), integrator=integrator,
                                spp=ref["setup"].spp, seed=91), np.float64)


def rel_rmse(a, ref, mask) -> float:
    a, ref = np.asarray(a, np.float64)[mask], np.asarray(ref, np.float64)[mask]
    return float(np.sqrt(np.mean((a - ref) ** 2)) / ref.mean())


def markdown(rows, args) -> str:
    command = shlex.join(["python", "examples/fit_to_images.py"] + sys.argv[1:])
    lines = [f"$ {command}", "", f"Fit to images: start trained on {args.pairs} pairs ({args.train_steps} steps, "
             f"{args.resolution}² texels); {len(FIT_VIEWS)} views × {len(FIT_LIGHTS)} lights "
             f"fitted ({args.fit_steps} steps, {args.fit_spp} spp, {args.images_per_step} "
             f"images a step, lr {args.lr}, fit {args.fit}, loss {args.loss}); held out: {len(HELD_VIEWS)} views × "
             f"{len(HELD_LIGHTS)} lights. {args.res}² images, {args.ref_spp} spp. Relative RMSE "
             "(mean over the images; worst in brackets).", "",
             "| material | fit images: before | after | floor | held out: before | after "
             "| floor | held-out gain | fit time |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        f, h = r["fit"], r["held-out"]
        lines.append(
            f"| {r['material']} | {f['before']:.3f} ({f['before_worst']:.3f}) "
            f"| {f['after']:.3f} ({f['after_worst']:.3f}) | {f['floor']:.3f} "
            f"| {h['before']:.3f} ({h['before_worst']:.3f}) "
            f"| {h['after']:.3f} ({h['after_worst']:.3f}) | {h['floor']:.3f} "
            f"| **{r['gain_db']:+.1f} dB** | {r['fit_seconds']:.0f} s |")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    main()
