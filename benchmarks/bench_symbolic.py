"""Mitsuba's default (symbolic) mode against wavefront, integrator by integrator.

    python benchmarks/bench_symbolic.py [--threads 1 2] [--res 128] [--spp 16]
    python benchmarks/bench_symbolic.py --minimal      # the Dr.Jit cause, without neubtf

The table goes to ``docs/results/bench_symbolic.md`` (``--result``).

A user writes ``<integrator type="path"/>`` (or ``prb``, ``volpath``), loads
the scene and calls ``mi.render(scene)``: Dr.Jit then records the integrator's
loop and the BSDF dispatch symbolically, one megakernel. Wavefront is the
same render with ``SymbolicLoops`` and ``SymbolicCalls`` off. For each scene,
integrator and thread count this prints the CPU seconds of a warm render in
both modes (``time.process_time``: all threads' CPU time, less sensitive to a
loaded machine than the wall clock) and their ratio, medians of ``--repeats``
interleaved renders after one compiling render of each. Scenes: the preview
(``scenes/preview.xml``), the far plane (``scenes/far_plane.xml``: a grazing
view that reads many levels), a plane of ``bumps`` under a constant environment,
the same plane of stock ``diffuse`` and ``roughplastic`` (controls), and a
plane of five shipped materials in strips against the same strips all of one
material (the cost of more materials under the default mode). A last table
sets ``neubtf_path`` (footprint lod) against stock ``path``, both wavefront.

``--minimal`` times a 40-32-32-3 ReLU ``drjit.nn`` MLP on 65,536 queries
straight, inside a symbolic ``dr.while_loop``, inside a symbolic ``dr.switch``
and an evaluated one, with the weights in a buffer and as literals
(``neubtf_mi.model.mlp``, "literal weights"); then the literal MLP in a
symbolic call with one target and a share of its 16-lane packets active: as it
is, under a symbolic ``dr.if_stmt``, and as a loop of at most one iteration
(``neubtf_mi.render.active_packets``).
"""

from __future__ import annotations

import statistics
import sys
import time

import _common

ROOT = _common.ROOT
MATERIALS = ROOT / "scenes" / "materials"
FIVE = ("bumps", "bricks", "grooves", "leather", "weave")
STOCK = ("plane, diffuse", "plane, roughplastic")     # the controls: no neural material


def plane_scene(bsdfs: list[dict], res: int, spp: int) -> dict:
    """A square of ``len(bsdfs)`` strips (each its own BSDF) seen at 45 degrees, lit by
    a constant environment."""
    import mitsuba as mi
    n = len(bsdfs)
    scene = {"type": "scene",
             "sensor": {"type": "perspective", "fov": 40,
                        "to_world": mi.ScalarTransform4f().look_at(
                            origin=[0, -2.6, 2.6], target=[0, 0, 0], up=[0, 0, 1]),
                        "sampler": {"type": "independent", "sample_count": spp},
                        "film": {"type": "hdrfilm", "width": res, "height": res,
                                 "rfilter": {"type": "box"}}},
             "env": {"type": "constant", "radiance": {"type": "rgb", "value": [1, 1, 1]}}}
    for k, bsdf in enumerate(bsdfs):
        x = -1 + (2 * k + 1) / n
        scene[f"strip{k}"] = {"type": "rectangle", "bsdf": bsdf,
                              "to_world": mi.ScalarTransform4f().translate([x, 0, 0])
                              .scale([1 / n, 1, 1])}
    return scene


def neubtf(name: str, tiles: float = 4) -> dict:
    import mitsuba as mi
    return {"type": "neubtf", "weights": str(MATERIALS / f"{name}.npz"),
            "to_uv": mi.ScalarTransform4f().scale([tiles, tiles, 1])}


def scenes(res: int, spp: int) -> dict:
    """name -> a function that loads the scene (loaded inside each thread setting)."""
    import mitsuba as mi

    import neubtf_mi
    return {
        "preview": lambda: neubtf_mi.load_file(str(ROOT / "scenes/preview.xml"),
                                               res=str(res), spp=str(spp)),
        "far plane": lambda: neubtf_mi.load_file(str(ROOT / "scenes/far_plane.xml"),
                                                 spp=str(spp)),
        "plane, bumps": lambda: mi.load_dict(plane_scene([neubtf("bumps")], res, spp)),
        "plane, diffuse": lambda: mi.load_dict(plane_scene(
            [{"type": "diffuse", "reflectance": {"type": "rgb", "value": 0.5}}], res, spp)),
        "plane, roughplastic": lambda: mi.load_dict(plane_scene(
            [{"type": "roughplastic", "alpha": 0.2}], res, spp)),
        "strips, one material": lambda: mi.load_dict(plane_scene(
            [neubtf("bumps") for _ in FIVE], res, spp)),
        "strips, five materials": lambda: mi.load_dict(plane_scene(
            [neubtf(m) for m in FIVE], res, spp)),
    }


def cpu_seconds(fn, repeats: int) -> list[float]:
    out = []
    for _ in range(repeats):
        t = time.process_time()
        fn()
        out.append(time.process_time() - t)
    return out


def run_scenes(args) -> None:
    import drjit as dr
    import mitsuba as mi

    from neubtf_mi.render.driver import render
    integrators = {name: mi.load_dict({"type": name, "max_depth": args.max_depth})
                   for name in args.integrators}
    print(f"{args.res}² px, {args.spp} spp, max depth {args.max_depth}; CPU seconds of a warm "
          f"render (median of {args.repeats}), symbolic / wavefront\n")
    print("| scene | integrator | threads | wavefront s | symbolic s | symbolic / wavefront |")
    print("|---|---|---|---|---|---|")
    ratios, wavefront = {}, {}
    for threads in args.threads:
        dr.set_thread_count(threads)
        for scene_name, load in scenes(args.res, args.spp).items():
            if args.scenes and scene_name not in args.scenes:
                continue
            scene = load()
            for name, integrator in integrators.items():
                if name == "neubtf_path" and scene_name in STOCK:
                    continue          # a stock BSDF: neubtf_path is stock path there

                def one(mode, integrator=integrator, scene=scene):
                    img, _ = render(scene, spp=args.spp, mode=mode, seed=1, integrator=integrator)
                    dr.eval(img)
                    dr.sync_thread()
                for mode in ("wavefront", "symbolic"):
                    one(mode)                       # compile (and Dr.Jit's kernel cache)
                times = {"wavefront": [], "symbolic": []}
                for _ in range(args.repeats):       # interleaved
                    for mode in times:
                        times[mode] += cpu_seconds(lambda: one(mode), 1)
                w, s = (statistics.median(times[m]) for m in ("wavefront", "symbolic"))
                ratios[(scene_name, name, threads)] = s / w
                wavefront[(scene_name, name, threads)] = w
                print(f"| {scene_name} | {name} | {threads} | {w:.3f} | {s:.3f} | {s / w:.2f} |",
                      flush=True)
    for threads in args.threads:
        worst = max(r for (sc, _, t), r in ratios.items() if t == threads and sc not in STOCK)
        print(f"\n{threads} thread(s): the worst symbolic / wavefront over the neural scenes: "
              f"{worst:.2f}")
    pairs = sorted({(sc, t) for sc, n, t in wavefront if n == "neubtf_path"
                    and (sc, "path", t) in wavefront}, key=lambda k: (k[1], k[0]))
    if pairs:
        print("\n`neubtf_path` (footprint lod) against stock `path`, both wavefront\n")
        print("| scene | threads | path s | neubtf_path s | neubtf_path / path |")
        print("|---|---|---|---|---|")
        for sc, t in pairs:
            p_, n_ = wavefront[(sc, "path", t)], wavefront[(sc, "neubtf_path", t)]
            print(f"| {sc} | {t} | {p_:.3f} | {n_:.3f} | {n_ / p_:.2f} |")


def run_minimal(args) -> None:
    """The causes, without neubtf: a drjit.nn MLP inside a symbolic call, and a
    call's work in packets with no active lane."""
    import drjit as dr
    import drjit.nn as nn
    import mitsuba as mi
    import numpy as np

    from neubtf_mi.model import mlp
    dr.set_thread_count(args.threads[0])
    n = 1 << 16
    structure = mlp.mlp_structure(40, 32, 2, 3, "relu")
    layers = mlp.init_layers(40, 32, 2, 3, "relu", 30.0, np.random.default_rng(0))
    net = mlp.pack_layers(structure, layers)
    acts = [layer for layer in net.layers if not isinstance(layer, nn.Linear)]
    x = [dr.arange(mi.Float, n) * (1e-6 * (i + 1)) for i in range(40)]
    dr.eval(x)

    def buffer(xs):
        y = list(net(nn.CoopVec(*xs)))
        return y[0] + y[1] + y[2]

    def literal(xs):
        y = mlp._literal_forward(layers, acts, xs)
        return y[0] + y[1] + y[2]

    def straight(f):
        return lambda: f(x)

    def loop(f):
        def run():
            def body(i, acc):
                return i + 1, acc + f(x)
            return dr.while_loop((mi.UInt32(0), mi.Float(0)), lambda i, acc: i < 1, body)[1]
        return run

    def call(f, symbolic):
        def run():
            with dr.scoped_set_flag(dr.JitFlag.SymbolicCalls, symbolic):
                return dr.switch(dr.zeros(mi.UInt32, n), [f, lambda xs: xs[0]], x)
        return run

    cases = {"straight": straight, "symbolic loop": loop,
             "symbolic call": lambda f: call(f, True), "evaluated call": lambda f: call(f, False)}
    print(f"a 40-32-32-3 ReLU MLP on {n:,} queries, {args.threads[0]} thread(s), CPU seconds "
          f"(median of {args.repeats}, after a compiling run)\n")
    print("| where | weights in a buffer | weights as literals |")
    print("|---|---|---|")
    for where, wrap in cases.items():
        row = []
        for f in (buffer, literal):
            fn = wrap(f)

            def timed(fn=fn):
                dr.eval(fn())
                dr.sync_thread()
            timed()
            row.append(statistics.median(cpu_seconds(timed, args.repeats)))
        print(f"| {where} | {row[0]:.4f} | {row[1]:.4f} |", flush=True)

    # Packets with no active lane: the same literal MLP in a symbolic call with
    # one target, whole 16-lane packets switched off (render/active_packets.py).
    from neubtf_mi.render import active_packets

    def masked(share, how):
        on = (dr.arange(mi.UInt32, n) // 16) % 4 < round(4 * share)
        # an evaluated index, as a BSDF pointer is (a literal one is folded)
        index = mi.UInt32(np.zeros(n, dtype=np.uint32))
        dr.eval(on)

        def target(xs, active=True):
            zero = dr.zeros(mi.Float, dr.width(xs))    # inside the call: its own width
            if how == "dr.if_stmt":
                return dr.if_stmt((), active, lambda: (literal(xs),), lambda: (zero,))[0]
            if how == "one-iteration loop":
                return active_packets.where_active(lambda: literal(xs), active, zero)
            return literal(xs)

        def run():
            return dr.switch(index, [target], x, active=on)
        return run

    hows = ("plain", "dr.if_stmt", "one-iteration loop")
    print(f"\nthe same MLP (literal weights) in a symbolic call with one target, a share of "
          f"the 16-lane packets active, CPU seconds\n")
    print("| active packets | " + " | ".join(hows) + " |")
    print("|---|" + "---|" * len(hows))
    for share in (0.25, 1.0):
        row = []
        for how in hows:
            fn = masked(share, how)

            def timed(fn=fn):
                dr.eval(fn())
                dr.sync_thread()
            timed()
            row.append(statistics.median(cpu_seconds(timed, args.repeats)))
        print(f"| {share:.0%} | " + " | ".join(f"{t:.4f}" for t in row) + " |", flush=True)


def main(argv=None):
    p = _common.parser(__doc__, "bench_symbolic.md")
    _common.add_render_timing(p)
    p.add_argument("--integrators", nargs="+", default=["path", "prb", "volpath", "neubtf_path"],
                   help="integrators to compare (default path prb volpath neubtf_path)")
    p.add_argument("--scenes", nargs="+", default=None, metavar="NAME",
                   help="only these scenes (names as in the table)")
    p.add_argument("--minimal", action="store_true",
                   help="time the Dr.Jit cause without neubtf instead of the scenes")
    args = p.parse_args(argv)
    if args.minimal and args.result.endswith("bench_symbolic.md"):
        args.result = args.result.replace("bench_symbolic.md", "bench_symbolic_minimal.md")
    with _common.recorded(args, argv):
        import neubtf_mi
        neubtf_mi.set_variant("llvm_ad_rgb")
        (run_minimal if args.minimal else run_scenes)(args)
    return 0


if __name__ == "__main__":
    sys.exit(main())
