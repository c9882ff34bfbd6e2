"""The poster's ablation (Table 1): configurations 1-4 on a suite of materials, and 5 beside them.

For every ``(material, configuration)`` it trains a neural BTF with the same
:class:`~neubtf_mi.train.recipe.Recipe` (:data:`ABLATION_RECIPE` unless told
otherwise: the ``poster`` recipe at a quick budget), evaluates PSNR on the held-out
directions, and records memory (MB), inference speed (``model.eval`` on
512 x 512 queries, it/s) and training speed (steps/s). The runs are jobs of
:func:`~neubtf_mi.jobs.runner.run_jobs`, in this process or on Ray (``--ray``).
They write their weights under ``<out>/weights/``; a finished run is reused
and an interrupted one resumes from its checkpoint, so an interrupted ablation
restarts where it stopped.
"""

from __future__ import annotations

import platform
from pathlib import Path

from ..model import NeuralBTF, config_name, poster_config
from ..model.config import config_key
from ..atomic import atomic_write_report
from ..evaluate.network_speed import inference_speed
from ..train.recipe import BUILTIN, Recipe

#: The poster's Table 1 (PSNR per material, MB, it/s on an RTX 3080 Ti).
POSTER_MATERIALS = ("wool2", "wool1", "shell", "rock", "foam",
                    "carpet07", "carpet11", "fabric01", "leather08", "leather11")
POSTER_TABLE = {
    1: {"psnr": (30.752, 39.734, 35.025, 32.811, 30.320, 34.473, 33.636, 31.278, 30.808, 32.648),
        "mb": 19.6, "it_per_s": 118.6},
    2: {"psnr": (33.022, 43.113, 37.679, 34.524, 32.430, 35.459, 34.588, 32.353, 32.598, 33.892),
        "mb": 19.6, "it_per_s": 111.6},
    3: {"psnr": (30.956, 39.953, 34.807, 32.868, 29.774, 35.433, 35.038, 31.945, 32.139, 32.951),
        "mb": 11.2, "it_per_s": 152.3},
    4: {"psnr": (33.178, 42.549, 37.237, 34.073, 32.158, 36.704, 36.283, 33.234, 33.030, 34.600),
        "mb": 11.2, "it_per_s": 140.7},
}

#: Presets of the default suite (``neubtf generate --preset``).
DEFAULT_SUITE = ("bricks", "bumps", "grooves", "leather", "weave")

#: What ``neubtf ablate`` changes of the ``poster`` recipe by default: a quick budget
#: for 2 CPU cores (docs/ablation.md, "Budget") and a small generated suite. The model
#: and the loss stay the poster's, so the ablation reproduces the poster's trends.
ABLATION_BUDGET = {"train.steps": 300, "train.batch_size": 1 << 14, "train.lr": None,
                   "data.resolution": 32, "data.directions": 192, "data.spp": 16,
                   "data.lods": 3, "data.per_texel": False}
ABLATION_RECIPE = BUILTIN["poster"].with_changes(
    ABLATION_BUDGET, name="ablation",
    description="the poster recipe at neubtf ablate's quick budget")


def find_suite(root, materials=None) -> dict[str, Path]:
    """``{name: dataset dir}`` for the sub-directories of ``root`` that are datasets
    (:func:`~neubtf_mi.jobs.suite.list_datasets`), or for ``materials`` of them.
    Each dataset is validated by its run: a malformed one fails its runs only."""
    from .suite import list_datasets
    found = list_datasets(root)
    if materials:
        missing = [m for m in materials if m not in found]
        if missing:
            raise FileNotFoundError(f"{root}: no dataset for {missing} (has {sorted(found)})")
        found = {m: found[m] for m in materials}
    return found


def generate_suite(root, materials=DEFAULT_SUITE, data=ABLATION_RECIPE.data,
                   progress=False) -> dict[str, Path]:
    """Render the presets that ``root`` does not have yet with the generator options
    ``data`` (a :class:`~neubtf_mi.train.recipe.DataRecipe`); returns :func:`find_suite`."""
    from ..data.generate import generate_preset
    root = Path(root)
    for name in materials:
        if not (root / name / "meta.json").is_file():
            generate_preset(name, root / name, progress=progress, **data.generator_kwargs())
    return find_suite(root, materials)


def run_ablation(suite: dict, out_dir, *, configs=(1, 2, 3, 4, 5),
                 recipe: Recipe = ABLATION_RECIPE,
                 speed_queries: int = 512 * 512, progress: bool = False, log=None,
                 ray=None, threads: int | None = None, **ray_options) -> dict:
    """Train every configuration on every material of ``suite``; returns the results
    dict (also written, with the Markdown table, by :func:`write_reports`).

    The runs are :class:`~neubtf_mi.jobs.runner.Job` s of :func:`~neubtf_mi.jobs.runner.run_jobs`
    (in this process, or on Ray with ``ray``; ``threads``: Dr.Jit threads per run).
    A run that fails (e.g. a malformed dataset) is listed under ``"failed"`` and
    left out of its row's means; the others go on.
    """
    from ..model import weights as weights_io
    from .job import Job
    from .runner import run_jobs
    out_dir = Path(out_dir)
    jobs = [Job.make(path, out_dir / "weights" / f"{material}-{config_key(which)}.npz",
                     recipe.with_config(which),
                     name=f"{material} {config_name(poster_config(which))}",
                     material=material, threads=threads)
            for which in configs for material, path in suite.items()]
    done = dict(zip(((j.material, j.config) for j in jobs),
                    run_jobs(jobs, ray=ray, progress=progress, log=log, **ray_options)))
    rows, failed = [], []
    materials = list(suite)
    for which in configs:
        base = poster_config(which)
        row = {"config": config_key(which), "name": config_name(base),
               "sin": base.activation == "sine", "cat": base.pyramid_mode == "cat",
               "lobe": base.lobe,
               "psnr": {}, "psnr_srgb": {}, "train_steps_per_s": {}, "seconds": {}}
        last = None
        for material in materials:
            r = done[(material, config_key(which))]
            if r["status"] == "failed":
                failed.append({"material": material, "config": row["config"],
                               "error": r["error"]})
                continue
            last = r
            row["psnr"][material] = r["psnr_linear"]
            row["psnr_srgb"][material] = r["psnr_srgb"]
            row["train_steps_per_s"][material] = r["steps_per_s_warm"] or r["steps_per_s"]
            row["seconds"][material] = r["seconds"]
        row["mb"] = last["mb"] if last else None
        row["inference"], row["it_per_s"] = None, None
        if last is not None:     # inference speed here, on the last material's weights
            model = weights_io.load(last["output"])
            top = max(model.lod_range)
            row["inference"] = inference_speed(model, speed_queries,
                                               lod=("uniform", 0.0, top) if top > 0 else 0.0)
            row["it_per_s"] = row["inference"]["it_per_s"]
            row["mb_at_512"] = NeuralBTF(   # the poster's scale: 512², both modules
                model.cfg.replace(resolution=512, levels=None, parallax=True)).megabytes
        else:
            row["mb_at_512"] = NeuralBTF(base.replace(resolution=512, parallax=True)).megabytes
        for key, src in (("mean_psnr", "psnr"), ("mean_psnr_srgb", "psnr_srgb"),
                         ("mean_train_steps_per_s", "train_steps_per_s")):
            vals = list(row[src].values())
            row[key] = sum(vals) / len(vals) if vals else None
        rows.append(row)
    import drjit as dr
    import mitsuba as mi
    from ..variant import is_llvm
    backend = ("LLVM (CPU)" if is_llvm() else "CUDA (GPU)") + (
        f", Ray ({ray or 'local'})" if ray is not None else "")
    return {"materials": materials, "datasets": {m: str(p) for m, p in suite.items()},
            "recipe": recipe.to_dict(), "options": recipe.train.to_dict(), "rows": rows,
            "failed": failed, "speed_queries": speed_queries,
            "machine": {"threads": threads or (1 if ray is not None else dr.thread_count()),
                        "cpu": platform.processor() or platform.machine(),
                        "variant": mi.variant(), "backend": backend},
            "poster": {"materials": POSTER_MATERIALS, "table": POSTER_TABLE}}



def markdown_table(results: dict) -> str:
    """The results in the poster's Table 1 shape (plus sRGB PSNR and training speed)."""
    mats = results["materials"]
    head = ("| # | Sin | Cat | Lobe | " + " | ".join(mats) + " | mean | MB | MB @512² | it/s "
            "| train steps/s |")
    sep = "|" + "---|" * (len(mats) + 9)
    lines = ["PSNR (dB) on held-out directions, linear RGB (peak 1):", "", head, sep]
    yes = lambda b: "✓" if b else "✗"
    num = lambda v, fmt=".2f": "failed" if v is None else format(v, fmt)
    for r in results["rows"]:
        lines.append(f"| {r['config']} | {yes(r['sin'])} | {yes(r['cat'])} | "
                     f"{yes(r.get('lobe', False))} | "
                     + " | ".join(num(r['psnr'].get(m)) for m in mats)
                     + f" | **{num(r['mean_psnr'])}** | {num(r['mb'], '.3f')} | "
                       f"{r['mb_at_512']:.1f} | {num(r['it_per_s'])} | "
                       f"{num(r['mean_train_steps_per_s'])} |")
    lines += ["", "PSNR (dB), clamped sRGB-encoded RGB:", "",
              "| # | " + " | ".join(mats) + " | mean |", "|" + "---|" * (len(mats) + 2)]
    for r in results["rows"]:
        lines.append(f"| {r['config']} | " + " | ".join(num(r['psnr_srgb'].get(m)) for m in mats)
                     + f" | **{num(r['mean_psnr_srgb'])}** |")
    o = results["options"]
    lr = o["lr"] if o["lr"] is not None else "1e-3 (Sin) / 3e-3 (ReLU)"
    lines += ["", f"Budget: {o['steps']} steps × {o['batch_size']} queries, lr {lr} "
              f"({o['schedule']}), seed {o['seed']}; {results['machine']['threads']} thread(s), "
              f"{results['machine']['backend']}; it/s = model.eval calls per second on "
              f"{results['speed_queries']} queries (random uv, directions and level); train "
              "steps/s after the first (compiling) step."]
    model = results["recipe"]["model"]
    extra = {f"model.{k}": v for k, v in model.items() if k != "config" and v is not None}
    extra.update({f"train.{k}": o[k] for k in ("blur_anneal", "loss")
                  if o[k] != getattr(ABLATION_RECIPE.train, k)})
    if extra:
        lines.append("Beyond the poster: " + ", ".join(f"{k} = {v}" for k, v in extra.items()) + ".")
    for f in results.get("failed", []):
        lines.append(f"Failed: {f['material']}, configuration {f['config']}: {f['error']} "
                     "(means over the other materials).")
    return "\n".join(lines) + "\n"


def write_reports(results: dict, out_dir) -> tuple[Path, Path]:
    return atomic_write_report(out_dir, "ablation", markdown_table(results), results)
