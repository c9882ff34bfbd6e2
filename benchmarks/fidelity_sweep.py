"""Which change to the poster's recipe closes the glossy gap? Held-out PSNR per variant.

    python benchmarks/fidelity_sweep.py [--variants base,half,blur,...] [--threads 1] [--ray]
        [--data out/fidelity/leather_rp] [--out out/fidelity] [--docs docs/results]

The material is a glossy one, where the gap is (issue 9): the ``leather``
preset on a GGX roughplastic base of alpha 0.2, 64² texels, 256 direction
pairs, levels 0-2, generated under ``--data`` when missing
(``neubtf generate --preset leather --bsdf roughplastic --roughness 0.2``).
Every variant is the training run that was the default when the sweep was
made (``neubtf train``, 5,000 steps of 16,384 queries, lr 3e-3) with one
change. Results: held-out PSNR (linear and sRGB, and
per level), the share of the squared error in the worst 2 % of the test
images, MB and training time, in ``<out>/fidelity_sweep_<data name>.{md,json}``,
copied to ``--docs``. A finished variant is reused (its weights file records its
configuration and options), an interrupted one resumes; the variants are jobs
of the job runner (``--ray`` runs them as Ray tasks).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

#: name: (poster configuration, model overrides, training-option changes, what it tests)
VARIANTS = {
    "base": (4, {}, {}, "the poster's configuration 4 at the default budget"),
    "half": (4, {"angular": "half"}, {}, "+ the half vector h.xy as MLP input"),
    "xyz": (4, {"angular": "xyz"}, {}, "full 3-vectors wi, wo as input (anchor code)"),
    "blur": (4, {}, {"blur_anneal": True}, "+ NeuMIP's blur annealing of the textures"),
    "h64": (4, {"hidden": 64}, {}, "hidden width 64 instead of 32"),
    "ch8": (4, {"channels": 8}, {}, "8 channels per level instead of 4"),
    "depth3": (4, {"depth": 3}, {}, "3 hidden layers (the anchor code's MLPs have 3)"),
    "steps15k": (4, {}, {"steps": 15000}, "3x the steps"),
    "half_blur": (4, {"angular": "half"}, {"blur_anneal": True}, "half vector + blur annealing"),
    "log": (4, {}, {"loss": "log"}, "MAE + 10 MSE on log(1 + x) (HDR-aware loss)"),
    "lr1e-3": (4, {}, {"lr": 1e-3}, "peak learning rate 1e-3 instead of 3e-3"),
    "c1": (1, {}, {}, "configuration 1 (NeuMIP: ReLU, interp)"),
    "c2": (2, {}, {}, "configuration 2 (Sin, interp)"),
    "c3": (3, {}, {}, "configuration 3 (ReLU, cat)"),
}


def worst_share(pred, ref, n_images: int, fraction: float = 0.02) -> float:
    """Share of the total squared error in the worst ``fraction`` of the images."""
    per = ((pred - ref) ** 2).sum(axis=1).reshape(n_images, -1).sum(axis=1)
    k = max(1, int(round(fraction * n_images)))
    return float(np.sort(per)[-k:].sum() / max(per.sum(), 1e-30))


def run(args) -> dict:
    import neubtf_mi
    neubtf_mi.set_variant()          # $NEUBTF_VARIANT, else llvm_ad_rgb
    import drjit as dr
    from neubtf_mi.data import load_dataset
    from neubtf_mi.data.generate import generate_preset
    from neubtf_mi.model import weights as weights_io
    from neubtf_mi.train.heldout import predict, single_lod, texel_queries
    from neubtf_mi.jobs.job import Job
    from neubtf_mi.jobs.runner import run_jobs, runner_options
    from neubtf_mi.train.trainer import TrainOptions

    dr.set_thread_count(args.threads)
    data = Path(args.data)
    if not (data / "meta.json").is_file():
        generate_preset("leather", data, bsdf="roughplastic", roughness=0.2, progress=True)
    dataset = load_dataset(data)
    test = texel_queries(dataset, dataset.test_indices)
    jobs = []
    for name in args.variants:
        config, overrides, changes, what = VARIANTS[name]
        opts = TrainOptions(**{"lr": 3e-3, **changes})    # the sweep's base: lr 3e-3
        jobs.append(Job.make(data, Path(args.out) / f"{name}.npz", config, name=name,
                             overrides=overrides, options=opts, threads=args.threads,
                             eval_every=100, checkpoint_every=100))
    rows = []
    for name, job, r in zip(args.variants, jobs, run_jobs(jobs, **runner_options(args))):
        config, overrides, changes, what = VARIANTS[name]
        if r["status"] == "failed":
            raise RuntimeError(f"variant {name}: {r['error']}")
        model = weights_io.load(job.output)
        pred = predict(model, *test[:4], single_lod(dataset))
        row = {"variant": name, "what": what, "config": config, "overrides": overrides,
               "options": changes, "psnr_linear": r["psnr_linear"],
               "psnr_srgb": r["psnr_srgb"],
               "per_lod": {k: v["psnr_linear"] for k, v in r["per_lod"].items()},
               "worst_2pct_share": worst_share(pred, test[4], len(dataset.test_indices)),
               "mb": model.megabytes, "seconds": r["seconds"]}
        rows.append(row)
        print(f"{name:10s} {row['psnr_linear']:6.2f} dB lin {row['psnr_srgb']:6.2f} dB sRGB  "
              f"worst 2% {100 * row['worst_2pct_share']:4.1f}% of error  "
              f"{row['seconds']:.0f} s", flush=True)
    return {"data": str(data), "threads": args.threads, "rows": rows}


def markdown(res: dict) -> str:
    lines = ["| variant | change | PSNR lin | PSNR sRGB | per level (lin) | worst 2 % of "
             "images: share of error | MB | train s |", "|---|---|---|---|---|---|---|---|"]
    for r in res["rows"]:
        lv = " / ".join(f"{v:.1f}" for v in r["per_lod"].values())
        lines.append(f"| {r['variant']} | {r['what']} | {r['psnr_linear']:.2f} | "
                     f"{r['psnr_srgb']:.2f} | {lv} | {100 * r['worst_2pct_share']:.0f} % | "
                     f"{r['mb']:.3f} | {r['seconds']:.0f} |")
    return "\n".join(lines) + f"\n\n{res['threads']} thread(s); data: `{res['data']}`.\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--variants", default=",".join(VARIANTS),
                    help=f"comma-separated, from: {', '.join(VARIANTS)}")
    ap.add_argument("--data", default="out/fidelity/leather_rp")
    ap.add_argument("--out", default="out/fidelity")
    ap.add_argument("--docs", default="docs/results")
    ap.add_argument("--threads", type=int, default=1, help="Dr.Jit threads per variant (job)")
    from neubtf_mi.jobs.runner import add_runner_arguments
    add_runner_arguments(ap, job_threads=False)
    args = ap.parse_args(argv)
    args.variants = [v.strip() for v in args.variants.split(",") if v.strip()]
    bad = [v for v in args.variants if v not in VARIANTS]
    if bad:
        ap.error(f"--variants: unknown {bad}; choose from {sorted(VARIANTS)}")
    res = run(args)
    from neubtf_mi.atomic import atomic_write_text
    md, js = markdown(res), json.dumps(res, indent=1)
    stem = f"fidelity_sweep_{Path(args.data).name}"
    for d in (Path(args.out), Path(args.docs)):
        atomic_write_text(d / f"{stem}.md", md)
        atomic_write_text(d / f"{stem}.json", js)
    print(md)
    return 0


if __name__ == "__main__":
    sys.exit(main())
