"""Throughput of the job runner: in-process serially vs Ray tasks, and Ray's overhead per job.

The same jobs (configuration 4 on each material of a suite) three times, each
into its own folder under ``--out``:

A. in-process, one after another, at ``--threads`` Dr.Jit threads (default 2);
B. a local Ray instance, as many tasks at a time as the machine has CPUs, one
   thread each (workers reused, the default);
C. (``--fresh``) as B with ``max_calls=1``: a fresh worker process per job.

``--repeat N`` runs N rounds of them in turn. Reported per run: wall time and
jobs/hour; Ray's start-up (``ray.init``); its
overhead per job, ``(slots x wall - sum of the tasks' own time) / jobs``;
whether B and C (one thread each) give bit-identical weights. The suite is
generated under ``<out>/data`` when missing (32² texels, 192 pairs, levels
0-2, 16 spp, as ``neubtf ablate``).

    python benchmarks/bench_jobs.py --steps 1000 --fresh  # ~15 min on 2 cores
    python benchmarks/bench_jobs.py --steps 5000 --out out/bench_jobs_5000

The table goes to ``docs/results/bench_jobs.md`` (``--result``); the table and
every number behind it to ``<out>/bench_jobs.{md,json}``.
"""

from __future__ import annotations

import shutil
import sys
import time
from pathlib import Path

import numpy as np

import _common
import neubtf_mi

neubtf_mi.set_variant()

import drjit as dr  # noqa: E402

from neubtf_mi.atomic import atomic_write_report, atomic_write_text  # noqa: E402
from neubtf_mi.jobs.ablation import DEFAULT_SUITE, generate_suite  # noqa: E402
from neubtf_mi.jobs.job import Job  # noqa: E402
from neubtf_mi.jobs.runner import run_jobs


def jobs_for(suite: dict, out: Path, steps: int, batch: int, threads: int | None) -> list[Job]:
    return [Job.make(path, out / f"{m}-4.npz", 4, steps=steps, batch_size=batch, threads=threads)
            for m, path in suite.items()]


def timed(fn):
    t0 = time.perf_counter()
    value = fn()
    return value, time.perf_counter() - t0


def ray_run(jobs, node_ip, max_calls):
    from neubtf_mi.jobs.ray_backend import RayBackend, local_cpus
    backend, t_init = timed(lambda: RayBackend(node_ip=node_ip, threads=1, max_calls=max_calls))
    rows, t_jobs = timed(lambda: run_jobs(jobs, ray=backend, progress=False))
    slots = local_cpus()
    task_s = sum(r["task_s"] for r in rows)
    return rows, {"init_s": t_init, "jobs_s": t_jobs, "wall_s": t_init + t_jobs,
                  "slots": slots, "task_s_sum": task_s,
                  "overhead_per_job_s": (slots * t_jobs - task_s) / len(rows),
                  "train_s_sum": sum(r["seconds"] for r in rows),
                  "workers": len({r["where"]["pid"] for r in rows})}


def same(a: str, b: str) -> bool:
    from neubtf_mi.model import weights
    wa, wb = weights.read(a)[1], weights.read(b)[1]
    return all(np.array_equal(wa[k], wb[k]) for k in wa)


def main(argv=None) -> int:
    ap = _common.parser(__doc__, "bench_jobs.md", threads=2)
    ap.add_argument("--out", default="out/bench_jobs", help="data, weights and the full report")
    ap.add_argument("--materials", default=",".join(DEFAULT_SUITE[:4]),
                    help="presets of the suite")
    ap.add_argument("--steps", type=int, default=1000, help="training steps per job")
    ap.add_argument("--batch", type=int, default=1 << 14, help="queries per step")
    ap.add_argument("--node-ip", default="127.0.0.1", help="the local Ray instance's address")
    ap.add_argument("--fresh", action="store_true",
                    help="also run C (a fresh worker per job, max_calls=1)")
    ap.add_argument("--repeat", type=int, default=1,
                    help="rounds of A, B (, C) in turn (a shared machine's load drifts)")
    args = ap.parse_args(argv)
    out = Path(args.out)
    suite = generate_suite(out / "data", args.materials.split(","), progress=True)
    for run in out.glob("[ABC][0-9]*"):
        shutil.rmtree(run, ignore_errors=True)      # a benchmark reuses nothing
    n = len(suite)

    dr.set_thread_count(args.threads)
    runs, outputs = [], {}     # one record per run; outputs: weights files of B and C
    for k in range(args.repeat):     # A, B (, C) in turn: each round sees similar load
        rows, wall = timed(lambda: run_jobs(jobs_for(suite, out / f"A{k}", args.steps,
                                                     args.batch, args.threads), progress=False))
        runs.append({"run": "A", "round": k, "wall_s": wall,
                     "train_s_sum": sum(r["seconds"] for r in rows)})
        for name, max_calls in (("B", 0), ("C", 1)) if args.fresh else (("B", 0),):
            rows, rec = ray_run(jobs_for(suite, out / f"{name}{k}", args.steps, args.batch, 1),
                                args.node_ip, max_calls)
            runs.append({"run": name, "round": k, **rec})
            outputs.setdefault(name, [r["output"] for r in rows])
    res = {"jobs": n, "steps": args.steps, "batch": args.batch, "materials": list(suite),
           "threads_in_process": args.threads, "runs": runs,
           "b_equals_c_bitwise": ("C" in outputs and all(
               same(x, y) for x, y in zip(outputs["B"], outputs["C"])))}
    per_h = lambda wall: 3600 * n / wall
    label = {"A": f"A in-process, {args.threads} threads, serial",
             "B": "B Ray, 1 thread × {slots} tasks, workers reused",
             "C": "C Ray, 1 thread × {slots} tasks, max_calls=1"}
    lines = [f"{n} jobs (configuration 4, {args.steps} steps × {args.batch} queries, "
             f"{', '.join(suite)}):", "",
             "| run | round | wall s | jobs/hour | Ray start s | overhead/job s | workers |",
             "|---|---|---|---|---|---|---|"]
    for r in runs:
        ray_cols = (f"{r['init_s']:.1f} | {r['overhead_per_job_s']:.1f} | {r['workers']}"
                    if r["run"] != "A" else "— | — | —")
        lines.append(f"| {label[r['run']].format(slots=r.get('slots'))} | {r['round'] + 1} | "
                     f"{r['wall_s']:.1f} | {per_h(r['wall_s']):.1f} | {ray_cols} |")
    lines += ["", (f"B and C weights bit-identical: {res['b_equals_c_bitwise']}. "
                   if args.fresh else "")
              + "Overhead per job = (slots × wall of the jobs − Σ the tasks' own wall) / jobs: "
              "worker start, imports, scheduling and idle slots at the end.", ""]
    md = f"$ {_common.command_line(argv)}\n\n" + "\n".join(lines)
    atomic_write_report(out, "bench_jobs", md, res)
    if _common.result_path(args) is not None:
        atomic_write_text(_common.result_path(args), md)
    print(md)
    return 0


if __name__ == "__main__":
    sys.exit(main())
