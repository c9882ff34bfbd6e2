"""``neubtf info``: what a weights file holds (configuration, size, provenance)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("weights", type=Path, help="weights file (.npz)")
    p.add_argument("--json", action="store_true", help="print JSON")


def run(args) -> int:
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
