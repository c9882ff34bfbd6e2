"""Render speed of the preview scene: neubtf vs. diffuse, per execution mode.

    python benchmarks/bench_render.py [--res 256] [--spp 16] [--baked]
    python benchmarks/bench_render.py --materials a.npz b.npz    # two materials, one run

(in ``$NEUBTF_VARIANT``, ``llvm_ad_rgb`` when unset; the table goes to
``docs/results/bench_render.md``, ``--result``)

Prints, for the ``wavefront`` and ``symbolic`` modes, the render time with the
neural material divided by the time with Mitsuba's ``diffuse`` BSDF, and divided
by (diffuse + the network evaluated alone on as many queries), all measured in
this run. ``--baked`` adds the third way a Python BSDF can run: the MLP weights baked
into the kernel as literal constants (a hand-unrolled decoder; not
differentiable, recompiled for every weight set). It is measured here only, to
document the choice; the product does not use it.
"""

from __future__ import annotations

import sys
from pathlib import Path

import _common


def baked_decoder(model):
    """Replace the model's MLP calls by unrolled code with literal weights."""
    import drjit as dr
    from neubtf_mi.model import mlp as mlp_mod

    def make(module):
        layers = module.layers()
        act = module.cfg.activation
        omega = module.cfg.omega0

        def run(net, inputs):
            x = list(inputs)
            for j, (w, b) in enumerate(layers):
                y = []
                for o in range(w.shape[0]):
                    acc = float(b[o])
                    for i in range(w.shape[1]):
                        acc = dr.fma(x[i], float(w[o, i]), acc)
                    y.append(acc)
                if j < len(layers) - 1:
                    y = [dr.sin(omega * v) for v in y] if act == "sine" else \
                        [dr.maximum(v, 0.0) for v in y]
                x = y
            return x
        return run

    runners = {id(m.net): make(m) for m in model.modules().values()}
    original = mlp_mod.evaluate
    mlp_mod.evaluate = lambda net, inputs: runners[id(net)](net, inputs) \
        if id(net) in runners else original(net, inputs)
    return original


def main(argv=None):
    p = _common.parser(__doc__, "bench_render.md")
    p.add_argument("--scene", type=Path, default=_common.ROOT / "scenes/preview.xml",
                   help="scene to render (default scenes/preview.xml)")
    p.add_argument("--res", type=int, default=256, help="image width and height (default 256)")
    p.add_argument("--spp", type=int, default=16, help="samples per pixel (default 16)")
    p.add_argument("--repeats", type=int, default=3, help="timed renders per case (median)")
    p.add_argument("--baked", action="store_true", help="also time literal-baked weights")
    p.add_argument("--materials", type=Path, nargs="+", default=None, metavar="NPZ",
                   help="weights files put in the scene's $material one after the other, "
                        "each timed against its own diffuse baseline (default: the scene's)")
    args = p.parse_args(argv)

    import neubtf_mi
    variant = neubtf_mi.set_variant()   # $NEUBTF_VARIANT, else llvm_ad_rgb
    from neubtf_mi.evaluate.render_bench import bench_render, format_results, load_scene
    from neubtf_mi.timing import median_time
    from neubtf_mi.render.driver import render

    materials = [{}] if args.materials is None else [
        {"material": str(m.absolute())} for m in args.materials]
    runs = [bench_render(args.scene, spp=args.spp, repeats=args.repeats, res=str(args.res),
                         **material) for material in materials]
    r = runs[0]
    baked = None
    if args.baked:
        scene = load_scene(args.scene, res=str(args.res))
        from neubtf_mi.model import mlp as mlp_mod
        models = {id(s.bsdf().model): s.bsdf().model for s in scene.shapes()
                  if type(s.bsdf()).__name__ == "NeuBTF"}
        originals = [baked_decoder(m) for m in models.values()]
        baked = median_time(lambda: render(scene, spp=args.spp, mode="symbolic"), args.repeats)
        mlp_mod.evaluate = originals[0]
    with _common.recorded(args, argv):
        print(f"variant {variant}")
        for run in runs:
            print(format_results(run))
        if baked is not None:
            sym = r["modes"]["symbolic"]
            print(f"| baked literals (symbolic) | {baked:.3f} | {sym['diffuse_s']:.3f} | | | "
                  f"{baked / sym['diffuse_s']:.2f} | |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
