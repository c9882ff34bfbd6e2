"""``neubtf ablate``: the poster's Table 1 (configurations 1-4) on a suite of materials."""

from __future__ import annotations

import dataclasses
import sys

from ..model.config import ANGULAR_INPUTS
from ..jobs.ablation import ABLATION_OPTIONS, DEFAULT_SUITE
from ..jobs.runner import add_runner_arguments, runner_options
from ..train.loss import LOSSES


def add_arguments(parser) -> None:
    parser.add_argument("--suite", default=None,
                        help="directory with one dataset per sub-directory; default: "
                             "<out>/data, generated from the presets if missing")
    parser.add_argument("--materials", default=",".join(DEFAULT_SUITE),
                        help="comma-separated materials (sub-directories / presets)")
    parser.add_argument("--configs", default="1,2,3,4", help="configurations to compare")
    parser.add_argument("--out", default="out/ablation",
                        help="output directory: ablation.md, ablation.json, weights/")
    parser.add_argument("--steps", type=int, default=ABLATION_OPTIONS.steps,
                        help="training steps per run")
    parser.add_argument("--batch", type=int, default=ABLATION_OPTIONS.batch_size,
                        help="queries per step")
    parser.add_argument("--lr", type=float, default=ABLATION_OPTIONS.lr,
                        help="peak learning rate (default: 1e-3 for Sin configurations, 3e-3 "
                             "for ReLU ones, as neubtf train)")
    parser.add_argument("--seed", type=int, default=0, help="seed of weights and batches")
    parser.add_argument("--angular", choices=tuple(ANGULAR_INPUTS), default="xy",
                        help="directions the MLPs see (neubtf train --help; default: the "
                             "poster's xy)")
    parser.add_argument("--loss", choices=tuple(LOSSES), default=ABLATION_OPTIONS.loss,
                        help="training loss (neubtf train --help); default: the poster's, so "
                             "the ablation reproduces the poster (the product trains with mse)")
    parser.add_argument("--blur-anneal", action="store_true",
                        help="NeuMIP's blur annealing of the neural textures (neubtf train)")
    parser.add_argument("--full", action="store_true",
                        help="the poster's budget (15,000 steps of 4 x 512^2 queries per run)")
    g = parser.add_argument_group("generated suite (when --suite has no data)")
    g.add_argument("--resolution", type=int, default=32, help="texels per side")
    g.add_argument("--directions", type=int, default=192, help="(wi, wo) pairs per material")
    g.add_argument("--spp", type=int, default=16, help="samples per texel")
    g.add_argument("--per-texel", action="store_true",
                   help="one (wi, wo) per texel (neubtf generate --per-texel); the held-out "
                        "images are the per-image suite's held-out pairs")
    parser.add_argument("--speed-queries", type=int, default=512 * 512,
                        help="queries per timed model.eval (inference it/s)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bars")
    add_runner_arguments(parser)


def run(args) -> int:
    from pathlib import Path

    from ..jobs.ablation import generate_suite, find_suite, run_ablation, write_reports
    from ..train.trainer import TrainOptions

    materials = [m for m in args.materials.split(",") if m]
    configs = [c for c in args.configs.split(",") if c]
    if not materials or not configs:
        raise ValueError("--materials and --configs must each name at least one entry")
    from ..model import poster_config
    for c in configs:
        poster_config(c)                        # clear error for a bad --configs entry
    runner = runner_options(args)              # and for a bad --job-threads, before any work
    out = Path(args.out)
    if args.full:
        opts = TrainOptions.full(seed=args.seed, blur_anneal=args.blur_anneal,
                                 loss=args.loss)
    else:
        opts = dataclasses.replace(ABLATION_OPTIONS, steps=args.steps, batch_size=args.batch,
                                   lr=args.lr, seed=args.seed, blur_anneal=args.blur_anneal,
                                   loss=args.loss)
    have = args.suite and all((Path(args.suite) / m / "meta.json").is_file() for m in materials)
    if have:
        suite = find_suite(args.suite, materials)
    else:
        root = Path(args.suite) if args.suite else out / "data"
        print(f"generating missing materials under {root}", file=sys.stderr)
        suite = generate_suite(root, materials, resolution=args.resolution,
                               directions=args.directions, spp=args.spp,
                               per_texel=args.per_texel, progress=not args.no_progress)
    results = run_ablation(suite, out, configs=configs, options=opts,
                           overrides={"seed": args.seed, "angular": args.angular},
                           speed_queries=args.speed_queries, progress=not args.no_progress,
                           threads=args.job_threads, **runner)
    md, js = write_reports(results, out)
    print(md.read_text())
    print(f"wrote {md} and {js}", file=sys.stderr)
    return 0
