"""What accuracy costs in time: PSNR against training time and inference cost.

Trains the poster's four configurations and configuration 5 at several step budgets,
plus a sweep of sizes (channels, levels, hidden width) of configuration 4, on the given
materials; writes ``docs/results/accuracy_vs_time.json`` (``--result``) and, with
``--plot``, a two-panel PNG with the Pareto fronts marked. The runs are jobs of the job
runner (``--ray`` runs them as Ray tasks); finished runs are reused (weights under
``--cache``).

    python benchmarks/accuracy_vs_time.py --suite out/ablation/data \\
        --materials bricks,weave --threads 1 --plot docs/results/accuracy_vs_time.png
    python benchmarks/accuracy_vs_time.py --suite out/ablation/data --configs 4,5 \\
        --size-steps 0 --threads 1 --result -          # two configurations, same run
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import neubtf_mi

neubtf_mi.set_variant()

import drjit as dr  # noqa: E402
import numpy as np  # noqa: E402

import _common  # noqa: E402

from neubtf_mi.data import load_dataset  # noqa: E402
from neubtf_mi.model import config_name  # noqa: E402
from neubtf_mi.model import weights as weights_io  # noqa: E402
from neubtf_mi.atomic import atomic_savefig, atomic_write_text  # noqa: E402
from neubtf_mi.jobs.ablation import ABLATION_RECIPE, find_suite  # noqa: E402
from neubtf_mi.evaluate.network_speed import inference_speed  # noqa: E402
from neubtf_mi.jobs.job import Job, matches_run
from neubtf_mi.jobs.runner import add_runner_arguments, run_jobs, runner_options
from neubtf_mi.train.recipe import dataset_config  # noqa: E402


def variants(configs, steps_list, size_steps):
    """(label, config, overrides, steps): ``configs`` x budgets, then config-4 sizes
    (none when ``size_steps`` is 0)."""
    out = [(f"{config_name(dataset_config_stub(c))}", c, {}, s)
           for c in configs for s in steps_list]
    if size_steps:
        for k, v in (("channels", 2), ("channels", 8), ("levels", 3), ("hidden", 16),
                     ("hidden", 64), ("depth", 1)):
            out.append((f"sincat {k}={v}", 4, {k: v}, size_steps))
    return out


def dataset_config_stub(c):
    from neubtf_mi.model import poster_config
    return poster_config(c)


def _config_list(text: str) -> list[int]:
    """argparse type of ``--configs``: ``"4,5"`` -> ``[4, 5]``."""
    try:
        configs = [int(c) for c in text.split(",")]
    except ValueError:
        configs = []
    if not configs or any(c not in (1, 2, 3, 4, 5) for c in configs):
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers 1-5, got {text!r}")
    return configs


def pareto(points):
    """Indices of the points no other point beats in both cost (lower) and PSNR (higher)."""
    front = []
    for i, (c, q) in enumerate(points):
        if not any((c2 <= c and q2 >= q) and (c2 < c or q2 > q) for c2, q2 in points):
            front.append(i)
    return sorted(front, key=lambda i: points[i][0])


def main(argv=None) -> int:
    ap = _common.parser(__doc__, "accuracy_vs_time.json")
    ap.add_argument("--suite", required=True, help="folder of datasets (an ablation suite)")
    ap.add_argument("--materials", default="bricks,leather", help="datasets of the suite")
    ap.add_argument("--configs", type=_config_list, default="1,2,3,4,5",
                    help="configurations to train (comma-separated numbers, 1-5)")
    ap.add_argument("--steps", default="100,300,1000", help="budgets of each configuration")
    ap.add_argument("--size-steps", type=int, default=300,
                    help="budget of the size sweep of configuration 4 (0: no sweep)")
    ap.add_argument("--batch", type=int, default=ABLATION_RECIPE.train.batch_size,
                    help="queries per step")
    ap.add_argument("--plot", default=None, metavar="PNG", help="also draw the two panels")
    ap.add_argument("--cache", default="out/accuracy_vs_time", help="weights of the runs")
    ap.add_argument("--reuse", default="out/ablation/weights",
                    help="weights of `neubtf ablate` runs to reuse where the settings match")
    ap.add_argument("--threads", type=int, default=None, help="Dr.Jit threads per run (job)")
    add_runner_arguments(ap, job_threads=False)
    args = ap.parse_args(argv)
    if args.threads:
        dr.set_thread_count(args.threads)
    suite = find_suite(args.suite, args.materials.split(","))
    steps_list = [int(s) for s in args.steps.split(",")]
    plan, jobs = [], []      # plan: (label, which, over, steps, opts, [job per material])
    for label, which, over, steps in variants(args.configs, steps_list, args.size_steps):
        recipe = ABLATION_RECIPE.with_changes(
            {"model.config": which, "train.steps": steps, "train.batch_size": args.batch,
             **{f"model.{k}": v for k, v in over.items()}})
        opts = recipe.train
        mine = []
        for material, path in suite.items():
            cfg = dataset_config(load_dataset(path, check_values=False), which, **over)
            target = Path(args.cache) / f"{material}-{which}-{steps}-" \
                f"{'-'.join(f'{k}{v}' for k, v in over.items()) or 'base'}.npz"
            ablated = Path(args.reuse) / f"{material}-{which}.npz"
            if not over and matches_run(ablated, opts.for_config(cfg), cfg):
                target = ablated
            mine.append(Job.make(path, target, recipe, name=f"{material} {label} @{steps}",
                                 material=material,
                                 threads=args.threads, eval_every=max(1, steps // 2),
                                 checkpoint_every=max(1, steps // 2)))
        plan.append((label, which, over, steps, mine))
        jobs += mine
    done = dict(zip((j.name for j in jobs), run_jobs(jobs, **runner_options(args))))
    records = []
    for label, which, over, steps, mine in plan:
        rec = {"label": label, "config": which, "overrides": over, "steps": steps,
               "batch": args.batch, "psnr": {}, "seconds": {}}
        for job in mine:
            r = done[job.name]
            if r["status"] == "failed":
                raise RuntimeError(f"{job.name}: {r['error']}")
            rec["psnr"][job.material] = r["psnr_linear"]
            # Training time without the one-off kernel compilation.
            rec["seconds"][job.material] = steps / (r["steps_per_s_warm"] or r["steps_per_s"])
        model = weights_io.load(mine[-1].output)
        rec["mb"] = model.megabytes
        sp = inference_speed(model, lod=("uniform", 0.0, float(max(model.lod_range))))
        rec["ns_per_query"] = 1e9 / sp["queries_per_s"]
        rec["mean_psnr"] = float(np.mean(list(rec["psnr"].values())))
        rec["mean_seconds"] = float(np.mean(list(rec["seconds"].values())))
        records.append(rec)
        print(f"{label:>18} {steps:5d} steps: {rec['mean_psnr']:.2f} dB, "
              f"{rec['mean_seconds']:.1f} s, {rec['ns_per_query']:.0f} ns/query, "
              f"{rec['mb']:.3f} MB", file=sys.stderr, flush=True)
    front_t = pareto([(r["mean_seconds"], r["mean_psnr"]) for r in records])
    front_q = pareto([(r["ns_per_query"], r["mean_psnr"]) for r in records])
    result = {"command": _common.command_line(argv), "materials": list(suite), "threads": dr.thread_count(), "records": records,
              "pareto_training_time": [records[i]["label"] + f" @{records[i]['steps']}"
                                       for i in front_t],
              "pareto_inference": [records[i]["label"] + f" @{records[i]['steps']}"
                                   for i in front_q]}
    if _common.result_path(args) is not None:
        atomic_write_text(_common.result_path(args), json.dumps(result, indent=1))
    if args.plot:
        plot(records, front_t, front_q, Path(args.plot), list(suite))
    return 0


COLORS = {"neumip": "tab:gray", "sin": "tab:blue", "cat": "tab:orange", "sincat": "tab:red",
          "lobe": "tab:green"}


def plot(records, front_t, front_q, path, materials):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(1, 2, figsize=(12, 5))
    for ax, key, front, xlabel in (
            (axes[0], "mean_seconds", front_t, "training time (s, 1 CPU thread, log)"),
            (axes[1], "ns_per_query", front_q, "inference cost (ns per query, 1 thread)")):
        for r in records:
            base = r["label"].split()[0]
            sized = " " in r["label"]
            ax.scatter(r[key], r["mean_psnr"], color=COLORS[base], marker="s" if sized else "o",
                       s=30 + 20 * np.log2(max(r["steps"], 100) / 100), alpha=0.85)
            tag = (r["label"].split(" ", 1)[1] if sized else f"{base} {r['steps']}")
            ax.annotate(tag, (r[key], r["mean_psnr"]), fontsize=6.5, xytext=(3, 3),
                        textcoords="offset points")
        fx = [records[i][key] for i in front]
        fy = [records[i]["mean_psnr"] for i in front]
        ax.step(fx, fy, where="post", color="black", lw=1.2, ls="--", label="Pareto front")
        ax.set_xlabel(xlabel)
        ax.set_ylabel(f"held-out PSNR, linear (dB), mean of {', '.join(materials)}")
        ax.grid(alpha=0.3)
        if key == "mean_seconds":
            ax.set_xscale("log")
    handles = [plt.Line2D([], [], marker="o", ls="", color=c, label=n) for n, c in COLORS.items()]
    handles += [plt.Line2D([], [], marker="s", ls="", color="tab:red", label="sincat resized"),
                plt.Line2D([], [], ls="--", color="black", label="Pareto front")]
    axes[0].legend(handles=handles, fontsize=8, loc="lower right")
    axes[0].set_title("PSNR vs training time (circle size = steps)")
    axes[1].set_title("PSNR vs inference cost per query")
    atomic_savefig(fig, path)
    plt.close(fig)


if __name__ == "__main__":
    sys.exit(main())
