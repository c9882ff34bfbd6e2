"""``neubtf view MATERIAL.npz [MORE.npz ...] -o viewer.html``: a material in the browser.

One self-contained HTML page (weights and code embedded, no request leaves it)
that draws the materials on a flat patch and a sphere with WebGL2, the networks
evaluated per pixel in a shader generated from each weights file (docs/viewer.md).
"""

from __future__ import annotations

import argparse
from pathlib import Path


def _size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(x) for x in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected WIDTHxHEIGHT, got {text!r}") from None
    if not (16 <= w <= 4096 and 16 <= h <= 4096):
        raise argparse.ArgumentTypeError(f"each side must be in [16, 4096], got {text!r}")
    return w, h


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("weights", type=Path, nargs="+", help="weights files (.npz); several: "
                   "a switch between them, under the same light and view")
    p.add_argument("-o", "--output", type=Path, default=None,
                   help="the HTML page to write (.html); needed unless --serve")
    p.add_argument("--data", type=Path, default=None,
                   help="a dataset directory: show its nearest held-out image beside the "
                        "network for the current light and view")
    p.add_argument("--size", type=_size, default="640x480",
                   help="the view's canvas, WIDTHxHEIGHT pixels")
    p.add_argument("--serve", action="store_true",
                   help="serve the page on 127.0.0.1 until interrupted (Ctrl-C)")
    p.add_argument("--port", type=int, default=8000, help="port of --serve (0: any free one)")


def run(args) -> int:
    from ..render.viewer.page import build_page

    if args.output is None and not args.serve:
        raise ValueError("--output: give the page to write (viewer.html), or --serve")
    if args.output is not None and args.output.suffix.lower() not in (".html", ".htm"):
        raise ValueError(f"--output {args.output}: the page is HTML: name it .html")
    if not 0 <= args.port <= 65535:
        raise ValueError(f"--port {args.port}: must be in [0, 65535]")
    heldout = None
    if args.data is not None:
        from ..render.viewer.heldout import heldout_record
        heldout = heldout_record(args.data)
    page = build_page(args.weights, heldout, args.size)
    if args.output is not None:
        from ..atomic import atomic_write_text
        atomic_write_text(args.output, page)
        print(f"wrote {args.output} ({len(page.encode()) / 1e6:.1f} MB): open it in a browser "
              "with WebGL2")
    if args.serve:
        from ..render.viewer.serve import make_server
        try:
            server = make_server(page, args.port)
        except OSError as exc:
            raise RuntimeError(f"--port {args.port}: cannot listen on 127.0.0.1 ({exc.strerror})") \
                from None
        print(f"serving on http://127.0.0.1:{server.server_address[1]}/ (Ctrl-C stops)",
              flush=True)
        try:
            server.serve_forever()
        finally:
            server.server_close()
    return 0
