"""Training jobs and the one place that runs them, in this process or on Ray.

A :class:`Job` is everything that fixes one training run: a dataset directory,
a poster configuration with model overrides, :class:`TrainOptions`, the
weights file to write, and how many Dr.Jit threads it runs on. ``neubtf
ablate``, ``neubtf train-suite``, ``scripts/shipped_materials.py`` and the
sweeps build lists of jobs and hand them to :func:`run_jobs`::

    from neubtf_mi.jobs import Job, run_jobs
    jobs = [Job.make("data/bricks", "out/bricks-4.npz", 4, steps=1000)]
    rows = run_jobs(jobs)                       # in-process (the default)
    rows = run_jobs(jobs, ray=True)             # a local Ray instance sized to this machine
    rows = run_jobs(jobs, ray="auto")           # an existing cluster (also "ray://host:port")

Each job gives back a *row*: a JSON-able dict with its status (``trained``,
``done`` when a finished weights file of the same run was already there, or
``failed`` with the error), PSNR, MB, seconds and where it ran. Nothing is lost
and nothing is repeated:

* the weights file is written atomically by :func:`~neubtf_mi.train.trainer.train`;
  a job whose file holds a finished run of the same configuration and options is
  not run again, so rerunning a command finishes only what is missing;
* a job that is interrupted (Ctrl-C, a killed Ray worker that Ray retries)
  resumes from its checkpoint ``<stem>.ckpt.npz``, with bit-identical weights;
* a job that fails for a reason of its own (a malformed dataset, a bad option)
  becomes a ``failed`` row naming it; the other jobs go on.

The Ray back end is :mod:`neubtf_mi.jobs.ray_backend` (``pip install -e .[cluster]``).
"""

from __future__ import annotations

import sys
from pathlib import Path

from .job import Job, finished_row, run_job


# ----------------------------------------------------------------------------- many jobs

class InProcess:
    """The default back end: the jobs one after another in this process."""

    def run(self, jobs: list[Job]):
        """Yields ``(index, row)`` as jobs finish."""
        for i, job in enumerate(jobs):
            yield i, run_job(job)

    def close(self) -> None:
        pass


def backend_for(ray=None, **ray_options):
    """The back end named by ``ray``: None/False: :class:`InProcess`; True or "":
    a local Ray instance; a string: that Ray address (``auto``, ``host:port``,
    ``ray://host:port``); a back-end object is returned as is."""
    if ray is None or ray is False:
        return InProcess()
    if hasattr(ray, "run"):
        return ray
    from .ray_backend import RayBackend
    return RayBackend(address=None if ray is True or ray == "" else str(ray), **ray_options)


def run_jobs(jobs, *, ray=None, progress: bool = True, log=None, **ray_options) -> list[dict]:
    """Run ``jobs`` (a list of :class:`Job`) and return their rows in job order.

    Jobs whose output already holds their run are not run again (``done`` rows);
    ``ray`` picks the back end (:func:`backend_for`); ``log(text)`` gets one line
    per finished job. ``ray_options`` go to :class:`~neubtf_mi.jobs.ray_backend.RayBackend`.
    """
    jobs = list(jobs)
    names = [j.name for j in jobs]
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise ValueError(f"job names must be unique in a batch; repeated: {twice}")
    outputs = [str(Path(j.output)) for j in jobs]
    clash = sorted({o for o in outputs if outputs.count(o) > 1})
    if clash:
        raise ValueError(f"two jobs write the same output file: {clash}")
    rows: list[dict | None] = [None] * len(jobs)
    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=len(jobs), unit="job", desc="jobs", dynamic_ncols=True)
    if log is None:     # tqdm.write keeps the lines above the bar
        log = ((lambda text: tqdm.write(text, file=sys.stderr)) if bar is not None else
               (lambda text: print(text, file=sys.stderr, flush=True)))

    def finish(i, row):
        rows[i] = row
        log(describe(row))
        if bar is not None:
            bar.update(1)

    todo = []
    for i, job in enumerate(jobs):
        done = finished_row(job)
        if done is not None:
            finish(i, done)
        else:
            todo.append(i)
    backend = backend_for(ray, **ray_options) if todo else None
    try:
        if todo:
            for k, row in backend.run([jobs[i] for i in todo]):
                finish(todo[k], row)
    finally:
        if backend is not None:
            backend.close()
        if bar is not None:
            bar.close()
    return rows


def describe(row: dict) -> str:
    """One line per finished job, for logs."""
    head = f"[{row['name']}]"
    if row["status"] == "failed":
        return f"{head} FAILED: {row['error']}"
    what = "reusing" if row["status"] == "done" else "trained"
    where = row.get("where") or {}
    at = f" on {where.get('node_ip') or where.get('host')}" if where else ""
    return (f"{head} {what} {row['output']}{at}: PSNR {row['psnr_linear']:.2f} dB lin / "
            f"{row['psnr_srgb']:.2f} dB sRGB, {row['seconds']:.1f} s")


# ----------------------------------------------------------------------------- command line

def add_runner_arguments(parser, job_threads: bool = True) -> None:
    """``--ray [ADDRESS]``, ``--ray-node-ip`` and (``job_threads``) ``--job-threads``
    for commands that run many jobs (see :func:`runner_options`)."""
    g = parser.add_argument_group("where the jobs run (docs/cluster.md)")
    g.add_argument("--ray", nargs="?", const="", default=None, metavar="ADDRESS",
                   help="run the jobs as Ray tasks (pip install -e '.[cluster]'): with no "
                        "ADDRESS on a local Ray instance sized to this machine (or the cluster "
                        "in RAY_ADDRESS); 'auto', 'host:port' or 'ray://host:port': an "
                        "existing cluster. Default: one after another in this process")
    g.add_argument("--ray-node-ip", default=None, metavar="IP",
                   help="node address of a local Ray instance (default: $NEUBTF_RAY_NODE_IP, "
                        "else Ray's choice, the machine's network address); 127.0.0.1 keeps "
                        "every Ray server on loopback")
    if job_threads:
        g.add_argument("--job-threads", type=int, default=None, metavar="N",
                       help="Dr.Jit threads per job, and the CPUs a Ray task reserves "
                            "(default: 1 with --ray, else neubtf --threads)")


def runner_options(args) -> dict:
    """``run_jobs`` keyword arguments from :func:`add_runner_arguments`'s options
    (``--job-threads`` goes into each :class:`Job`'s ``threads``)."""
    threads = getattr(args, "job_threads", None)
    if threads is not None and threads < 1:
        raise ValueError(f"--job-threads {threads}: a job needs at least one thread")
    if args.ray is None:
        return {"ray": None}
    return {"ray": args.ray, "node_ip": args.ray_node_ip}
