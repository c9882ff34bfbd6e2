"""Rendering: ``neubtf_path`` vs. stock ``path``, time and error, and ``mi.render`` speed.

    python benchmarks/bench_integrators.py [--truth-spp 256] [--spp 4 16 64]
                                           [--plot docs/results/render_accuracy_vs_time.png]

Both tables go to ``docs/results/bench_integrators.md`` (``--result``).

1. Speed of the ways to render the preview scene (``--res``, ``--speed-spp``),
   medians of ``--repeats`` after a compiling render, interleaved, as ratios to
   ``neubtf render`` with stock ``path`` (wavefront passes, constant lod), all
   measured in this run:
   ``mi.render(scene)`` on the shipped ``neubtf_path`` scene, ``neubtf render``
   of it, and plain ``mi.render`` with stock ``path`` (Dr.Jit's symbolic mode).
2. Accuracy against time: for the preview scene and the far plane
   (``scenes/far_plane.xml``), truth = stock ``path``, ``lod_mode=fixed``,
   ``lod=0``, at ``--truth-spp``; then ``path`` (constant lod 0) and
   ``neubtf_path`` (footprint lod) at each ``--spp``,
   both wavefront: seconds (of a render after a warm-up one at the same spp)
   and PSNR (linear RGB). ``--plot`` draws PSNR against seconds.
"""

from __future__ import annotations

import statistics
import sys
import time
from pathlib import Path

import _common

ROOT = _common.ROOT
FIXED_LOD0 = '<string name="lod_mode" value="fixed"/>'


def stock(xml: str) -> str:
    """The scene rendered by stock ``path`` with a constant lod 0."""
    if "$lod_mode" in xml:          # far_plane.xml: its own parameters
        return xml.replace('<default name="integrator" value="neubtf_path"/>',
                           '<default name="integrator" value="path"/>').replace(
            '<default name="lod_mode" value="footprint"/>', '<default name="lod_mode" value="fixed"/>')
    from neubtf_mi.render.xml import add_to_neubtf
    xml = xml.replace('<integrator type="neubtf_path">', '<integrator type="path">')
    return add_to_neubtf(xml, FIXED_LOD0)


def main(argv=None):
    p = _common.parser(__doc__, "bench_integrators.md")
    p.add_argument("--res", type=int, default=256, help="preview size of part 1 (default 256)")
    p.add_argument("--speed-spp", type=int, default=16, help="spp of part 1 (default 16)")
    p.add_argument("--repeats", type=int, default=3, help="timed renders per case (median)")
    p.add_argument("--truth-spp", type=int, default=256, help="spp of the truth (part 2)")
    p.add_argument("--spp", type=int, nargs="+", default=[4, 16, 64],
                   help="spp of the compared renders (part 2; default 4 16 64)")
    p.add_argument("--accuracy-res", type=int, default=128, help="preview size of part 2")
    p.add_argument("--plot", type=Path, default=None, help="also draw PSNR against seconds")
    p.add_argument("--skip-speed", action="store_true", help="skip part 1")
    p.add_argument("--skip-accuracy", action="store_true", help="skip part 2")
    args = p.parse_args(argv)
    with _common.recorded(args, argv):
        _run(args)
    return 0


def _run(args) -> None:
    """Print both parts' tables."""

    import neubtf_mi
    neubtf_mi.set_variant()
    import drjit as dr
    import mitsuba as mi
    import numpy as np

    from neubtf_mi.render.driver import render
    from neubtf_mi.render.xml import load_string, resolving_from
    from neubtf_mi.metrics import psnr_pair

    def load(path, text=None, **params):
        with resolving_from(path.parent):
            return load_string(text or path.read_text(), **params)

    preview = ROOT / "scenes/preview.xml"
    if not args.skip_speed:
        res = dict(res=str(args.res), spp=str(args.speed_spp))
        old = load(preview, stock(preview.read_text()), **res)
        new = load(preview, **res)
        path_sym = load(preview, stock(preview.read_text()), **res)

        def mi_render(scene):
            def run():
                dr.eval(mi.render(scene))
                dr.sync_thread()
            return run
        cases = {
            "neubtf render, path + constant lod": lambda: render(old),
            "mi.render, neubtf_path (footprint lod)": mi_render(new),
            "neubtf render, neubtf_path (footprint lod)": lambda: render(new),
            "mi.render, path + constant lod (symbolic)": mi_render(path_sym),
        }
        for fn in cases.values():
            fn()                                                     # compile
        times = {k: [] for k in cases}
        for _ in range(args.repeats):
            for k, fn in cases.items():
                t0 = time.perf_counter()
                fn()
                times[k].append(time.perf_counter() - t0)
        base = statistics.median(times[next(iter(cases))])
        print(f"preview.xml at {args.res}², {args.speed_spp} spp")
        print("| how | seconds | × neubtf render with path |\n|---|---|---|")
        for k in cases:
            t = statistics.median(times[k])
            print(f"| {k} | {t:.2f} | {t / base:.2f} |", flush=True)

    if args.skip_accuracy:
        return
    scenes = {"preview": (preview, dict(res=str(args.accuracy_res))),
              "far plane": (ROOT / "scenes/far_plane.xml", {})}
    records = []
    print("\n| scene | integrator | spp | seconds | PSNR linear (dB) | PSNR sRGB (dB) |"
          "\n|---|---|---|---|---|---|")
    for label, (path, params) in scenes.items():
        ref_scene = load(path, stock(path.read_text()), **params)
        truth = np.array(render(ref_scene, spp=args.truth_spp, seed=10_000)[0])
        for name, sc in (("path, lod 0", ref_scene), ("neubtf_path", load(path, **params))):
            for spp in args.spp:
                render(sc, spp=spp, seed=1)                           # compile, warm up
                img, seconds = render(sc, spp=spp, seed=spp)
                q = psnr_pair(np.array(img), truth)
                records.append({"scene": label, "integrator": name, "spp": spp,
                                "seconds": seconds, **q})
                print(f"| {label} | {name} | {spp} | {seconds:.2f} | {q['psnr_linear']:.2f} | "
                      f"{q['psnr_srgb']:.2f} |", flush=True)
    if args.plot:
        plot(records, args.plot, args.truth_spp)


def plot(records, path, truth_spp):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from neubtf_mi.atomic import atomic_savefig
    scenes = sorted({r["scene"] for r in records})
    fig, axes = plt.subplots(1, len(scenes), figsize=(6 * len(scenes), 4.5))
    for ax, scene in zip(np.atleast_1d(axes), scenes):
        for name, style in (("path, lod 0", "o--"), ("neubtf_path", "s-")):
            rs = [r for r in records if r["scene"] == scene and r["integrator"] == name]
            ax.plot([r["seconds"] for r in rs], [r["psnr_linear"] for r in rs], style, label=name)
            for r in rs:
                ax.annotate(f"{r['spp']} spp", (r["seconds"], r["psnr_linear"]), fontsize=7,
                            xytext=(3, -9), textcoords="offset points")
        ax.set_xscale("log")
        ax.set_xlabel("render time (s, wavefront, 2 CPU threads, log)")
        ax.set_ylabel(f"PSNR vs. path at {truth_spp} spp, lod 0 (dB, linear)")
        ax.set_title(scene)
        ax.grid(alpha=0.3)
        ax.legend()
    atomic_savefig(fig, path)
    plt.close(fig)


if __name__ == "__main__":
    sys.exit(main())
