"""Learning-rate sensitivity of the four configurations (one material, fixed budget).

    python benchmarks/lr_probe.py --data out/ablation/data/bricks --lrs 3e-4,1e-3,3e-3,1e-2 [--ray]
Prints a Markdown table of held-out PSNR (linear) per configuration and peak lr. The
runs are jobs of the job runner (weights under --out; finished ones are reused).
"""

from __future__ import annotations

import argparse
import sys

import neubtf_mi

neubtf_mi.set_variant()

import drjit as dr  # noqa: E402

from pathlib import Path  # noqa: E402

from neubtf_mi.jobs.ablation import ABLATION_OPTIONS  # noqa: E402
from neubtf_mi.jobs.job import Job  # noqa: E402
from neubtf_mi.jobs.runner import add_runner_arguments, run_jobs, runner_options


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", required=True)
    ap.add_argument("--lrs", default="3e-4,1e-3,3e-3,1e-2")
    ap.add_argument("--configs", default="1,2,3,4")
    ap.add_argument("--steps", type=int, default=ABLATION_OPTIONS.steps)
    ap.add_argument("--batch", type=int, default=ABLATION_OPTIONS.batch_size)
    ap.add_argument("--threads", type=int, default=1, help="Dr.Jit threads per run (job)")
    ap.add_argument("--out", default="out/lr_probe", help="weights of the runs")
    add_runner_arguments(ap, job_threads=False)
    args = ap.parse_args(argv)
    dr.set_thread_count(args.threads)
    lrs = [float(x) for x in args.lrs.split(",")]
    configs = args.configs.split(",")
    jobs = [Job.make(args.data, Path(args.out) / f"{c}-lr{lr:g}.npz", c, name=f"{c} lr {lr:g}",
                     steps=args.steps, batch_size=args.batch, lr=lr, threads=args.threads,
                     eval_every=args.steps) for c in configs for lr in lrs]
    rows = iter(run_jobs(jobs, **runner_options(args)))
    print("| config | " + " | ".join(f"lr {lr:g}" for lr in lrs) + " |")
    print("|---|" + "---|" * len(lrs))
    for c in configs:
        cells = [next(rows) for _ in lrs]
        print(f"| {c} | " + " | ".join("failed" if r["psnr_linear"] is None else
                                      f"{r['psnr_linear']:.2f}" for r in cells) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
