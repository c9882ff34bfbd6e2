"""A material library: every dataset of a folder trained with one budget (``neubtf train-suite``).

A suite folder holds one dataset per sub-directory, as ``neubtf generate
--preset all --out DIR`` or a folder of ``neubtf convert-ubo`` materials gives.
Every ``(dataset, configuration)`` is one :class:`~neubtf_mi.jobs.runner.Job`
writing ``<out>/weights/<material>-<config>.npz``; the results table
(material, configuration, PSNR, MB, seconds, status) is written as
``<out>/suite.md`` and ``<out>/suite.json``. A sub-directory that looks like a
dataset but is not a valid one becomes a ``failed`` row with the reason; the
other materials are trained all the same. Rerunning the command trains only
what is missing.
"""

from __future__ import annotations

from pathlib import Path

from ..atomic import atomic_write_report
from ..train.recipe import Recipe

#: A sub-directory with one of these is meant to be a dataset (and fails loudly if it is not one).
_DATASET_FILES = ("meta.json", "rgb.npy")


def list_datasets(root) -> dict[str, Path]:
    """``{name: directory}`` of the sub-directories of ``root`` that are meant to be
    datasets; they are validated by their jobs, not here."""
    root = Path(root)
    if not root.is_dir():
        raise FileNotFoundError(f"{root}: no such suite directory (one dataset per "
                                "sub-directory, e.g. from neubtf generate --preset all)")
    found = {p.name: p for p in sorted(root.iterdir())
             if p.is_dir() and any((p / f).exists() for f in _DATASET_FILES)}
    if not found:
        raise FileNotFoundError(f"{root}: contains no datasets (sub-directories with "
                                "meta.json)")
    return found


def suite_jobs(datasets: dict, out_dir, recipe: Recipe = Recipe(), configs=None,
               threads: int | None = None) -> list:
    """One job per ``(configuration, dataset)``: ``recipe`` with each of ``configs``
    (default: the recipe's own)."""
    from .job import Job
    out = Path(out_dir) / "weights"
    configs = configs or [recipe.model.config]
    return [Job.make(path, out / f"{name}-{c}.npz", recipe.with_config(c), threads=threads,
                     material=name)
            for c in configs for name, path in datasets.items()]


def train_suite(root, out_dir, *, recipe: Recipe = Recipe(), configs=None,
                threads: int | None = None, ray=None, progress: bool = True, log=None,
                **ray_options) -> dict:
    """Train every dataset under ``root`` with ``recipe`` (one run per configuration of
    ``configs``, default the recipe's); returns (and writes) the results."""
    from .runner import run_jobs
    jobs = suite_jobs(list_datasets(root), out_dir, recipe, configs, threads)
    rows = run_jobs(jobs, ray=ray, progress=progress, log=log, **ray_options)
    results = {"suite": str(Path(root).resolve()),
               "configs": list(dict.fromkeys(j.config for j in jobs)),
               "recipe": recipe.to_dict(), "options": recipe.train.to_dict(),
               "backend": "in-process" if ray is None else f"ray ({ray or 'local'})",
               "rows": [{k: v for k, v in r.items() if k != "traceback"} for r in rows]}
    write_reports(results, out_dir)
    return results


def markdown(results: dict) -> str:
    """The results table: material, configuration, PSNR, MB, seconds, status."""
    lines = ["| material | configuration | PSNR lin (dB) | PSNR sRGB (dB) | MB | seconds | "
             "status |", "|---|---|---|---|---|---|---|"]
    num = lambda v, fmt: "—" if v is None else format(v, fmt)
    for r in results["rows"]:
        status = r["status"] if r["status"] != "failed" else f"failed: {r['error']}"
        status = status.replace("|", "\\|").replace("\n", " ")
        name = r["config_name"] or "?"
        lines.append(f"| {r['material']} | {r['config']} ({name}) | "
                     f"{num(r['psnr_linear'], '.2f')} | {num(r['psnr_srgb'], '.2f')} | "
                     f"{num(r['mb'], '.3f')} | {num(r['seconds'], '.1f')} | {status} |")
    o = results["options"]
    lines += ["", f"Budget: {o['steps']} steps × {o['batch_size']} queries, seed {o['seed']}; "
              f"{results['backend']}. PSNR on the held-out directions; seconds of training "
              "(of the run that made the file, for 'done' rows: trained earlier, reused)."]
    return "\n".join(lines) + "\n"


def write_reports(results: dict, out_dir) -> tuple[Path, Path]:
    return atomic_write_report(out_dir, "suite", markdown(results), results)
