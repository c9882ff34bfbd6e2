"""The fidelity suite: training recipes judged by renders against micro-geometry.

A default recipe (data design, loss, budget) must hold on materials and lights
it was not chosen on. The suite is a fixed set of generated materials
(:data:`MATERIALS`: diffuse, rough plastic GGX alpha 0.1 / 0.2 / 0.3, rough
conductor alpha 0.1 / 0.25; synthetic maps and a photograph), each validated
(:mod:`neubtf_mi.evaluate.validate`) at the view/light configurations of
:data:`SETUPS` (the default one, the mirror configuration where the half
vector is the normal, a grazing view, a grazing light). For every recipe
(:class:`~neubtf_mi.train.recipe.Recipe`: a built-in name or a file, e.g. the
experiments' ``experiments/*/recipes/*.toml``) it reports, per case, in scale-free
units:

* ``rel_rmse``: RMSE / mean of the reference after the validation's box filter;
* ``rel_rmse_pixel``: the same per rendered pixel (the detail a close-up shows);
* ``ratio``: mean neural / mean reference (a bias shows here first);
* the reference's own noise floor (a second seed) in the same units;
* the oracle (:mod:`neubtf_mi.evaluate.oracle`): the generator's exact BTF of the
  case's (light, view) pair on the flat plane, what a perfect fit would score;

and per material class the worst case and the median, with each recipe's
training time. Three stages, each skipping what a previous run finished:

1. the datasets, one per (material, data design: the recipe's ``data`` section),
   generated in this process under ``<out>/data``;
2. the training runs: :class:`~neubtf_mi.jobs.job.Job` s of
   :func:`~neubtf_mi.jobs.runner.run_jobs`, in this process or on Ray
   (``ray=``), writing ``<out>/weights/<material>-<recipe>.npz``;
3. the validation renders in this process; the micro-geometry's renders are
   kept in ``<out>/references`` (shared by the recipes), each case's numbers
   in ``<out>/cases/<material>-<recipe>-<setup>.json``.

``benchmarks/fidelity_suite.py`` is the command; docs/fidelity.md the manual.
"""

from __future__ import annotations

import dataclasses
import json
import statistics
import time
from dataclasses import dataclass
from pathlib import Path

from ..atomic import atomic_write_report, atomic_write_text
from ..train.recipe import Recipe

#: Material classes of the report, in order.
CLASSES = ("diffuse", "glossy", "conductor")


@dataclass(frozen=True)
class Material:
    """A generated suite material: maps (a preset's or ``"photo"``) on a base BSDF."""
    name: str
    maps: str                       # a preset name (neubtf_mi.data.presets) or "photo"
    bsdf: str                       # diffuse, roughplastic, roughconductor
    roughness: float = 0.3
    height_scale: float | None = None   # None: the preset's (photo: PHOTO_HEIGHT_SCALE)

    @property
    def kind(self) -> str:
        return {"diffuse": "diffuse", "roughplastic": "glossy",
                "roughconductor": "conductor"}[self.bsdf]


#: The photograph's height scale (as the glossy measurements of docs/fidelity.md).
PHOTO_HEIGHT_SCALE = 0.06

MATERIALS = (
    Material("bricks-diffuse", "bricks", "diffuse"),
    Material("photo-diffuse", "photo", "diffuse"),
    Material("bumps-plastic-0.1", "bumps", "roughplastic", 0.1),
    Material("photo-plastic-0.2", "photo", "roughplastic", 0.2),
    Material("rocks-plastic-0.2", "rocks", "roughplastic", 0.2),
    Material("weave-plastic-0.3", "weave", "roughplastic", 0.3),
    Material("grooves-conductor-0.25", "grooves", "roughconductor", 0.25),
    Material("rocks-conductor-0.1", "rocks", "roughconductor", 0.1),
)

#: View/light configurations ``name: (view, light)``, (theta, phi) in degrees.
#: ``mirror``: the view is the light's mirror direction (the highlight).
SETUPS = {
    "default": ((30.0, 60.0), (40.0, 210.0)),
    "mirror": ((40.0, 30.0), (40.0, 210.0)),
    "grazing-view": ((70.0, 60.0), (40.0, 210.0)),
    "grazing-light": ((30.0, 60.0), (75.0, 120.0)),
}


#: ``<recipe><SEED_SUFFIX><k>``: the recipe trained from seed ``k`` (:func:`with_seeds`).
SEED_SUFFIX = "-seed"


def with_seeds(recipes, seeds: int) -> list[Recipe]:
    """Each recipe, then the same recipe trained from seeds 1 .. ``seeds - 1`` (the
    initial weights and the batches; ``<name>-seed<k>``): recipes closer than the
    seed-to-seed spread of single cases (docs/fidelity.md) need several seeds to be
    ranked."""
    if seeds < 1:
        raise ValueError(f"seeds must be >= 1, got {seeds}")
    return [r.with_changes({"train.seed": k}, name=f"{r.name}{SEED_SUFFIX}{k}",
                           description=f"{r.name} from seed {k}")
            if k else r for r in recipes for k in range(seeds)]


@dataclass(frozen=True)
class SuiteOptions:
    """What every case shares: the data's size (unless a recipe's ``data`` sets it) and
    the validation render. The training is each recipe's."""
    resolution: int = 64            # texels per side
    lods: int = 1                   # levels generated (validation renders level 0)
    spp: int = 512                  # validation samples per pixel
    render: int = 128               # rendered pixels per side
    downsample: int = 4             # box filter of rel_rmse and ratio
    tiles: int = 4

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


# ----------------------------------------------------------------------------- maps

def photo_maps(resolution: int):
    """``(height, albedo)`` of matplotlib's sample photograph ``grace_hopper.jpg``:
    its Rec. 709 luma (of the sRGB-encoded values) as the height, its colours
    (linearised) as the albedo, resampled periodically to ``resolution``."""
    import matplotlib
    import numpy as np

    from ..color import srgb_to_linear
    from ..data.images import read_image, resample_periodic
    path = Path(matplotlib.get_data_path()) / "sample_data" / "grace_hopper.jpg"
    pixels, _, _ = read_image(path)
    height = pixels[..., :3] @ np.array([0.2126, 0.7152, 0.0722], np.float32)
    albedo = srgb_to_linear(pixels[..., :3])
    return (resample_periodic(height, resolution),
            np.clip(resample_periodic(albedo, resolution), 0, 1))


def generate_material(material: Material, out, options: SuiteOptions, data,
                      progress: bool = False) -> Path:
    """The dataset of ``material`` with the data design ``data`` (a recipe's
    :class:`~neubtf_mi.train.recipe.DataRecipe`) over the suite's ``options``."""
    from ..data.generate import generate, generate_preset
    common = {"resolution": options.resolution, "lods": options.lods, "progress": progress,
              "bsdf": material.bsdf, "roughness": material.roughness,
              **data.generator_kwargs()}
    if material.maps == "photo":
        height, albedo = photo_maps(common["resolution"])
        scale = material.height_scale or PHOTO_HEIGHT_SCALE
        return generate(height, albedo, out, height_scale=scale,
                        meta={"material": material.name,
                              "producer": {"photo": "matplotlib sample_data/grace_hopper.jpg"}},
                        **common)
    return generate_preset(material.maps, out, height_scale=material.height_scale,
                           meta={"material": material.name}, **common)


# ----------------------------------------------------------------------------- the run

def run_suite(out_dir, *, materials=MATERIALS, recipes=("default",), setups=None,
              options: SuiteOptions = SuiteOptions(), ray=None, threads: int | None = None,
              progress: bool = True, log=print, **ray_options) -> dict:
    """Generate, train and validate every (material, recipe); returns the results
    (also written as ``<out>/fidelity.md`` and ``.json``, :func:`write_reports`)."""
    from ..data.dataset import load_dataset
    from .job import Job
    from .runner import run_jobs
    out = Path(out_dir)
    setups = dict(SETUPS if setups is None else setups)
    recipes = [r if isinstance(r, Recipe) else Recipe.load(r) for r in recipes]
    material_of = {m.name: m for m in materials}
    recipe_of = {r.name: r for r in recipes}
    runs = [(m.name, r.name) for m in materials for r in recipes]
    # 1. data: one dataset per (material, data design), shared by the recipes using it
    datasets = {(m, r): out / "data" / f"{m}-{recipe_of[r].data.name}" for m, r in runs}
    for path, (m, r) in {path: run for run, path in datasets.items()}.items():
        if (path / "meta.json").is_file():
            load_dataset(path)                  # a broken folder fails here, by name
        else:
            log(f"generating {path}")
            generate_material(material_of[m], path, options, recipe_of[r].data,
                              progress=progress)
    jobs = [Job.make(datasets[(m, r)], out / "weights" / f"{m}-{r}.npz", recipe_of[r],
                     name=f"{m} {r}", material=m, threads=threads)
            for m, r in runs]
    rows = run_jobs(jobs, ray=ray, progress=progress, log=log, **ray_options)   # 2. training
    write_viewer(out, rows, log)
    cases = []
    for (m, r), row in zip(runs, rows):         # 3. validation
        for setup_name, view_light in setups.items():
            case = {"material": m, "kind": material_of[m].kind, "recipe": r,
                    "setup": setup_name, "train_seconds": row.get("seconds"),
                    "psnr_heldout": row.get("psnr_linear")}
            if row["status"] == "failed":
                cases.append({**case, "error": row["error"]})
                continue
            data = datasets[(m, r)]
            cases.append({**case, **validate_case(row["output"], data, view_light, options, out,
                                                  f"{m}-{r}-{setup_name}", log),
                          "oracle": oracle_case(data, view_light, options, out,
                                                f"{data.name}-{setup_name}")})
    results = {"options": options.to_dict(), "setups": setups,
               "materials": [dataclasses.asdict(m) | {"kind": m.kind} for m in materials],
               "recipes": [r.to_dict() for r in recipes],
               "backend": "in-process" if ray is None else f"ray ({ray or 'local'})",
               "cases": cases, "summary": summarise(cases)}
    write_reports(results, out)
    return results


def write_viewer(out: Path, rows: list[dict], log=print) -> Path | None:
    """``<out>/weights/viewer.html``: every trained material of the suite in the browser
    viewer (:mod:`neubtf_mi.render.viewer`), one switch between them, written again when
    a material was trained; None if none is or the page cannot hold them."""
    from ..render.viewer.page import write_page
    from ..render.viewer.shader import ShaderError
    trained = [r["output"] for r in rows if r["status"] != "failed"]
    page = out / "weights" / "viewer.html"
    if not trained or (page.is_file() and all(r["status"] == "done" for r in rows)):
        return None
    try:
        path = write_page(page, trained)
    except ShaderError as exc:           # beyond WebGL2's guaranteed limits: say so
        log(f"no viewer page: {exc}")
        return None
    log(f"wrote {path} (neubtf view: every trained material)")
    return path


def validate_case(weights, data, view_light, options: SuiteOptions, out: Path, name: str,
                  log=print) -> dict:
    """The numbers of one case (kept in ``<out>/cases/<name>.json`` and reused while
    the weights file and the render setup are unchanged)."""
    from ..evaluate.validate import validate
    setup = case_setup(view_light, options)
    cached = out / "cases" / f"{name}.json"
    # Reused only for the same weights file (its mtime) and the same render setup.
    stamp = {"weights_mtime_ns": Path(weights).stat().st_mtime_ns, "setup": _setup_record(setup)}
    kept = kept_numbers(cached, stamp)
    if kept is not None:
        return kept
    t0 = time.perf_counter()
    report = validate(weights, data, setup, progress=False, textured=False,
                      references=out / "references")
    numbers = {"neural": report["neural"], "noise_floor": report["noise_floor"],
               "mean_reference": report["mean"]["reference"],
               "validate_seconds": round(time.perf_counter() - t0, 1)}
    keep_numbers(cached, stamp, numbers)
    n = numbers["neural"]
    log(f"[{name}] rel. RMSE {n['rel_rmse']:.4f} (pixel {n['rel_rmse_pixel']:.4f}), "
        f"ratio {n['ratio']:.3f}; floor {numbers['noise_floor']['rel_rmse']:.4f}")
    return numbers


def _setup_record(setup) -> dict:
    """``setup`` as its JSON round trip (tuples become lists), to compare with a file's."""
    return json.loads(json.dumps(dataclasses.asdict(setup)))


def kept_numbers(cached: Path, stamp: dict):
    """The numbers kept in ``cached`` (:func:`keep_numbers`) if its stamp is ``stamp``,
    else None: a stage's result reused while what made it is unchanged."""
    if not cached.is_file():
        return None
    kept = json.loads(cached.read_text())
    return kept["numbers"] if {k: kept.get(k) for k in stamp} == stamp else None


def keep_numbers(cached: Path, stamp: dict, numbers):
    """Write ``numbers`` with their ``stamp`` (JSON-able) to ``cached``, atomically."""
    atomic_write_text(cached, json.dumps({**stamp, "numbers": numbers}, indent=1))
    return numbers


def case_setup(view_light, options: SuiteOptions):
    """The validation setup of a configuration ``(view, light)``."""
    from ..evaluate.validate import Setup
    view, light = view_light
    return Setup(view=tuple(view), light=tuple(light), tiles=options.tiles,
                 resolution=options.render, downsample=options.downsample, spp=options.spp)


def oracle_case(data, view_light, options: SuiteOptions, out: Path, name: str) -> dict:
    """The oracle's numbers (:mod:`neubtf_mi.evaluate.oracle`) for a dataset and a
    configuration: the data's, the same for every recipe trained on it. Kept in
    ``<out>/cases/oracle-<name>.json`` while the dataset and the setup are unchanged."""
    from ..data.geometry import MicroGeometry
    from ..evaluate.oracle import oracle_image
    from ..evaluate.validate import compare, reference_images, render_seed
    setup = case_setup(view_light, options)
    cached = out / "cases" / f"oracle-{name}.json"
    stamp = {"meta_mtime_ns": (Path(data) / "meta.json").stat().st_mtime_ns,
             "setup": _setup_record(setup)}
    kept = kept_numbers(cached, stamp)
    if kept is not None:
        return kept
    geometry = MicroGeometry.from_dataset(data)
    bounces = int(geometry.meta.get("effects", {}).get("interreflections", 0))
    refs = reference_images(geometry, setup, bounces, out / "references",
                            seeds=(render_seed(setup, 0), render_seed(setup, 1)))
    return keep_numbers(cached, stamp, compare(oracle_image(geometry, setup,
                                                            render_seed(setup, 4)),
                                               refs["reference"], setup))


# ----------------------------------------------------------------------------- report

def summarise(cases: list[dict]) -> list[dict]:
    """Per (recipe, class): worst and median of ``rel_rmse`` (box and pixel), worst
    ``|ratio - 1|`` (signed), the noise floor's worst, and the mean training time. A
    recipe trained from several seeds (:func:`with_seeds`) also gets a row over all of
    its seeds' cases, ``<recipe> (N seeds)``, after its last seed's."""
    out = []
    recipes = list(dict.fromkeys(c["recipe"] for c in cases))
    seeds = {}                                  # base recipe -> its seeds' recipe names
    for r in recipes:
        seeds.setdefault(base_recipe(r), []).append(r)
    for recipe in recipes:
        groups = [(recipe, {recipe})]
        family = seeds[base_recipe(recipe)]
        if len(family) > 1 and recipe == family[-1]:
            groups.append((f"{base_recipe(recipe)} ({len(family)} seeds)", set(family)))
        for label, names in groups:
            for kind in CLASSES:
                mine = [c for c in cases if c["recipe"] in names and c["kind"] == kind
                        and "neural" in c]
                if mine:
                    out.append(_summary_row(label, kind, mine, several=len(names) > 1))
    return out


def base_recipe(name: str) -> str:
    """The recipe a :func:`with_seeds` name was made from (``mse-seed1`` -> ``mse``)."""
    head, sep, k = name.rpartition(SEED_SUFFIX)
    return head if sep and k.isdigit() else name


def _summary_row(label: str, kind: str, mine: list[dict], several: bool) -> dict:
    box = [c["neural"]["rel_rmse"] for c in mine]
    pix = [c["neural"]["rel_rmse_pixel"] for c in mine]
    ratio = max((c["neural"]["ratio"] for c in mine), key=lambda r: abs(r - 1))
    worst = max(mine, key=lambda c: c["neural"]["rel_rmse"])
    seconds = {(c["material"], c["recipe"]): c["train_seconds"] for c in mine
               if c["train_seconds"] is not None}
    return {
        "recipe": label, "kind": kind, "cases": len(mine),
        "rel_rmse_worst": max(box), "rel_rmse_median": statistics.median(box),
        "worst_case": f"{worst['material']} @ {worst['setup']}"
                      + (f", {worst['recipe']}" if several else ""),
        "rel_rmse_pixel_worst": max(pix), "rel_rmse_pixel_median": statistics.median(pix),
        "ratio_worst": ratio,
        "floor_worst": max(c["noise_floor"]["rel_rmse"] for c in mine),
        "floor_pixel_worst": max(c["noise_floor"]["rel_rmse_pixel"] for c in mine),
        "oracle_worst": max(c["oracle"]["rel_rmse"] for c in mine),
        "oracle_pixel_worst": max(c["oracle"]["rel_rmse_pixel"] for c in mine),
        "train_seconds_mean": (sum(seconds.values()) / len(seconds)) if seconds else None,
    }


def markdown(results: dict) -> str:
    """The summary table, then every case."""
    o = results["options"]
    lines = [f"Suite: {len(results['materials'])} materials × {len(results['setups'])} "
             f"configurations; data {o['resolution']}², levels 0–{o['lods'] - 1} (unless a "
             f"recipe's data says otherwise); validation {o['render']}², {o['spp']} spp, "
             f"{o['tiles']} × {o['tiles']} tiles, {o['downsample']}× box; "
             f"{results['backend']}.", "",
             *(f"- recipe {r['name']}: configuration {r['model']['config']}, "
               f"{r['train']['steps']} × {r['train']['batch_size']}, loss {r['train']['loss']}"
               + (f"; {r['description']}" if r['description'] else "")
               for r in results["recipes"]), "",
             "| recipe | class | cases | rel. RMSE worst (case) | median | per pixel worst | "
             "median | ratio worst | floor worst (box / pixel) | oracle worst (box / pixel) "
             "| train s |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    num = lambda v, f=".3f": "—" if v is None else format(v, f)
    for s in results["summary"]:
        lines.append(f"| {s['recipe']} | {s['kind']} | {s['cases']} | "
                     f"**{s['rel_rmse_worst']:.3f}** ({s['worst_case']}) | "
                     f"{s['rel_rmse_median']:.3f} | {s['rel_rmse_pixel_worst']:.3f} | "
                     f"{s['rel_rmse_pixel_median']:.3f} | {s['ratio_worst']:.3f} | "
                     f"{s['floor_worst']:.3f} / {s['floor_pixel_worst']:.3f} | "
                     f"{s['oracle_worst']:.3f} / {s['oracle_pixel_worst']:.3f} | "
                     f"{num(s['train_seconds_mean'], '.0f')} |")
    lines += ["", "| material | recipe | setup | rel. RMSE | per pixel | ratio | floor | "
              "floor per pixel | oracle | oracle per pixel | held-out PSNR |",
              "|---|---|---|---|---|---|---|---|---|---|---|"]
    for c in results["cases"]:
        if "error" in c:
            lines.append(f"| {c['material']} | {c['recipe']} | {c['setup']} | failed: "
                         f"{c['error']} | | | | | | | |")
            continue
        n, f, o = c["neural"], c["noise_floor"], c["oracle"]
        lines.append(f"| {c['material']} | {c['recipe']} | {c['setup']} | {n['rel_rmse']:.4f} | "
                     f"{n['rel_rmse_pixel']:.4f} | {n['ratio']:.3f} | {f['rel_rmse']:.4f} | "
                     f"{f['rel_rmse_pixel']:.4f} | {o['rel_rmse']:.4f} | "
                     f"{o['rel_rmse_pixel']:.4f} | {num(c['psnr_heldout'], '.2f')} |")
    views = "; ".join(f"{k}: view {v[0][0]:g},{v[0][1]:g} light {v[1][0]:g},{v[1][1]:g}"
                      for k, v in results["setups"].items())
    lines += ["", f"Configurations (θ, φ in degrees): {views}.",
              "Relative RMSE = RMSE / mean of the reference; ratio = neural mean / reference "
              "mean; floor = the reference against itself with another seed; oracle = the "
              "generator's exact BTF of the pair on the flat plane (a perfect fit)."]
    return "\n".join(lines) + "\n"


#: The issue's goals per class: (box rel. RMSE, |ratio - 1|, per-pixel rel. RMSE).
GOALS = {"diffuse": (0.025, 0.015, 0.10), "glossy": (0.06, 0.03, 0.20)}


def plot(results: dict, path) -> Path:
    """PNG (atomic): per material, each recipe's relative RMSE (box and per pixel) and
    mean ratio at every configuration, the goals of its class dashed."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..atomic import atomic_savefig
    cases = [c for c in results["cases"] if "neural" in c]
    materials = list(dict.fromkeys(c["material"] for c in cases))
    recipes = list(dict.fromkeys(c["recipe"] for c in cases))
    kinds = {c["material"]: c["kind"] for c in cases}
    fig, axes = plt.subplots(3, 1, figsize=(max(8, 1.3 * len(materials)), 8.5), sharex=True)
    width = 0.8 / len(recipes)
    markers = "osD^v<>"
    for r, recipe in enumerate(recipes):
        for x, material in enumerate(materials):
            mine = [c for c in cases if c["recipe"] == recipe and c["material"] == material]
            pos = [x - 0.4 + width * (r + 0.5)] * len(mine)
            for ax, key in zip(axes, ("rel_rmse", "rel_rmse_pixel", "ratio")):
                ax.scatter(pos, [c["neural"][key] for c in mine], s=18, color=f"C{r}",
                           marker=markers[r % len(markers)],
                           label=recipe if x == 0 and key == "ratio" else None)
    for x, material in enumerate(materials):
        goal = GOALS.get(kinds[material])
        if goal is None:
            continue
        for ax, y in ((axes[0], [goal[0]]), (axes[1], [goal[2]]),
                      (axes[2], [1 - goal[1], 1 + goal[1]])):
            for value in y:
                ax.hlines(value, x - 0.45, x + 0.45, colors="grey", linestyles="dashed", lw=1)
    axes[0].set_ylabel("rel. RMSE, box")
    axes[1].set_ylabel("rel. RMSE, per pixel")
    for ax in axes[:2]:     # errors span 0.02 to > 1 across classes
        ax.set_yscale("log")
    axes[2].set_ylabel("mean ratio")
    axes[2].axhline(1, color="black", lw=0.5)
    axes[2].legend(fontsize=8, ncol=len(recipes))
    axes[2].set_xticks(range(len(materials)), materials, rotation=25, ha="right", fontsize=8)
    for ax in axes:
        ax.grid(axis="y", alpha=0.3)
    fig.suptitle("fidelity suite: every configuration of every material (goals dashed)",
                 fontsize=10)
    atomic_savefig(fig, path, dpi=90)
    plt.close(fig)
    return Path(path)


def write_reports(results: dict, out_dir) -> tuple[Path, Path]:
    plot(results, Path(out_dir) / "fidelity.png")
    return atomic_write_report(out_dir, "fidelity", markdown(results), results)
