"""Render-time switches of ``neubtf``: what each saves (time) and costs (PSNR).

    python benchmarks/bench_switches.py [--scene scenes/preview.xml] [--res 256] [--spp 16]

Every case renders the scene with ``neubtf_path`` (wavefront, in passes) with
the same seed, so all of them trace the same paths (``neubtf`` samples a cosine
lobe whatever its network says) and the PSNR against the *full material*
(footprint lod on the ``mean`` axis, parallax on) measures the switched-off
effect itself, not Monte Carlo noise. Times are medians of ``--repeats``
renders after a compiling one, interleaved over rounds (the machine is
shared), and given as a ratio to the full material's, measured in this run.

The switches are BSDF parameters written into every ``neubtf`` of the scene:
``parallax``, ``lod_mode``, ``lod`` (a fixed level, or the footprint bias) and
``lod_axis``; the last case is Mitsuba's stock ``path`` (no footprints: the
footprint code sees zero partials and uses ``lod``).
"""

from __future__ import annotations

import argparse
import statistics
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

CASES = {
    "full: footprint lod (mean), parallax": "",
    "parallax off": '<boolean name="parallax" value="false"/>',
    "lod fixed 0": '<string name="lod_mode" value="fixed"/>',
    "lod fixed 0, parallax off": '<string name="lod_mode" value="fixed"/>'
                                 '<boolean name="parallax" value="false"/>',
    "lod fixed 1": '<string name="lod_mode" value="fixed"/><float name="lod" value="1"/>',
    "footprint lod, bias +1": '<float name="lod" value="1"/>',
    "footprint lod, minor axis": '<string name="lod_axis" value="minor"/>',
    "footprint lod, major axis": '<string name="lod_axis" value="major"/>',
    "stock path (zero footprint)": None,
}


def with_switch(xml: str, children: str | None) -> str:
    """``xml`` with ``children`` added to every ``neubtf`` BSDF (None: stock ``path``)."""
    from neubtf_mi.render.xml import add_to_neubtf
    if children is None:
        return xml.replace('<integrator type="neubtf_path">', '<integrator type="path">')
    return add_to_neubtf(xml, children)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--scene", type=Path, default=ROOT / "scenes/preview.xml")
    p.add_argument("--res", type=int, default=256)
    p.add_argument("--spp", type=int, default=16)
    p.add_argument("--repeats", type=int, default=3)
    args = p.parse_args(argv)

    import neubtf_mi
    neubtf_mi.set_variant()
    import numpy as np

    from neubtf_mi.render.driver import render
    from neubtf_mi.render.xml import load_string, resolving_from
    from neubtf_mi.metrics import psnr_pair

    text = args.scene.read_text()
    scenes = {}
    with resolving_from(args.scene.parent):
        for name, children in CASES.items():
            scenes[name] = load_string(with_switch(text, children), res=str(args.res))
    images, times = {}, {k: [] for k in scenes}
    for name, sc in scenes.items():                        # compile + the image
        images[name] = np.array(render(sc, spp=args.spp, seed=3)[0])
    for _ in range(args.repeats):
        for name, sc in scenes.items():
            times[name].append(render(sc, spp=args.spp, seed=3)[1])
    full = next(iter(CASES))
    t_full = statistics.median(times[full])
    print(f"{args.scene.name} at {args.res}², {args.spp} spp, neubtf_path unless stated; "
          f"PSNR against '{full}' (same paths)")
    print("| switch | seconds | × full | PSNR linear (dB) | PSNR sRGB (dB) |\n|---|---|---|---|---|")
    for name in scenes:
        t = statistics.median(times[name])
        if name == full:
            print(f"| {name} | {t:.2f} | 1.00 | (reference) | |")
            continue
        q = psnr_pair(images[name], images[full])
        print(f"| {name} | {t:.2f} | {t / t_full:.2f} | {q['psnr_linear']:.2f} | "
              f"{q['psnr_srgb']:.2f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
