"""``neubtf train-suite``: train every dataset of a folder (a material library)."""

from __future__ import annotations

import sys

from ..jobs.runner import add_runner_arguments, runner_options
from .recipe_options import add_recipe_arguments, config_list, recipe_from_args


def add_arguments(parser) -> None:
    parser.add_argument("suite", metavar="SUITE_DIR",
                        help="folder with one dataset per sub-directory (neubtf generate "
                             "--preset all, or converted UBO2014 materials)")
    parser.add_argument("--out", required=True,
                        help="output folder: weights/<material>-<config>.npz, suite.md, "
                             "suite.json")
    add_recipe_arguments(parser, config="list")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_runner_arguments(parser)


def run(args) -> int:
    from ..jobs.suite import markdown, train_suite

    recipe = recipe_from_args(args, with_config=False)
    configs = config_list(args.config) or [recipe.model.config]
    runner = runner_options(args)
    res = train_suite(args.suite, args.out, recipe=recipe, configs=configs,
                      threads=args.job_threads, progress=not args.no_progress, **runner)
    print(markdown(res))
    failed = [r["name"] for r in res["rows"] if r["status"] == "failed"]
    print(f"wrote {args.out}/suite.md and suite.json"
          + (f"; {len(failed)} job(s) failed: {', '.join(failed)}" if failed else ""),
          file=sys.stderr)
    return 1 if failed else 0
