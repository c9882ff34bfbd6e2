"""What a user would pick instead of a neural BTF, judged like the neural one.

The fidelity suite (:mod:`neubtf_mi.jobs.fidelity`) validates a neural material on a
flat plane against its path-traced micro-geometry (:mod:`neubtf_mi.evaluate.validate`).
This module does the same for any stock or tabulated BSDF on the same plane, with the
same camera, sun, seeds, box filter and reference renders (kept in the suite's
``references`` folder, so one reference pair serves every family):

* :func:`validate_bsdf`: one BSDF dict (``btftable``, the ``fit-pbr`` material, or
  ``neubtf``) against the reference of ``data`` under ``setup``;
* :func:`storage`: the bytes of every family counted alike, the files the renderer
  reads and the float32 arrays it holds in memory;
* :func:`baseline_rows`: a material's rows for the suite's equal-bytes table, each
  family at each configuration (the families: :mod:`neubtf_mi.jobs.baselines`).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

def validate_bsdf(bsdf: dict, data, setup, references=None, mode: str = "symbolic") -> dict:
    """``bsdf`` on the flat plane against ``data``'s micro-geometry under ``setup``:
    ``{"result", "noise_floor"}`` of :func:`~neubtf_mi.evaluate.validate.compare`
    (the plane rendered with the seed of ``validate``'s neural plane)."""
    from ..data.geometry import MicroGeometry
    from ..variant import ensure_variant
    from .validate import (_scene, _surface, compare, reference_images, render_image,
                           render_seed)
    ensure_variant()
    setup.check()
    geometry = MicroGeometry.from_dataset(data)
    bounces = int(geometry.meta.get("effects", {}).get("interreflections", 0))
    refs = reference_images(geometry, setup, bounces, references,
                            seeds=(render_seed(setup, 0), render_seed(setup, 1)))
    scene = _scene(setup, _surface(setup, bsdf, np.zeros(geometry.height.shape), False),
                   bounces)
    image = render_image(scene, setup, render_seed(setup, 3), mode)
    return {"result": compare(image, refs["reference"], setup),
            "noise_floor": compare(refs["reference_seed2"], refs["reference"], setup)}


def _files(paths) -> int:
    return int(sum(os.path.getsize(p) for p in paths))


def storage(kind: str, path) -> dict:
    """``{"file", "memory"}`` bytes of a material: ``kind`` ``"neural"`` (a weights
    file: the file; every float the renderer holds), ``"table"`` (a ``btftable``
    file: the file; its float32 arrays) or ``"pbr"`` (a ``fit-pbr`` folder: its EXR
    maps and ``material.xml``; the maps as float32 texels)."""
    path = Path(path)
    if kind == "neural":
        from ..model.weights import info
        return {"file": _files([path]), "memory": 4 * int(info(path)["floats"])}
    if kind == "table":
        from ..data.btf_table import nbytes
        return nbytes(path)
    if kind == "pbr":
        import mitsuba as mi
        from ..bitmap_threads import bitmap_threads
        maps = sorted(path.glob("*.exr"))
        memory = 0
        for m in maps:
            with bitmap_threads():
                b = mi.Bitmap(str(m))
            memory += 4 * b.width() * b.height() * b.channel_count()
        return {"file": _files(maps + [path / "material.xml"]), "memory": memory}
    raise ValueError(f"storage: kind must be neural, table or pbr, got {kind!r}")


def components_for(bytes_: float, table) -> int:
    """The components per channel whose factorised file of ``table`` (a full
    :class:`~neubtf_mi.data.btf_table.Table`) holds about ``bytes_`` in memory: at
    least 1, at most the rank bound."""
    h, w = table.resolution
    per_k = 4 * 3 * (len(table.lights) * len(table.views) + h * w)
    fixed = 4 * 3 * (len(table.lights) + len(table.views))
    return int(min(table.rank_bound, max(1, round((bytes_ - fixed) / per_k))))


def make_tables(table_data, neural_bytes: int, out_dir, factors=(1, 4, 16)) -> dict:
    """``{family: table file}``: the full table of ``table_data`` and its
    factorisations at ``factors`` times ``neural_bytes`` (written once into
    ``out_dir``, reused when present)."""
    from ..data import btf_table
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    files = {"table-full": out_dir / "full.npz"}
    table = None

    def full():
        nonlocal table
        if table is None:
            table = btf_table.full_table(table_data)
        return table
    ks = {}
    for f in factors:
        k = components_for(f * neural_bytes, full())
        ks[f] = k
        files[f"table-{f}x"] = out_dir / f"k{k}.npz"
    for family, path in files.items():
        if path.is_file():
            continue
        if family == "table-full":
            btf_table.save(full(), path)
        else:
            btf_table.save(btf_table.factorise(full(), ks[int(family[6:-1])]), path)
    return files


def baseline_rows(material: str, data, materials: dict, setups: dict, out, *,
                  suite_options=None, log=print) -> list[dict]:
    """A material's rows of the equal-bytes table: for each family of ``materials``
    (``{family: (kind, path)}``, kind as :func:`storage`'s) and each configuration of
    ``setups`` (``{name: (view, light)}``, the suite's :data:`SETUPS` format), the
    validation numbers and the bytes. ``suite_options``: the suite's
    :class:`~neubtf_mi.jobs.fidelity.SuiteOptions`-like render settings (``tiles``,
    ``render``, ``downsample``, ``spp``); ``out``: the suite's folder (its
    ``references`` are shared)."""
    from .render_bench import material_bsdf
    from .validate import Setup
    o = suite_options
    rows = []
    for family, (kind, path) in materials.items():
        size = storage(kind, path)
        bsdf = material_bsdf(path, kind)
        for name, (view, light) in setups.items():
            setup = Setup(view=tuple(view), light=tuple(light), tiles=o.tiles,
                          resolution=o.render, downsample=o.downsample, spp=o.spp)
            numbers = validate_bsdf(bsdf, data, setup, Path(out) / "references",
                                    mode="wavefront" if kind == "neural" else "symbolic")
            r = numbers["result"]
            rows.append(table_row(material, family, name, size, r, numbers["noise_floor"]))
            log(f"[{material} {family} @ {name}] rel. RMSE {r['rel_rmse']:.4f} "
                f"(pixel {r['rel_rmse_pixel']:.4f}), ratio {r['ratio']:.3f}; "
                f"{size['memory']:,} B in memory")
    return rows


def table_row(material: str, family: str, setup: str, size: dict, result: dict,
              floor: dict) -> dict:
    """One row of the equal-bytes table: ``size`` as :func:`storage`'s, ``result`` and
    ``floor`` as :func:`~neubtf_mi.evaluate.validate.compare`'s."""
    return {"material": material, "family": family, "setup": setup,
            "file_bytes": size["file"], "memory_bytes": size["memory"],
            "rel_rmse": result["rel_rmse"], "rel_rmse_pixel": result["rel_rmse_pixel"],
            "ratio": result["ratio"], "floor": floor["rel_rmse"]}


def rmse_at_equal_bytes(rows: list[dict]) -> list[dict]:
    """Per (material, family): the worst and the median relative RMSE over the
    configurations, with the family's bytes (the equal-bytes table)."""
    out = []
    keys = list(dict.fromkeys((r["material"], r["family"]) for r in rows))
    for material, family in keys:
        mine = [r for r in rows if r["material"] == material and r["family"] == family]
        errors = sorted(r["rel_rmse"] for r in mine)
        worst = max(mine, key=lambda r: r["rel_rmse"])
        out.append({"material": material, "family": family,
                    "memory_bytes": mine[0]["memory_bytes"], "file_bytes": mine[0]["file_bytes"],
                    "worst": worst["rel_rmse"], "worst_setup": worst["setup"],
                    "median": float(np.median(errors)),
                    "render_over_diffuse": mine[0].get("render_over_diffuse", {})})
    return out

