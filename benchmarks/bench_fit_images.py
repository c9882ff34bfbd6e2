"""What one step of fitting a material to images costs, against a forward render.

    python benchmarks/bench_fit_images.py [--threads 1 2] [--res 128] [--spp 16]

The table goes to ``docs/results/bench_fit_images.md`` (``--result``).

A plane of the shipped ``bumps`` seen at 45 degrees, ``--res`` pixels square,
under a sun alone and under a sun and a sky (a constant environment, which
BSDF samples reach). For each scene and thread count it prints the CPU seconds
(``time.process_time``: all threads' CPU time) of:

* the forward render the step is compared with: ``mi.render`` of the scene
  under ``neubtf_path`` (wavefront) at ``--spp``;
* one step of :class:`~neubtf_mi.render.fit_images.ImageFit` at ``--spp``
  (the render, the loss, the backward and the Adam step): under
  ``neubtf_path`` as ``neubtf fit-images`` runs it (the samples traced once,
  two halves crossed), under ``neubtf_path`` through ``mi.render`` (an image,
  then the gradient render: what any Mitsuba AD integrator does), and under
  Mitsuba's ``prb`` (``--prb-repeats`` steps: tens of seconds each);

each the median of ``--repeats`` interleaved runs after the compiling runs
(one render, two steps), and each step's ratio to the forward render.

No symbolic forward render is timed here: a symbolic call traces every
``neubtf`` BSDF alive in the process, so each step's new weights in the other
scenes would recompile it (docs/rendering.md).
"""

from __future__ import annotations

import gc
import statistics
import sys
import time

import _common

ROOT = _common.ROOT
BUMPS = ROOT / "scenes" / "materials" / "bumps.npz"
SCENES = ("sun", "sun + sky")


def scene_dict(lights: str, res: int, integrator: dict) -> dict:
    import mitsuba as mi
    scene = {"type": "scene", "integrator": integrator,
             "sensor": {"type": "perspective", "fov": 40,
                        "to_world": mi.ScalarTransform4f().look_at(
                            origin=[0, -1.6, 1.6], target=[0, 0, 0], up=[0, 0, 1]),
                        "film": {"type": "hdrfilm", "width": res, "height": res,
                                 "rfilter": {"type": "box"}, "pixel_format": "rgb"}},
             "plane": {"type": "rectangle", "bsdf": {"type": "neubtf", "weights": str(BUMPS)}},
             "sun": {"type": "directional", "direction": [0.4, 0.3, -1.0],
                     "irradiance": {"type": "rgb", "value": 3.0}}}
    if "sky" in lights:
        scene["sky"] = {"type": "constant", "radiance": {"type": "rgb", "value": 0.5}}
    return scene


def main(argv=None) -> int:
    p = _common.parser(__doc__, "bench_fit_images.md")
    _common.add_render_timing(p)
    p.add_argument("--prb-repeats", type=int, default=1,
                   help="timed prb steps per scene and thread count (0: none; default 1)")
    args = p.parse_args(argv)

    import drjit as dr
    import mitsuba as mi
    import numpy as np
    from neubtf_mi.variant import ensure_variant
    ensure_variant()
    import neubtf_mi  # noqa: F401  (registers the plugins)
    from neubtf_mi.model.weights import load
    from neubtf_mi.render.fit_images import ImageFit, Target
    from neubtf_mi.train.options import FitOptions

    def cpu(fn) -> float:
        t = time.process_time()
        fn()
        dr.eval()           # whatever the call left scheduled (Adam's state) is its cost
        dr.sync_thread()
        return time.process_time() - t

    with _common.recorded(args, argv):
        print(f"plane of bumps, {args.res}^2, {args.spp} spp, max depth {args.max_depth}; "
              "CPU s (all threads), medians; ratio: step / neubtf_path forward\n")
        print("| scene | threads | forward neubtf_path "
              "| step, neubtf fit-images | ratio | step via mi.render | ratio "
              "| step, prb | ratio |")
        print("|---|---|---|---|---|---|---|---|---|")
        for lights in SCENES:
            for threads in args.threads:
                dr.set_thread_count(threads)
                forward = mi.load_dict(scene_dict(lights, args.res,
                                                  {"type": "neubtf_path",
                                                   "max_depth": args.max_depth}))

                def render():
                    dr.eval(mi.render(forward, spp=args.spp, seed=1))

                fits = {}
                for label, integrator in (("crossed", "neubtf_path"),
                                          ("mi.render", "neubtf_path"), ("prb", "prb")):
                    if label == "prb" and not args.prb_repeats:
                        continue
                    sc = mi.load_dict(scene_dict(lights, args.res, {"type": integrator}))
                    model = load(BUMPS)
                    target = np.full((args.res, args.res, 3), 0.2, np.float32)
                    fit = ImageFit(model, [Target(sc, target)],
                                   FitOptions(spp=args.spp, integrator=integrator,
                                              max_depth=args.max_depth))
                    if label == "mi.render":
                        fit.crossed = lambda i: False
                    assert fit.crossed(0) == (label == "crossed")
                    fits[label] = fit

                def step(label):
                    fit, k = fits[label], [0]

                    def run():
                        k[0] += 1
                        dr.eval(fit.step(k[0]))
                    return run
                runs = {"fwd": render, **{label: step(label) for label in fits}}
                times = {key: [] for key in runs}
                for key, fn in runs.items():
                    cpu(fn)                                # compile
                    if key in fits:
                        cpu(fn)              # Adam's second step compiles kernels of its own
                for r in range(args.repeats):
                    for key, fn in runs.items():
                        if key == "prb" and r >= args.prb_repeats:
                            continue
                        times[key].append(cpu(fn))
                med = {key: statistics.median(v) for key, v in times.items() if v}

                def cell(key):
                    if key not in med:
                        return "–", "–"
                    return f"{med[key]:.2f}", f"{med[key] / med['fwd']:.2f}"
                c, m, b = cell("crossed"), cell("mi.render"), cell("prb")
                del fits, runs, forward
                gc.collect()          # no BSDF of this round alive in the next one
                print(f"| {lights} | {threads} | {med['fwd']:.2f} "
                      f"| {c[0]} | **{c[1]}** | {m[0]} | {m[1]} | {b[0]} | {b[1]} |",
                      flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
