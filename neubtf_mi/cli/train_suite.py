"""``neubtf train-suite``: train every dataset of a folder (a material library)."""

from __future__ import annotations

import sys

from ..jobs.runner import add_runner_arguments, runner_options


def add_arguments(parser) -> None:
    from ..train.trainer import TrainOptions
    d = TrainOptions()
    parser.add_argument("suite", metavar="SUITE_DIR",
                        help="folder with one dataset per sub-directory (neubtf generate "
                             "--preset all, or converted UBO2014 materials)")
    parser.add_argument("--out", required=True,
                        help="output folder: weights/<material>-<config>.npz, suite.md, "
                             "suite.json")
    parser.add_argument("--config", default="4",
                        help="poster configuration(s), comma-separated: 1-4 or neumip, sin, "
                             "cat, sincat")
    parser.add_argument("--steps", type=int, default=d.steps, help="Adam steps per material")
    parser.add_argument("--batch", type=int, default=d.batch_size, help="queries per step")
    parser.add_argument("--lr", type=float, default=None,
                        help="peak learning rate (default: neubtf train's, by activation)")
    parser.add_argument("--seed", type=int, default=0, help="seed of weights and batches")
    parser.add_argument("--full", action="store_true",
                        help="the poster's budget (15,000 steps of 4 x 512^2 queries)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_runner_arguments(parser)


def run(args) -> int:
    import dataclasses

    from ..model import poster_config
    from ..jobs.suite import train_suite
    from ..train.trainer import TrainOptions

    configs = [c.strip() for c in args.config.split(",") if c.strip()]
    if not configs:
        raise ValueError("--config must name at least one configuration")
    for c in configs:
        poster_config(c)                        # clear error for a bad --config entry
    configs = [int(c) if c.isdigit() else c for c in configs]
    runner = runner_options(args)
    if args.full:
        opts = TrainOptions.full(seed=args.seed)
    else:
        opts = dataclasses.replace(TrainOptions(), steps=args.steps, batch_size=args.batch,
                                   lr=args.lr, seed=args.seed)
    res = train_suite(args.suite, args.out, configs=configs, options=opts,
                      threads=args.job_threads, progress=not args.no_progress, **runner)
    from ..jobs.suite import markdown
    print(markdown(res))
    failed = [r["name"] for r in res["rows"] if r["status"] == "failed"]
    print(f"wrote {args.out}/suite.md and suite.json"
          + (f"; {len(failed)} job(s) failed: {', '.join(failed)}" if failed else ""),
          file=sys.stderr)
    return 1 if failed else 0
