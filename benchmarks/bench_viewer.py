"""Frame time of ``neubtf view``'s page in a headless Chromium (software WebGL2).

    python benchmarks/bench_viewer.py [--size 512] [--frames 3]
                                      [--materials bumps grooves] [--shapes plane sphere]
                                      [--screenshot docs/results/viewer.png]

For each shipped material and shape, the page (built as ``neubtf view`` builds it)
draws its default view at ``--size``² pixels; one frame is timed from the draw
call to a one-pixel read-back that waits for it, after one untimed frame (the
shader's compilation). It prints, as a Markdown table, the median frame time,
the pixels the surface covers, the networks evaluated per covered pixel
(decoder, plus the offset network with parallax, plus the visibility module's
MLP) and so the network evaluations per frame.

The browser is the system's chromium through Playwright with SwiftShader (the
flags of ``neubtf_mi.render.viewer.browser``): a CPU's software WebGL2, not a
GPU's. Needs ``bash scripts/install.sh --tests``. ``--screenshot`` also writes
a PNG of the page (the first material on the sphere).
"""

from __future__ import annotations

import statistics
from pathlib import Path

import _common


def main(argv=None):
    p = _common.parser(__doc__, "bench_viewer.md")
    p.add_argument("--size", type=int, default=512, help="canvas side in pixels (default 512)")
    p.add_argument("--frames", type=int, default=3, help="timed frames (default 3)")
    p.add_argument("--materials", nargs="+", default=["bumps", "grooves"],
                   help="shipped materials (scenes/materials/NAME.npz; default bumps grooves)")
    p.add_argument("--shapes", nargs="+", choices=("plane", "sphere"),
                   default=["plane", "sphere"], help="shapes drawn (default plane sphere)")
    p.add_argument("--screenshot", type=Path, default=None,
                   help="also write a PNG of the page")
    args = p.parse_args(argv)

    from neubtf_mi.render.viewer.browser import ViewerPage, headless_chromium
    from neubtf_mi.render.viewer.page import build_page

    files = [_common.ROOT / "scenes" / "materials" / f"{m}.npz" for m in args.materials]
    with headless_chromium() as browser, _common.recorded(args, argv):
        page = ViewerPage(browser, build_page(files, size=(args.size, args.size)),
                          viewport=(args.size + 320, max(args.size + 100, 820)))
        if page.error():
            raise SystemExit(f"bench_viewer: the page failed: {page.error()}")
        renderer = page.page.evaluate(
            "() => { const gl = document.createElement('canvas').getContext('webgl2');"
            " const e = gl.getExtension('WEBGL_debug_renderer_info');"
            " return e ? gl.getParameter(e.UNMASKED_RENDERER_WEBGL) : gl.getParameter(gl.RENDERER); }")
        print(f"WebGL2 renderer: {renderer}; canvas {args.size}×{args.size}\n")
        print("| material | shape | frame (ms) | covered pixels | networks / pixel "
              "| network evaluations / frame | M evaluations / s |")
        print("|---|---|---:|---:|---:|---:|---:|")
        for i, name in enumerate(args.materials):
            for shape in args.shapes:
                page.set(material=i, shape=shape)             # untimed: compiles
                times = [page.set(material=i, shape=shape) for _ in range(args.frames)]
                ms = statistics.median(times)
                _, hit = page.view_queries()
                covered = int(hit.sum())
                per_pixel = page.page.evaluate("() => neubtf.networksPerPixel()")
                evals = covered * per_pixel
                print(f"| {name} | {shape} | {ms:.0f} | {covered:,} | {per_pixel} | "
                      f"{evals:,} | {evals / ms / 1e3:.2f} |")
        if page.requests:
            raise SystemExit(f"bench_viewer: the page made requests: {page.requests}")
        if args.screenshot is not None:
            page.set(material=0, shape="sphere", pitch=20, yaw=-70, distance=3.4,
                     light=[0.55, -0.35, 0.76], exposure=1.0, tiling=2)
            from neubtf_mi.atomic import atomic_target
            with atomic_target(args.screenshot) as tmp:
                page.page.screenshot(path=str(tmp), type="png", full_page=True)
            print(f"\nscreenshot: {args.screenshot}")
        page.close()


if __name__ == "__main__":
    main()
