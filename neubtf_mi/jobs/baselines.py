"""The fidelity suite's baselines: what a user would pick instead, at equal bytes.

For a suite material (:data:`neubtf_mi.jobs.fidelity.MATERIALS`) with its default
dataset and trained neural weights (what :func:`~neubtf_mi.jobs.fidelity.run_suite`
leaves under ``<out>/data`` and ``<out>/weights``), :func:`baseline_cases` makes and
validates, on the suite's configurations and with its render settings and shared
reference renders (the neural families' numbers are the suite's own validation cases;
all are timed side by side):

* ``neural`` (the suite's ``default`` recipe) and ``neural-<recipe>`` (any other
  recipe the suite trained, e.g. configuration 5's);
* ``table-1x``, ``table-4x``, ``table-16x``: the material's full table (the
  generator's 81 x 81 UBO2003 pairs at the suite's resolution, ``<out>/data/<material>
  -table81``; :data:`TABLE_DATA`) factorised (``neubtf factorise``) to the first neural
  model's bytes in memory, 4x and 16x them, rendered by the ``btftable`` BSDF;
* ``table-full``: the table itself (the interpolation's own error);
* ``pbr``: ``neubtf fit-pbr`` on the default dataset, rendered from its exported
  ``material.xml``: ``normalmap`` around ``roughconductor`` for a conductor, around
  ``roughplastic`` otherwise (:data:`PBR_BSDF`).

Each row carries the bytes counted alike for every family
(:func:`neubtf_mi.evaluate.baselines.storage`) and the render time of the family on the
validation plane as a ratio to ``diffuse`` (:func:`~neubtf_mi.evaluate.render_bench.
bench_materials`, what ``neubtf bench --materials`` prints), every family of a material
timed in one run. ``benchmarks/baselines.py`` is the command; docs/baselines.md the
results.
"""

from __future__ import annotations

import json
from pathlib import Path

from .fidelity import keep_numbers, kept_numbers

#: Generator options of a material's full table (with the suite's resolution and lods).
TABLE_DATA = {"distribution": "ubo2003", "directions": 6561, "per_texel": False,
              "test_fraction": 0.0}
#: Factors on the neural model's bytes of the factorised tables.
FACTORS = (1, 4, 16)
#: The PBR fit's budget.
PBR_STEPS = 1500
#: The stock BSDF under ``normalmap`` of a material kind's PBR fit (else roughplastic).
PBR_BSDF = {"conductor": "roughconductor"}
#: The render-time measurement of every family (``neubtf bench --materials``'s defaults).
BENCH = {"spp": 16, "res": 128, "repeats": 3}


def table_dataset(material, out, options, log=print) -> Path:
    """``<out>/data/<material>-table81``: the material's full table (generated once)."""
    from ..data.dataset import load_dataset
    from ..data.generate import generate, generate_preset
    from .fidelity import PHOTO_HEIGHT_SCALE, photo_maps
    path = Path(out) / "data" / f"{material.name}-table81"
    if (path / "meta.json").is_file():
        load_dataset(path, check_values=False)
        return path
    log(f"generating {path}")
    # The suite's generate_material with this data design, spelled out (the suite's
    # data designs are its recipes'; this one is not a recipe).
    common = {"resolution": options.resolution, "lods": 1, "progress": False,
              "bsdf": material.bsdf, "roughness": material.roughness,
              "meta": {"material": material.name}, **TABLE_DATA}
    if material.maps == "photo":
        height, albedo = photo_maps(options.resolution)
        return generate(height, albedo, path,
                        height_scale=material.height_scale or PHOTO_HEIGHT_SCALE, **common)
    return generate_preset(material.maps, path, height_scale=material.height_scale, **common)


def pbr_material(material, data, out, log=print) -> Path:
    """``<out>/pbr/<material>``: ``fit-pbr`` of the default dataset (fitted once: reused
    while its ``fit.json`` records these options)."""
    from ..data.dataset import load_dataset
    from ..train.pbr_fit import PBROptions, fit_pbr
    path = Path(out) / "pbr" / material.name
    options = PBROptions(bsdf=PBR_BSDF.get(material.kind, "roughplastic"), steps=PBR_STEPS)
    record = path / "fit.json"
    if (path / "material.xml").is_file() and record.is_file() and \
            json.loads(record.read_text()).get("options") == options.to_dict():
        return path
    log(f"fitting {path}")
    result = fit_pbr(load_dataset(data), options, output=path)
    log(f"  held-out rel. RMSE {result.info['heldout_rel_rmse']:.4f}, "
        f"{result.info['seconds']:.0f} s")
    return path


def baseline_cases(material, data, neural: dict, options, out, setups: dict,
                   log=print) -> list[dict]:
    """The baseline rows of ``material`` (module doc); ``data``: its default dataset;
    ``neural``: ``{family: weights file}`` (the tables are sized on the first);
    ``options``: the suite's ``SuiteOptions``; ``setups``: ``{name: (view, light)}``.
    A neural family's rows are the suite's cases of its weights (rendered here only
    when missing); every other family's are kept in
    ``<out>/cases/baselines-<material>-<family>.json``, reused while its file and the
    setups and options are unchanged; the render times in
    ``<out>/cases/speed-<material>.json``, while every family's file is."""
    from ..variant import ensure_variant
    ensure_variant()                    # before render_bench: it defines the plugins
    from ..evaluate.baselines import baseline_rows, make_tables, storage
    from ..evaluate.render_bench import bench_materials, material_bsdf
    out = Path(out)
    families = {f: ("neural", Path(w)) for f, w in neural.items()}
    tables = make_tables(table_dataset(material, out, options, log),
                         storage("neural", next(iter(neural.values())))["memory"],
                         out / "tables" / material.name, FACTORS)
    families |= {f"table-{k}x": ("table", tables[f"table-{k}x"]) for k in FACTORS}
    families["table-full"] = ("table", tables["table-full"])
    families["pbr"] = ("pbr", pbr_material(material, data, out, log))
    files = {f: [str(p), Path(p).stat().st_mtime_ns] for f, (_, p) in families.items()}
    common = {"setups": {k: list(map(list, v)) for k, v in setups.items()},
              "options": json.loads(json.dumps(options.to_dict()))}
    cases = out / "cases"
    rows = []
    for family, weights in neural.items():      # the suite's own validation of it
        rows += _neural_rows(material, family, Path(weights), data, options, out, setups,
                             log)
    for family, file in files.items():
        if family in neural:
            continue
        stamp = {"file": file, **common}
        cached = cases / f"baselines-{material.name}-{family}.json"
        kept = kept_numbers(cached, stamp)
        rows += kept if kept is not None else keep_numbers(cached, stamp, baseline_rows(
            material.name, data, {family: families[family]}, setups, out,
            suite_options=options, log=log))
    speed_stamp = {"files": files, "bench": BENCH}
    speed = kept_numbers(cases / f"speed-{material.name}.json", speed_stamp)
    if speed is None:
        log(f"[{material.name}] timing {len(families)} families on the plane")
        speed = keep_numbers(cases / f"speed-{material.name}.json", speed_stamp, bench_materials(
            {f: material_bsdf(p, kind) for f, (kind, p) in families.items()}, **BENCH))
    for r in rows:
        r["kind"] = material.kind
        r["render_over_diffuse"] = {m: v["materials"][r["family"]]["over_diffuse"]
                                    for m, v in speed["modes"].items()}
    return rows


def _neural_rows(material, family: str, weights: Path, data, options, out, setups: dict,
                 log=print) -> list[dict]:
    """A neural family's rows: the suite's validation cases of ``weights`` (its
    ``<out>/weights/<material>-<recipe>.npz``, so the cases ``<material>-<recipe>-<setup>``
    that :func:`~neubtf_mi.jobs.fidelity.run_suite` renders and keeps), not rendered
    again."""
    from ..evaluate.baselines import storage, table_row
    from .fidelity import validate_case
    size = storage("neural", weights)
    rows = []
    for name, view_light in setups.items():
        numbers = validate_case(weights, data, view_light, options, out,
                                f"{weights.stem}-{name}", log)
        rows.append(table_row(material.name, family, name, size, numbers["neural"],
                              numbers["noise_floor"]))
    return rows


def markdown(rows: list[dict]) -> str:
    """The equal-bytes table (per material and family: bytes, worst and median relative
    RMSE over the configurations, render time as a ratio to diffuse), then every case."""
    from ..evaluate.baselines import rmse_at_equal_bytes
    lines = ["| material | family | bytes in memory | file bytes | rel. RMSE worst (setup) "
             "| median | render / diffuse (wavefront, symbolic) |", "|---|---|---|---|---|---|---|"]
    for s in rmse_at_equal_bytes(rows):
        speed = ", ".join(f"{v:.1f}" for v in s["render_over_diffuse"].values())
        lines.append(f"| {s['material']} | {s['family']} | {s['memory_bytes']:,} | "
                     f"{s['file_bytes']:,} | **{s['worst']:.3f}** ({s['worst_setup']}) | "
                     f"{s['median']:.3f} | {speed} |")
    lines += ["", "| material | family | setup | rel. RMSE | per pixel | ratio | floor |",
              "|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['material']} | {r['family']} | {r['setup']} | {r['rel_rmse']:.4f} | "
                     f"{r['rel_rmse_pixel']:.4f} | {r['ratio']:.3f} | {r['floor']:.4f} |")
    return "\n".join(lines)


def family_order(family: str) -> int:
    """Where ``family`` sorts in the table: the neural families first, as :data:`MARKERS`."""
    return list(MARKERS).index("neural" if family.startswith("neural") else family)


MARKERS = {"neural": "o", "table-1x": "v", "table-4x": "^", "table-16x": "s",
           "table-full": "D", "pbr": "P"}


def plot(rows: list[dict], path) -> Path:
    """One panel per material class: the worst relative RMSE over the configurations
    (the marker; a thin bar down to the median) against bytes in memory (log-log), a
    colour per material, a marker per family (a hollow circle: a neural recipe other
    than the default), each material's tables joined by a line (1x, 4x, 16x, full)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D

    from ..atomic import atomic_savefig
    from ..evaluate.baselines import rmse_at_equal_bytes
    summary = rmse_at_equal_bytes(rows)
    kind_of = {r["material"]: r.get("kind", "") for r in rows}
    kinds = list(dict.fromkeys(kind_of[s["material"]] for s in summary))
    fig, axes = plt.subplots(1, len(kinds), figsize=(5.2 * len(kinds), 4.6), squeeze=False)
    materials = list(dict.fromkeys(s["material"] for s in summary))
    colours = {m: f"C{i}" for i, m in enumerate(materials)}

    def marker(family):
        other = family.startswith("neural-")
        return MARKERS["neural" if other else family], other
    for ax, kind in zip(axes[0], kinds):
        for m in (m for m in materials if kind_of[m] == kind):
            mine = [s for s in summary if s["material"] == m]
            tables = sorted((s for s in mine if s["family"].startswith("table")),
                            key=lambda s: s["memory_bytes"])
            ax.plot([s["memory_bytes"] for s in tables], [s["worst"] for s in tables],
                    color=colours[m], lw=0.8, alpha=0.6)
            for s in mine:
                fmt, hollow = marker(s["family"])
                ax.errorbar([s["memory_bytes"]], [s["worst"]],
                            yerr=[[s["worst"] - s["median"]], [0]], fmt=fmt, ms=6,
                            mfc="none" if hollow else colours[m], color=colours[m],
                            elinewidth=0.6, capsize=0)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("bytes in memory")
        ax.set_ylabel("relative RMSE vs micro-geometry (worst; bar: median)")
        ax.set_title(kind)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(handles=[Line2D([], [], color=colours[m], lw=2, label=m)
                           for m in materials if kind_of[m] == kind],
                  fontsize=7, loc="best")
    families = list(dict.fromkeys(s["family"] for s in summary))
    handles = []
    for f in families:
        fmt, hollow = marker(f)
        handles.append(Line2D([], [], ls="none", marker=fmt, color="k",
                              mfc="none" if hollow else "k", label=f))
    fig.legend(handles=handles, loc="lower center", ncol=len(handles), fontsize=8,
               frameon=False)
    return atomic_savefig(fig, path, rect=(0, 0.06, 1, 1))
