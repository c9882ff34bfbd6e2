"""Train the materials shipped in scenes/materials/ (rendered by scenes/gallery.xml).

For each preset: generate its dataset with the generator's defaults (64² texels,
256 pairs per level (1,024 for bumps, a glossy plastic; per texel for grooves, a
conductor), every level 0-6 down to one texel, 8 spp; under out/shipped/data,
skipped if present), then train `neubtf train`'s default recipe (configuration 5, the
relative loss, the default budget) or the preset's own recipe file
``scripts/recipes/<preset>.toml`` and write scenes/materials/<preset>.npz:
one job per preset on the job runner (neubtf_mi.jobs.runner), in this process or on
Ray with --ray. A finished file of the same run is kept; a checkpoint makes an
interrupted run resume.

    python scripts/shipped_materials.py --threads 1
    python scripts/shipped_materials.py --presets rocks --steps 3000
    python scripts/shipped_materials.py --ray          # the presets in parallel
    python scripts/shipped_materials.py --sampler --presets bumps,grooves,bricks

``--sampler`` trains nothing of the BTF: it adds (or replaces) the learned
importance sampler of existing weights files in place
(``neubtf train-sampler X.npz -o X.npz``; no dataset needed), with the default
budget and the ``sampler`` section of the preset's recipe. Rerun it after retraining a
material.
As there, a sampler is kept only where it pays in image space
(:mod:`neubtf_mi.evaluate.sampler_gain`); otherwise the file is written without one.

``--gate-samplers`` trains nothing: it measures the samplers the files already
carry, the same way, records the numbers in each file's ``info`` and removes the
samplers that do not pay (the BTF arrays unchanged).

    python scripts/shipped_materials.py --gate-samplers --presets bumps,grooves,bricks
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from neubtf_mi.cli import main as neubtf
from neubtf_mi.jobs.job import Job
from neubtf_mi.jobs.runner import add_runner_arguments, run_jobs, runner_options
from neubtf_mi.train.recipe import Recipe

PRESETS = ("bumps", "bricks", "leather", "weave", "grooves")
#: A preset's own recipe, where it has one (grooves: a wider model for its glints and a
#: sampler with bands of rows; docs/training.md, "What to expect").
RECIPE_DIR = Path(__file__).resolve().parent / "recipes"


def recipe_of(preset: str) -> Recipe:
    """The recipe a shipped preset is trained with: its file, else the default."""
    path = RECIPE_DIR / f"{preset}.toml"
    return Recipe.load(path if path.is_file() else "default")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--presets", default=",".join(PRESETS))
    ap.add_argument("--data", default="out/shipped/data")
    ap.add_argument("--out", default="scenes/materials")
    ap.add_argument("--threads", default="1", help="Dr.Jit threads per preset (job)")
    ap.add_argument("--steps", type=int, default=None, help="default: neubtf train's")
    ap.add_argument("--sampler", action="store_true",
                    help="only add a learned sampler to the existing files (in place)")
    ap.add_argument("--gate-samplers", action="store_true",
                    help="only measure the files' samplers and remove those that do not pay")
    add_runner_arguments(ap, job_threads=False)
    args = ap.parse_args(argv)
    if args.gate_samplers:
        return gate_samplers([Path(args.out) / f"{n}.npz" for n in args.presets.split(",")],
                             int(args.threads))
    if args.sampler:
        for name in args.presets.split(","):
            path = str(Path(args.out) / f"{name}.npz")
            own = RECIPE_DIR / f"{name}.toml"
            recipe = ["--recipe", str(own)] if own.is_file() else ["--recipe", "default"]
            rc = neubtf(["--threads", args.threads, "train-sampler", path, "-o", path,
                         "--no-progress", *recipe])
            if rc:
                return rc
        return 0
    jobs = []
    for name in args.presets.split(","):
        data = Path(args.data) / name
        if not (data / "meta.json").is_file():
            rc = neubtf(["--threads", args.threads, "generate", "--preset", name,
                         "--out", str(data), "--no-progress"])
            if rc:
                return rc
        # neubtf train's defaults: evaluation and checkpoints every 100 steps.
        steps = {} if args.steps is None else {"steps": args.steps}
        jobs.append(Job.make(data, Path(args.out) / f"{name}.npz", recipe_of(name), name=name,
                             threads=int(args.threads), eval_every=100, checkpoint_every=100,
                             **steps))
    rows = run_jobs(jobs, **runner_options(args))
    return 1 if any(r["status"] == "failed" for r in rows) else 0


def gate_samplers(paths, threads: int) -> int:
    """Measure the sampler of each file of ``paths`` that has one and keep it only where it
    pays (:func:`neubtf_mi.cli.train_sampler.image_gate`); the verdict and the numbers go
    into the file's ``info``."""
    import drjit as dr
    import neubtf_mi
    neubtf_mi.set_variant()
    dr.set_thread_count(threads)
    from neubtf_mi.cli.train_sampler import image_gate
    from neubtf_mi.evaluate.sampler_gain import describe
    from neubtf_mi.model import weights
    from neubtf_mi.train.sampler_fit import sampler_info
    gate = image_gate(force=False)
    for path in paths:
        model = weights.load(path)
        if model.sampler is None:
            print(f"{path}: no sampler")
            continue
        record = dict(model.info.get("sampler") or {})
        keep, record["image_gain"] = gate(model)
        print(f"{path}: {'keeps its sampler' if keep else 'sampler REMOVED (does not pay)'}")
        print("\n".join(describe(record["image_gain"])))
        if not keep:
            model.sampler = None
        weights.save(model, path, info=sampler_info(model.info, record, keep))
    return 0


if __name__ == "__main__":
    sys.exit(main())
