"""One training job: what fixes a run (:class:`Job`), and running it here (:func:`run_job`).

A job gives back a *row*: a JSON-able dict with its status (``trained``,
``done`` when a finished weights file of the same run was already there, or
``failed`` with the error), PSNR, MB, seconds and where it ran. Many jobs run
through :func:`neubtf_mi.jobs.runner.run_jobs`, in this process or on Ray.
"""

from __future__ import annotations

import dataclasses
import os
import socket
import time
import traceback
from dataclasses import dataclass
from pathlib import Path

from ..atomic import atomic_write_text
from ..train.recipe import Recipe
from ..train.trainer import TrainOptions

#: Row statuses. ``done``: the output already held this run (skipped).
STATUSES = ("trained", "done", "failed")


@dataclass(frozen=True)
class Job:
    """One training run: a recipe on a dataset. Paths are absolute (a Ray task may run
    elsewhere)."""

    name: str                       # unique in a batch, e.g. "bricks-4"
    dataset: str                    # dataset directory
    output: str                     # weights file (.npz); its checkpoint sits beside it
    recipe: Recipe = Recipe()       # what is trained (its data section is not used here)
    threads: int | None = None      # Dr.Jit threads; None: leave the process's setting
    variant: str | None = None      # Mitsuba variant; None: the driver's (or the default)
    eval_every: int | None = None   # None: steps // 4
    checkpoint_every: int | None = None   # None: steps // 4
    material: str = ""              # label in tables; default: the dataset's directory name

    @classmethod
    def make(cls, dataset, output, recipe="default", *, name=None, material=None, threads=None,
             eval_every=None, checkpoint_every=None, **train_changes) -> "Job":
        """A job with absolute paths and the driver's variant. ``recipe`` as for
        :func:`~neubtf_mi.train.trainer.train` (a :class:`Recipe`, a recipe name or file,
        a configuration 1-5); ``train_changes``: fields of its ``train`` section
        (``steps=1000``)."""
        from ..train.trainer import as_recipe
        recipe = as_recipe(recipe, **train_changes)
        dataset = Path(dataset).resolve()
        material = material or dataset.name
        return cls(name=name or f"{material}-{recipe.model.config}", dataset=str(dataset),
                   output=str(Path(output).resolve()), recipe=recipe, threads=threads,
                   variant=_driver_variant(), material=material, eval_every=eval_every,
                   checkpoint_every=checkpoint_every)

    @property
    def config(self) -> int:
        """The poster configuration the job trains (``recipe.model.config``)."""
        return self.recipe.model.config

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["recipe"] = self.recipe.to_dict()
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "Job":
        return cls(**{**d, "recipe": Recipe.from_dict(d["recipe"], f"job {d.get('name')}")})

    def every(self) -> tuple[int, int]:
        quarter = max(1, self.recipe.train.steps // 4)
        return self.eval_every or quarter, self.checkpoint_every or quarter


def _driver_variant() -> str:
    import mitsuba as mi
    from ..variant import DEFAULT_VARIANT, is_supported
    v = mi.variant()
    return v if is_supported(v) else DEFAULT_VARIANT


# ----------------------------------------------------------------------------- one job

def matches_run(path, opts: TrainOptions, cfg) -> bool:
    """Whether the weights file ``path`` is a finished run of ``cfg`` with ``opts``.

    Both sides are compared with defaults filled in, so a file written before
    an option existed matches a run that leaves the option at its default.
    """
    from ..model import weights as weights_io
    from ..model.config import ModelConfig
    try:
        head = weights_io.info(path)
        theirs_cfg = ModelConfig.from_dict(head["config"]).to_dict()
        theirs_opts = TrainOptions(**head["info"].get("training", {})).to_dict()
    except (ValueError, TypeError, OSError):
        return False
    return theirs_cfg == cfg.to_dict() and theirs_opts == opts.to_dict()


def _resolve(job: Job, check_values: bool = False):
    """``(dataset, cfg, opts)`` of a job; raises the dataset's own error.
    ``check_values``: also scan the images for NaN/negative values (before training)."""
    from ..data import load_dataset
    dataset = load_dataset(job.dataset, check_values=check_values)
    cfg = job.recipe.model_config(dataset)
    return dataset, cfg, job.recipe.options(cfg)


def _row(job: Job, status: str, info: dict | None = None, cfg=None, error=None) -> dict:
    from ..model import NeuralBTF, config_name, poster_config
    info = info or {}
    try:
        name = config_name(cfg if cfg is not None else poster_config(job.config))
    except ValueError:      # an unknown configuration: the job's error says so
        name = None
    return {"name": job.name, "material": job.material, "config": job.config,
            "config_name": name,
            "dataset": job.dataset, "output": job.output, "status": status,
            "psnr_linear": info.get("psnr_linear"), "psnr_srgb": info.get("psnr_srgb"),
            "per_lod": info.get("per_lod"),
            "mb": NeuralBTF(cfg).megabytes if cfg is not None else None,
            "seconds": info.get("seconds"), "steps_per_s": info.get("steps_per_s"),
            "steps_per_s_warm": info.get("steps_per_s_warm"),
            "resumed_from": info.get("resumed_from"), "error": error}


def failed_row(job: Job, exc: BaseException, cfg=None) -> dict:
    row = _row(job, "failed", cfg=cfg, error=f"{type(exc).__name__}: {exc}")
    row["traceback"] = "".join(traceback.format_exception(type(exc), exc, exc.__traceback__))
    return row


def finished_row(job: Job, resolved=None) -> dict | None:
    """The ``done`` row of a job whose output already holds its run, else None
    (also None when the dataset cannot be read: running the job reports why).
    ``resolved``: the job's ``(dataset, cfg, opts)`` when already known."""
    from ..model import weights as weights_io
    try:
        _, cfg, opts = resolved or _resolve(job)
    except Exception:    # noqa: BLE001  (the job itself reports its dataset's error)
        return None
    if not matches_run(job.output, opts, cfg):
        return None
    return _row(job, "done", weights_io.info(job.output)["info"], cfg)


def running_path(job: Job) -> Path:
    """``<stem>.running.json`` next to the output: who runs the job now (host, pid,
    Ray node), rewritten on every attempt and removed when the job ends."""
    out = Path(job.output)
    return out.with_name(out.stem + ".running.json")


def run_job(job: Job, where: dict | None = None) -> dict:
    """Run one job in this process and return its row (never raises for the job's
    own errors; Ctrl-C and a dying process do propagate).

    Sets the job's Mitsuba variant and Dr.Jit thread count first: a Ray worker
    process runs many jobs one after another and keeps both between them.
    The thread count is restored afterwards, so a job does not change the
    caller's process for what it does next.
    """
    import json

    import drjit as dr
    t0 = time.perf_counter()
    where = {"host": socket.gethostname(), "pid": os.getpid(), **(where or {})}
    cfg = None
    threads_before = dr.thread_count()
    try:
        from ..variant import DEFAULT_VARIANT, set_variant
        set_variant(job.variant or DEFAULT_VARIANT)
        if job.threads is not None:
            dr.set_thread_count(job.threads)
        from ..train.trainer import train
        dataset, cfg, opts = resolved = _resolve(job, check_values=True)
        done = finished_row(job, resolved)
        if done is not None:
            return {**done, "where": where, "wall_s": time.perf_counter() - t0}
        marker = running_path(job)
        atomic_write_text(marker, json.dumps({"job": job.name, **where, "since": time.time()}))
        try:
            eval_every, checkpoint_every = job.every()
            result = train(dataset, job.recipe, output=job.output,
                           eval_every=eval_every, checkpoint_every=checkpoint_every)
        finally:
            marker.unlink(missing_ok=True)
        row = _row(job, "trained", result.info, cfg)
    except Exception as exc:    # noqa: BLE001  (a job's own failure is its row, not ours)
        row = failed_row(job, exc, cfg)
    finally:
        # Dr.Jit pitfall: the thread count is process-wide, and at 1 thread Mitsuba
        # 3.9.1's EXR reader (mi.Bitmap on an .exr) never returns (measured): a
        # one-thread job must not leave its caller at one thread.
        if dr.thread_count() != threads_before:
            dr.set_thread_count(threads_before)
    return {**row, "where": where, "wall_s": time.perf_counter() - t0}
