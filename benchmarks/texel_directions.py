"""Per-texel against per-image directions (issue 13): the same samples, which fits better?

    python benchmarks/texel_directions.py --materials glossy,grooves --threads 1
    python benchmarks/texel_directions.py --materials bricks,weave,leather --reuse-shipped
    python benchmarks/texel_directions.py --report      # only gather what is finished

For every material and kind of data it generates the dataset (the generator's
defaults: 64², 256 images per level, levels 0-6, 8 spp; kind ``img`` = one pair per
image, ``texel`` = ``--per-texel``, ``img1024`` = 1,024 pairs per image, 4x the
samples), trains configuration 4 at ``neubtf train``'s default budget (kinds
``img_mse`` and ``texel_mse``: the same data, ``--loss mse``; ``texel_mse_4x``: that
at 4x the steps; ``texel_mse_wide``: with 8 channels per level and a 64-wide MLP),
and measures:

* held-out BTF error on one common test set: the per-texel dataset's held-out images,
  whose pairs are the per-image dataset's held-out pairs (same seed), so every kind is
  scored on the same images;
* ``neubtf validate`` (neural plane vs path-traced micro-geometry, 512 spp) at the
  default view and, for glossy bases, at the mirror view (40, 30) of the sun (40, 210).

Each error is given three ways: PSNR at peak 1 (the project's usual number), PSNR at
the reference's own peak (peak 1 flatters dim materials), and relative RMSE.
Materials: the presets, and ``glossy`` (a photographic height map and albedo on
roughplastic GGX alpha 0.2, docs/fidelity.md; its inputs are made under ``--out``).
``--reuse-shipped``: for presets, kind ``img`` is the shipped scenes/materials/<name>.npz
(trained on exactly that data by benchmarks/shipped_materials.py) instead of a new
run, where that file was trained on per-image data (not ``grooves`` any more).
Finished steps are reused (a dataset with meta.json, a weights file, a cached
validate report), so the command can be rerun to finish or to re-report. Writes
``<out>/texel_directions.{md,json}`` and copies them to ``--docs``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import sys
import time
from pathlib import Path

import numpy as np

MIRROR_VIEW = (40.0, 30.0)
GLOSSY_BASES = ("roughplastic", "roughconductor", "conductor", "plastic")
#: kind: (its data, generator arguments of that data, training arguments)
KINDS = {"img": ("img", ["--per-image"], []), "texel": ("texel", ["--per-texel"], []),
         "img1024": ("img1024", ["--directions", "1024", "--per-image"], []),
         "img_mse": ("img", ["--per-image"], ["--loss", "mse"]),
         "texel_mse": ("texel", ["--per-texel"], ["--loss", "mse"]),
         "texel_mse_4x": ("texel", ["--per-texel"], ["--loss", "mse", "--steps", "20000"]),
         "texel_mse_wide": ("texel", ["--per-texel"],
                            ["--loss", "mse", "--channels", "8", "--hidden", "64"])}


def glossy_inputs(folder: Path) -> list[str]:
    """The photographic material of docs/fidelity.md: generator arguments."""
    folder.mkdir(parents=True, exist_ok=True)
    h, a = folder / "height.png", folder / "albedo.png"
    if not (h.is_file() and a.is_file()):
        import matplotlib
        import matplotlib.image as im
        img = im.imread(os.path.join(matplotlib.get_data_path(), "sample_data",
                                     "grace_hopper.jpg"))
        grey = (img.astype(float) @ [0.2126, 0.7152, 0.0722]).round().clip(0, 255)
        im.imsave(h, np.stack([grey.astype(np.uint8)] * 3, -1))
        im.imsave(a, img)
    return ["--height", str(h), "--albedo", str(a), "--height-scale", "0.06",
            "--interreflections", "1", "--bsdf", "roughplastic", "--roughness", "0.2"]


def shipped_per_image(args, name: str) -> bool:
    """``--reuse-shipped`` applies: the shipped <name>.npz was trained on per-image data
    (since the generator's default went per texel for conductors, ``grooves`` is not)."""
    if not args.reuse_shipped or name == "glossy":
        return False
    path = Path(args.materials_dir) / f"{name}.npz"
    if not path.is_file():
        return False
    from neubtf_mi.model import weights as weights_io
    meta = weights_io.read(path)[0].get("info", {}).get("dataset", {}).get("meta", {})
    return meta.get("directions", "per image") == "per image"


def scores(pred: np.ndarray, ref: np.ndarray) -> dict:
    """PSNR at peak 1, PSNR at the reference's peak, relative RMSE (RMSE / mean)."""
    mse = float(np.mean((np.asarray(pred, np.float64) - ref) ** 2))
    peak = float(np.max(ref))
    return {"psnr_linear": round(-10 * math.log10(max(mse, 1e-30)), 3),
            "psnr_peak": round(10 * math.log10(peak ** 2 / max(mse, 1e-30)), 3),
            "rel_rmse": round(math.sqrt(mse) / max(float(np.mean(ref)), 1e-30), 5)}


def heldout(weights: Path, common) -> dict:
    from neubtf_mi.model import weights as weights_io
    from neubtf_mi.train.heldout import predict
    from neubtf_mi.train.batches import single_lod, texel_queries
    model = weights_io.load(weights)
    uv, wi, wo, lod, ref = texel_queries(common, common.test_indices)
    return scores(predict(model, uv, wi, wo, lod, single_lod(common)), ref)


def validated(weights: Path, data: Path, view, cache: Path) -> dict:
    if cache.is_file():
        return json.loads(cache.read_text())
    from neubtf_mi.atomic import atomic_write_text
    from neubtf_mi.evaluate.validate import Setup, validate
    setup = Setup.for_surface(False, view=view, spp=512)
    rep = validate(weights, data, setup, progress=False)
    n, peak, mean = rep["neural"], rep["peak"]["reference"], rep["mean"]
    out = {"view": list(setup.view), "light": list(setup.light),
           "psnr_linear": n["psnr_linear"],
           "psnr_peak": round(n["psnr_linear"] + 20 * math.log10(peak), 3),
           "rel_rmse": n["rel_rmse"],
           "mean_ratio": round(mean["neural"] / mean["reference"], 4),
           "report": {k: rep[k] for k in ("neural", "noise_floor", "mean", "peak")}}
    atomic_write_text(cache, json.dumps(out, indent=1))
    return out


def run_material(name: str, args, neubtf) -> dict:
    from neubtf_mi.data import load_dataset
    from neubtf_mi.data.presets import PRESETS
    folder = Path(args.out) / name
    folder.mkdir(parents=True, exist_ok=True)
    source = glossy_inputs(folder) if name == "glossy" else ["--preset", name]
    if name != "glossy" and name not in PRESETS:
        raise SystemExit(f"--materials: {name!r} is neither 'glossy' nor a preset "
                         f"({', '.join(sorted(PRESETS))})")
    t = ["--threads", str(args.threads)]
    shipped = shipped_per_image(args, name)     # kind img is the shipped file
    result = {"material": name, "kinds": {}}
    for kind in args.kinds:
        data_kind, gen_args, _ = KINDS[kind]
        data = folder / f"data_{data_kind}"
        if not args.report and not (data / "meta.json").is_file() and not (
                kind == "img" and shipped):
            neubtf(t + ["generate", *source, *gen_args, "--out", str(data),
                        "--no-progress", "--overwrite"])
    common = load_dataset(folder / "data_texel", check_values=False)
    glossy = common.meta["geometry"]["base_bsdf"]["type"] in GLOSSY_BASES
    views = {"default": None, **({"mirror": MIRROR_VIEW} if glossy else {})}
    for kind in args.kinds:
        data_kind, _, train_args = KINDS[kind]
        data = folder / f"data_{data_kind}"
        weights = folder / f"{kind}.npz"
        if kind == "img" and shipped:
            weights = Path(args.materials_dir) / f"{name}.npz"
        elif not weights.is_file():
            if args.report:
                continue
            neubtf(t + ["train", str(data), "--config", "4", *train_args, "-o", str(weights),
                        "--no-progress"])
        from neubtf_mi.model import weights as weights_io
        row = {"weights": str(weights), "heldout_common": heldout(weights, common),
               "validate": {v: validated(weights, common.path, views[v],
                                         folder / f"validate_{kind}_{v}.json")
                            for v in views}}
        if (data / "meta.json").is_file():
            meta = json.loads((data / "meta.json").read_text())
            row["generation_s"] = meta.get("generation", {}).get("seconds")
            row["disk_mib"] = round(sum(f.stat().st_size for f in data.iterdir()
                                        if f.is_file()) / 2 ** 20, 1)
            row["distinct_pairs"] = meta.get("distinct_pairs", meta.get("n_pairs"))
        row["train_s"] = weights_io.info(weights)["info"].get("seconds")
        result["kinds"][kind] = row
    return result


def markdown(results: list[dict]) -> str:
    lines = ["| material | data | held-out (common): PSNR / PSNR@peak / rel. RMSE | "
             "validate default view | validate mirror view | mean ratio (mirror) | "
             "generation s | disk MiB |", "|" + "---|" * 8]

    def fmt(s):
        return f"{s['psnr_linear']:.2f} / {s['psnr_peak']:.2f} / {s['rel_rmse']:.3f}"
    for r in results:
        for kind, row in r["kinds"].items():
            v = row["validate"]
            mirror = v.get("mirror")
            lines.append(f"| {r['material']} | {kind} | {fmt(row['heldout_common'])} | "
                         f"{fmt(v['default'])} | {fmt(mirror) if mirror else '-'} | "
                         f"{mirror['mean_ratio'] if mirror else '-'} | "
                         f"{row.get('generation_s', '-')} | {row.get('disk_mib', '-')} |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--materials", default="glossy,grooves,bricks,weave,leather")
    ap.add_argument("--kinds", default="img,texel", help=f"of {', '.join(KINDS)}")
    ap.add_argument("--out", default="out/texel")
    ap.add_argument("--docs", default="docs/results")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--reuse-shipped", action="store_true")
    ap.add_argument("--materials-dir", default="scenes/materials")
    ap.add_argument("--report", action="store_true", help="run nothing new but validate")
    args = ap.parse_args(argv)
    args.kinds = [k for k in args.kinds.split(",") if k]
    if "texel" not in args.kinds:
        args.kinds.append("texel")       # the common held-out set lives there
    bad = [k for k in args.kinds if k not in KINDS]
    if bad:
        ap.error(f"--kinds: unknown {bad}; choose from {', '.join(KINDS)}")
    import neubtf_mi
    neubtf_mi.set_variant("llvm_ad_rgb")
    import drjit as dr
    dr.set_thread_count(args.threads)
    from neubtf_mi.atomic import atomic_write_text
    from neubtf_mi.cli import main as cli

    def neubtf(argv):
        print("neubtf " + " ".join(argv), flush=True)
        t0 = time.perf_counter()
        if cli(argv) != 0:
            raise SystemExit(f"neubtf {' '.join(argv)} failed")
        print(f"  {time.perf_counter() - t0:.0f} s", flush=True)

    out = Path(args.out)
    for name in [m for m in args.materials.split(",") if m]:
        r = run_material(name, args, neubtf)      # one file per material: runs in parallel
        atomic_write_text(out / name / "result.json", json.dumps(r, indent=1))
    results = [json.loads(f.read_text()) for f in sorted(out.glob("*/result.json"))]
    atomic_write_text(out / "texel_directions.json", json.dumps(results, indent=1))
    md = markdown(results)
    atomic_write_text(out / "texel_directions.md", md)
    print(md)
    if args.docs:
        Path(args.docs).mkdir(parents=True, exist_ok=True)
        for f in ("texel_directions.json", "texel_directions.md"):
            shutil.copyfile(out / f, Path(args.docs) / f)
    return 0


if __name__ == "__main__":
    sys.exit(main())
