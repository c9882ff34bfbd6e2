"""``neubtf ablate``: the poster's Table 1 (configurations 1-4) on a suite of materials."""

from __future__ import annotations

import sys

from ..jobs.ablation import ABLATION_RECIPE, DEFAULT_SUITE
from ..jobs.runner import add_runner_arguments, runner_options
from .recipe_options import RECIPE_HELP, add_recipe_arguments, config_list, recipe_from_args


def add_arguments(parser) -> None:
    parser.description = (
        "The poster's ablation: every configuration trained alike on every material of a "
        "suite (generated from the presets with the recipe's data section where missing), "
        "with held-out PSNR, MB and it/s. The recipe defaults to the poster's at a quick "
        "budget: " + ", ".join(f"{k}={v}" for k, v in (
            ("train.steps", ABLATION_RECIPE.train.steps),
            ("train.batch_size", ABLATION_RECIPE.train.batch_size))) + ", a small suite.")
    parser.add_argument("--suite", default=None,
                        help="directory with one dataset per sub-directory; default: "
                             "<out>/data, generated from the presets if missing")
    parser.add_argument("--materials", default=",".join(DEFAULT_SUITE),
                        help="comma-separated materials (sub-directories / presets)")
    parser.add_argument("--configs", default="1,2,3,4,5",
                        help="configurations to compare: the poster's 1-4, and 5 (4 with "
                             "an analytic lobe)")
    parser.add_argument("--out", default="out/ablation",
                        help="output directory: ablation.md, ablation.json, weights/")
    add_recipe_arguments(parser, default=None, config="",
                         recipe_help=f"{RECIPE_HELP} (default: the poster's at the quick "
                                     "budget above)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bars")
    add_runner_arguments(parser)


def recipe_of(args):
    """The ablation's recipe: ``--recipe`` (default :data:`ABLATION_RECIPE`), ``--steps``,
    ``--set``."""
    from ..train.recipe import Recipe
    base = ABLATION_RECIPE if args.recipe is None else Recipe.load(args.recipe)
    return recipe_from_args(args, base)


def run(args) -> int:
    from pathlib import Path

    from ..jobs.ablation import generate_suite, find_suite, run_ablation, write_reports

    materials = [m for m in args.materials.split(",") if m]
    if not materials:
        raise ValueError("--materials must name at least one entry")
    configs = config_list(args.configs)
    recipe = recipe_of(args)
    runner = runner_options(args)              # a clear error for a bad --job-threads, first
    out = Path(args.out)
    have = args.suite and all((Path(args.suite) / m / "meta.json").is_file() for m in materials)
    if have:
        suite = find_suite(args.suite, materials)
    else:
        root = Path(args.suite) if args.suite else out / "data"
        print(f"generating missing materials under {root}", file=sys.stderr)
        suite = generate_suite(root, materials, recipe.data, progress=not args.no_progress)
    results = run_ablation(suite, out, configs=configs, recipe=recipe,
                           progress=not args.no_progress, threads=args.job_threads, **runner)
    md, js = write_reports(results, out)
    print(md.read_text())
    print(f"wrote {md} and {js}", file=sys.stderr)
    return 0
