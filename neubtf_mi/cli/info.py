"""``neubtf info``: what a weights file holds (configuration, size, provenance), or a
table file of ``neubtf factorise`` (its kind, components, energy kept and bytes)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("weights", type=Path, help="weights file (.npz), or a table file of "
                                              "neubtf factorise")
    p.add_argument("--json", action="store_true", help="print JSON")


def _table_info(args) -> int:
    from ..data import btf_table
    table = btf_table.load(args.weights)
    size = btf_table.nbytes(args.weights)
    d = {"path": str(args.weights), "kind": table.kind, "k": table.k,
         "lights": len(table.lights), "views": len(table.views),
         "resolution": list(table.resolution), "energy": table.energy,
         "file_bytes": size["file"], "memory_bytes": size["memory"], "info": table.info}
    if args.json:
        print(json.dumps(d, indent=1))
        return 0
    h, w = table.resolution
    what = "full table" if table.kind == "full" else f"factorised, {table.k} components per channel"
    print(f"{d['path']}: btftable ({what}), {size['file']:,} bytes on disk, "
          f"{size['memory']:,} bytes in memory")
    print(f"  {d['lights']} lights x {d['views']} views, {h} x {w} texels")
    if table.energy:
        print(f"  energy kept: {100 * table.energy['all']:.4f} %")
    for key, value in table.info.items():
        print(f"  {key}: {json.dumps(value)[:200]}")
    return 0


def run(args) -> int:
    from ..data.btf_table import is_table_file
    if is_table_file(args.weights):
        return _table_info(args)
    from ..model.config import ModelConfig, config_name
    from ..model.importance_sampler import SamplerConfig
    from ..model.weights import info, trained_on

    d = info(args.weights)
    cfg = ModelConfig.from_dict(d["config"])
    d["name"] = config_name(cfg)
    if args.json:
        print(json.dumps(d, indent=1))
        return 0
    print(f"{d['path']}: {d['name']} ({cfg.activation} + {cfg.pyramid_mode}), {d['mb']:.3f} MB "
          f"({d['floats']:,} floats)")
    print(f"  pyramid: {cfg.levels} levels of {cfg.channels} channels from {cfg.resolution}²;"
          f" MLPs: {cfg.depth} × {cfg.hidden}; parallax: {cfg.parallax}; visibility module: "
          f"{cfg.visibility}")
    lo, hi = d["lod_range"]
    print(f"  trained lod range: {lo:g} .. {hi:g} (render-time lookups are clamped to it)")
    s = d["sampler"]
    if s:
        c = SamplerConfig.from_dict(s)
        print(f"  sampler: learned ({c.shape}), MLP {c.depth} × {c.hidden}, cosine "
              f"share {c.cosine_share:g} (the BSDF's default sampling)")
    else:
        print("  sampler: none (the BSDF samples the cosine; add one: neubtf train-sampler)")
    name, meta = trained_on(d["info"])
    for key, value in d["info"].items():
        if key == "dataset" and meta is not None:
            value = {"name": name, "material": meta.get("material"),
                     "producer": meta.get("producer"), "resolution": meta.get("resolution"),
                     "lods": meta.get("lods")}
        print(f"  {key}: {json.dumps(value)[:200]}")
    return 0
