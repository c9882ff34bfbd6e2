"""`neubtf validate` on every shipped material: plane and sphere, at the defaults.

Needs the shipped materials' datasets (the generator is deterministic: `neubtf
generate --preset NAME --out out/shipped/data/NAME` gives the data they were trained
on byte for byte; `python scripts/shipped_materials.py` makes them too):

    for m in bumps bricks leather weave grooves; do
        neubtf --threads 1 generate --preset $m --out out/shipped/data/$m; done
    python scripts/validate_shipped.py --threads 1

Writes docs/results/validate_<material>.png and _sphere.png, updates their entries of
docs/results/validate.json, and prints the rows of the Markdown table of
docs/results/validate.md.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

PRESETS = ("bumps", "bricks", "leather", "weave", "grooves")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--presets", default=",".join(PRESETS))
    ap.add_argument("--data", default="out/shipped/data")
    ap.add_argument("--materials", default="scenes/materials")
    ap.add_argument("--out", default="docs/results")
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args(argv)

    import neubtf_mi
    neubtf_mi.set_variant()
    import drjit as dr
    dr.set_thread_count(args.threads)
    from neubtf_mi.atomic import atomic_write_text
    from neubtf_mi.evaluate.validate import Setup, validate
    from neubtf_mi.evaluate.validate_image import write_comparison

    out = Path(args.out)
    rows, results = [], {}
    for name in args.presets.split(","):
        for sphere in (False, True):
            setup = Setup.for_surface(sphere)
            t0 = time.perf_counter()
            r = validate(Path(args.materials) / f"{name}.npz", Path(args.data) / name, setup,
                         progress=False)
            wall = time.perf_counter() - t0
            png = out / f"validate_{name}{'_sphere' if sphere else ''}.png"
            write_comparison(r, png)
            r.pop("images"), r.pop("mask")
            r["wall_seconds"] = round(wall, 1)
            results[f"{name}{' sphere' if sphere else ''}"] = r
            def cell(c):
                flip = f" / {c['flip']:.3f}" if "flip" in c else ""
                return (f"{c['psnr_linear']:.1f} / {c['psnr_srgb']:.1f} / "
                        f"{c['rel_rmse']:.3f}{flip}")
            rows.append(f"| {name} | {'sphere' if sphere else 'plane'} | "
                        f"{r['base_bsdf']['type']} | {cell(r['neural'])} | "
                        f"{cell(r['textured'])} | {cell(r['noise_floor'])} | "
                        f"{r['mean']['neural'] / r['mean']['reference']:.3f} | "
                        f"{r['peak']['neural']:.3f} / {r['peak']['reference']:.3f} | "
                        f"{wall:.1f} | [png]({png.name}) |")
            print(rows[-1], flush=True)
    # A run over some presets replaces their entries and keeps the others'.
    kept = out / "validate.json"
    everything = json.loads(kept.read_text()) if kept.is_file() else {}
    atomic_write_text(kept, json.dumps({**everything, **results}, indent=1))
    print("\n| material | surface | base BSDF | neural vs micro-geometry | textured plane "
          "vs micro-geometry | noise floor (2nd seed) | mean neural / reference | "
          "peak neural / reference | s | image |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    print("\n".join(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
