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
material (the cost of more materials under the default mode; ``--each-material``
adds the strips all of each of the other four, so that the five can also be set
against the mean of the five alone). ``--frozen`` adds a third mode: the symbolic
render under ``dr.freeze``, recorded at its first call and replayed without tracing
(``neubtf_path`` as ``wavefront="false"``: Dr.Jit records symbolic renders only). A
last table sets ``neubtf_path`` (footprint lod) against stock ``path``, both wavefront.

``--minimal`` times a 40-32-32-3 ReLU ``drjit.nn`` MLP on 65,536 queries
straight, inside a symbolic ``dr.while_loop``, inside a symbolic ``dr.switch``
and an evaluated one, with the weights in a buffer and as literals
(``neubtf_mi.model.mlp``, "literal weights"); then the literal MLP in a
symbolic call with one target and a share of its 16-lane packets active: as it
is, under a symbolic ``dr.if_stmt``, and as a loop of at most one iteration
(``neubtf_mi.render.active_packets``); and how often stock ``path`` has a Python
BSDF's methods traced per symbolic render (twice: Dr.Jit records the path loop
again to drop its loop-invariant state).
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


def scenes(res: int, spp: int, each_material: bool = False) -> dict:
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
    } | ({f"strips, all {m}": (lambda m=m: mi.load_dict(plane_scene(
        [neubtf(m) for _ in FIVE], res, spp))) for m in FIVE[1:]} if each_material else {})


def cpu_seconds(fn, repeats: int) -> list[float]:
    out = []
    for _ in range(repeats):
        t = time.process_time()
        fn()
        out.append(time.process_time() - t)
    return out


def medians_in_turn(runs: dict, repeats: int) -> dict:
    """key -> median CPU s of ``runs[key]()``: one warm-up each (compiling, and Dr.Jit's
    kernel cache), then ``repeats`` rounds in which every run takes its turn, so that a
    ratio of two of them compares renders made side by side on a shared machine."""
    for fn in runs.values():
        fn()
    times = {k: [] for k in runs}
    for _ in range(repeats):
        for k, fn in runs.items():
            times[k] += cpu_seconds(fn, 1)
    return {k: statistics.median(v) for k, v in times.items()}


def run_scenes(args) -> None:
    import drjit as dr
    import mitsuba as mi

    from neubtf_mi.render.driver import render
    integrators = {name: mi.load_dict({"type": name, "max_depth": args.max_depth})
                   for name in args.integrators}
    modes = MODES + (("frozen",) if args.frozen else ())
    # dr.freeze records symbolic renders only (Dr.Jit 1.5 fails to record an evaluated
    # loop, stock path with a stock diffuse plane included): neubtf_path, wavefront
    # inside by default, is frozen as its symbolic self
    symbolic_self = {"neubtf_path": mi.load_dict({"type": "neubtf_path", "wavefront": False,
                                                  "max_depth": args.max_depth})}
    print(f"{args.res}² px, {args.spp} spp, max depth {args.max_depth}; CPU seconds of a warm "
          f"render (median of {args.repeats}), each mode against wavefront\n")
    print("| scene | integrator | threads | " + " | ".join(f"{m} s" for m in modes) + " | "
          + " | ".join(f"{m} / wavefront" for m in modes[1:]) + " |")
    print("|---|---|---|" + "---|" * (2 * len(modes) - 1))

    def renderer(scene, integrator, frozen_integrator=None):
        frozen = dr.freeze(lambda scene, integrator, seed: mi.render(
            scene, integrator=integrator, spp=args.spp, seed=seed))

        def one(mode):
            if mode == "frozen":
                # an opaque seed: a literal one would be part of the recording's key
                # (a new seed, a new recording)
                img = frozen(scene, frozen_integrator or integrator, dr.opaque(mi.UInt32, 1))
            else:
                img, _ = render(scene, spp=args.spp, mode=mode, seed=1, integrator=integrator)
            dr.eval(img)
            dr.sync_thread()
        return one

    cost = {}           # (scene, integrator, threads) -> {mode: CPU s}
    for threads in args.threads:
        dr.set_thread_count(threads)
        for scene_name, load in scenes(args.res, args.spp, args.each_material).items():
            if args.scenes and scene_name not in args.scenes:
                continue
            scene = load()      # the last one goes as `one` is rebound: one alive per render
            for name, integrator in integrators.items():
                if name == "neubtf_path" and scene_name in STOCK:
                    continue          # a stock BSDF: neubtf_path is stock path there
                one = renderer(scene, integrator, symbolic_self.get(name))
                t = medians_in_turn({m: (lambda m=m: one(m)) for m in modes}, args.repeats)
                cost[(scene_name, name, threads)] = t
                w = t["wavefront"]
                print(f"| {scene_name} | {name} | {threads} | "
                      + " | ".join(f"{t[m]:.3f}" for m in modes) + " | "
                      + " | ".join(f"{t[m] / w:.2f}" for m in modes[1:]) + " |", flush=True)
    for threads in args.threads:
        worst = max(c["symbolic"] / c["wavefront"] for (sc, _, t), c in cost.items()
                    if t == threads and sc not in STOCK)
        print(f"\n{threads} thread(s): the worst symbolic / wavefront over the neural scenes: "
              f"{worst:.2f}")
    five_against_one(cost, modes)
    neubtf_path_against_path(args, integrators, renderer)


MODES = ("wavefront", "symbolic")


def five_against_one(cost: dict, modes: tuple) -> None:
    """The strips of five materials against the strips of one (``bumps``) and, with
    ``--each-material``, against the mean of the strips all of each of the five alone,
    from the main table's rows.

    Not rendered in turn: a symbolic render traces every ``neubtf`` instance alive in
    the process (docs/rendering.md), so the scenes are loaded one at a time; and
    loading the five materials a second time compiles their kernel again (the one
    material's kernel comes from the cache), so rounds of reloads would time
    compilation."""
    five, one = "strips, five materials", "strips, one material"
    keys = sorted({(n, t) for sc, n, t in cost if sc == five and (one, n, t) in cost},
                  key=lambda k: (k[1], k[0]))
    if not keys:
        return
    names = " / ".join(modes)
    print(f"\nFive materials against one on the same strips, CPU s ratios {names} "
          "(rows of the table above)\n")
    print("| integrator | threads | five / one (`bumps`) | five / mean of each alone |")
    print("|---|---|---|---|")
    for n, t in keys:
        f, o = cost[(five, n, t)], cost[(one, n, t)]
        alone = [cost[k] for m in FIVE
                 if (k := (one if m == FIVE[0] else f"strips, all {m}", n, t)) in cost]
        mean = "–"
        if len(alone) == len(FIVE):
            mean = " / ".join(f"{f[m] / statistics.fmean(a[m] for a in alone):.2f}"
                              for m in modes)
        print(f"| {n} | {t} | {' / '.join(f'{f[m] / o[m]:.2f}' for m in modes)} | {mean} |")


def neubtf_path_against_path(args, integrators: dict, renderer) -> None:
    """``neubtf_path`` (footprint lod) against stock ``path``, both wavefront, in turn."""
    import drjit as dr
    if not {"path", "neubtf_path"} <= set(integrators):
        return
    print("\n`neubtf_path` (footprint lod) against stock `path`, both wavefront, rendered in "
          "turn\n")
    print("| scene | threads | path s | neubtf_path s | neubtf_path / path |")
    print("|---|---|---|---|---|")
    for threads in args.threads:
        dr.set_thread_count(threads)
        for scene_name, load in scenes(args.res, args.spp).items():
            if scene_name in STOCK or scene_name.startswith("strips") or (
                    args.scenes and scene_name not in args.scenes):
                continue
            scene = load()
            t = medians_in_turn({n: (lambda n=n: renderer(scene, integrators[n])("wavefront"))
                                 for n in ("path", "neubtf_path")}, args.repeats)
            print(f"| {scene_name} | {threads} | {t['path']:.3f} | {t['neubtf_path']:.3f} | "
                  f"{t['neubtf_path'] / t['path']:.2f} |", flush=True)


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
    literals = mlp.literal_layers(layers)
    x = [dr.arange(mi.Float, n) * (1e-6 * (i + 1)) for i in range(40)]
    dr.eval(x)

    def buffer(xs):
        y = list(net(nn.CoopVec(*xs)))
        return y[0] + y[1] + y[2]

    def literal(xs):
        y = mlp._literal_forward(literals, acts, xs)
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
    recordings_per_render()


def recordings_per_render() -> None:
    """How often a Python BSDF's methods are traced per symbolic render of stock ``path``."""
    import drjit as dr
    import mitsuba as mi
    calls = {}

    class CountingDiffuse(mi.BSDF):
        """A diffuse BSDF that counts its ``eval_pdf`` and ``sample`` traces."""

        def __init__(self, props):
            super().__init__(props)
            self.m_flags = mi.BSDFFlags.DiffuseReflection | mi.BSDFFlags.FrontSide
            self.m_components = [self.m_flags]

        def sample(self, ctx, si, s1, s2, active=True):
            calls["sample"] = calls.get("sample", 0) + 1
            bs = dr.zeros(mi.BSDFSample3f)
            bs.wo = mi.warp.square_to_cosine_hemisphere(s2)
            bs.pdf = mi.warp.square_to_cosine_hemisphere_pdf(bs.wo)
            bs.eta, bs.sampled_type = 1.0, +mi.BSDFFlags.DiffuseReflection
            return bs, mi.Color3f(0.5)

        def eval(self, ctx, si, wo, active=True):
            return mi.Color3f(0.5 / dr.pi) * dr.maximum(mi.Frame3f.cos_theta(wo), 0)

        def pdf(self, ctx, si, wo, active=True):
            return mi.warp.square_to_cosine_hemisphere_pdf(wo)

        def eval_pdf(self, ctx, si, wo, active=True):
            calls["eval_pdf"] = calls.get("eval_pdf", 0) + 1
            return self.eval(ctx, si, wo, active), self.pdf(ctx, si, wo, active)

        def to_string(self):
            return "CountingDiffuse"

    mi.register_bsdf("bench_counting_diffuse", CountingDiffuse)
    scene = mi.load_dict(plane_scene([{"type": "bench_counting_diffuse"}], 16, 1))
    integrator = mi.load_dict({"type": "path", "max_depth": 3})
    print("\na Python diffuse BSDF under stock `path`, plain `mi.render` (symbolic): "
          "its methods traced per warm render\n")
    print("| `OptimizeLoops` | `eval_pdf` | `sample` |")
    print("|---|---|---|")
    dr.eval(mi.render(scene, integrator=integrator))
    for optimize in (True, False):
        calls.clear()
        with dr.scoped_set_flag(dr.JitFlag.OptimizeLoops, optimize):
            dr.eval(mi.render(scene, integrator=integrator))
        print(f"| {'on' if optimize else 'off'} | {calls.get('eval_pdf', 0)} | "
              f"{calls.get('sample', 0)} |")
    print("\n(Dr.Jit's log at `Debug`: `re-recording loop \"unnamed\" to eliminate 2/38 "
          "redundant loop state variables`, 1/38 with `OptimizeLoops` off: the path loop "
          "has loop-invariant state, one variable of it of size 1, which Dr.Jit drops "
          "and then traces the loop again; drjit-core `src/loop.cpp`.)")


def main(argv=None):
    p = _common.parser(__doc__, "bench_symbolic.md")
    _common.add_render_timing(p)
    p.add_argument("--integrators", nargs="+", default=["path", "prb", "volpath", "neubtf_path"],
                   help="integrators to compare (default path prb volpath neubtf_path)")
    p.add_argument("--scenes", nargs="+", default=None, metavar="NAME",
                   help="only these scenes (names as in the table)")
    p.add_argument("--each-material", action="store_true",
                   help="also the strips all of each of the other four shipped materials "
                        "(five against the mean of each alone)")
    p.add_argument("--frozen", action="store_true",
                   help="also the symbolic render under dr.freeze (recorded once, then "
                        "replayed without tracing)")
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
