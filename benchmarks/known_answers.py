"""Known answers: each configuration against the exact BTF of its own training pairs.

The patches of neubtf_mi/evaluate/known_answers.py (a flat rough plastic or conductor:
one BRDF at every texel; planar facets with and without shadows, and without parallax)
are generated with the generator's defaults, trained with each recipe at each
configuration, and held against the same pairs rendered again at 256 samples per
texel, per band of light elevation: relative RMSE (RMSE / mean of the exact BTF), the
targets' own noise, and the mean ratio. Datasets and weights are kept under ``--out``
and reused.

    python benchmarks/known_answers.py --configs 4,5
    python benchmarks/known_answers.py --answers flat-plastic-0.2 --configs 1,2,3,4,5
    python benchmarks/known_answers.py --recipe poster --set train.steps=2000 --result -
"""

from __future__ import annotations

import sys
from pathlib import Path

import _common


def main(argv=None) -> int:
    ap = _common.parser(__doc__, "known_answers.md", threads=2)
    ap.add_argument("--out", default="out/known_answers", help="datasets and weights")
    ap.add_argument("--answers", default=None,
                    help="comma-separated known answers (default: all; --list)")
    ap.add_argument("--configs", default="4,5", help="configurations to train (default 4,5)")
    ap.add_argument("--recipe", default="default", help="the recipe (name or file)")
    ap.add_argument("--set", dest="settings", action="append", default=[],
                    metavar="SECTION.KEY=VALUE", help="change the recipe (repeatable)")
    ap.add_argument("--images", type=int, default=24, help="training images compared")
    ap.add_argument("--list", action="store_true", help="list the known answers, then exit")
    args = ap.parse_args(argv)

    import drjit as dr

    import neubtf_mi
    from neubtf_mi.evaluate.known_answers import (BANDS, BY_NAME, KNOWN_ANSWERS, fit_table,
                                                  generate_known_answer)
    from neubtf_mi.train.recipe import build
    from neubtf_mi.train.trainer import train
    if args.list:
        for k in KNOWN_ANSWERS:
            print(f"{k.name}: {k.relief}, {k.bsdf} (alpha {k.roughness:g}), "
                  f"shadows {k.shadows}, parallax {k.parallax}")
        return 0
    neubtf_mi.set_variant()
    dr.set_thread_count(args.threads)
    names = args.answers.split(",") if args.answers else list(BY_NAME)
    unknown = [n for n in names if n not in BY_NAME]
    if unknown:
        ap.error(f"--answers: unknown {unknown} (known: {', '.join(BY_NAME)})")
    recipe = build(args.recipe, settings=args.settings)
    configs = [c for c in args.configs.split(",") if c]
    out = Path(args.out)
    heads = " | ".join(f"light θ {lo}–{hi}°" for lo, hi in BANDS)
    lines = [f"Recipe {recipe.name}: {recipe.train.steps} steps × {recipe.train.batch_size} "
             f"queries, loss {recipe.train.loss}; relative RMSE on {args.images} training "
             "images against their exact BTF (noise: the targets' own; ratio: mean "
             "network / exact).", "",
             f"| known answer | configuration | {heads} | mean ratio (worst) | train s |",
             "|---|---|" + "---|" * len(BANDS) + "---|---|"]
    with _common.recorded(args, argv):
        for name in names:
            data = out / "data" / name
            if not (data / "meta.json").is_file():
                generate_known_answer(BY_NAME[name], data, progress=False)
            noise = None
            for c in configs:
                r = recipe.with_config(c)
                weights = _weights_of(out / "weights", f"{name}-{recipe.name}", r, data)
                seconds = "—"
                if not weights.is_file():
                    res = train(data, r, output=weights, eval_every=r.train.steps,
                                checkpoint_every=max(1, r.train.steps // 4))
                    seconds = f"{res.info['seconds']:.0f}"
                rows = {row["band"]: row for row in fit_table(weights, data, args.images)}
                noise = rows
                cells = " | ".join(f"{rows[b]['model']:.3f}" if b in rows else "—"
                                   for b in BANDS)
                worst = max((row["ratio"] for row in rows.values()), key=lambda v: abs(v - 1))
                lines.append(f"| {name} | {r.model.config} | {cells} | {worst:.3f} | "
                             f"{seconds} |")
            cells = " | ".join(f"{noise[b]['target']:.4f}" if b in noise else "—"
                               for b in BANDS)
            lines.append(f"| {name} | — its targets' noise | {cells} | | |")
        print("\n".join(lines))
    return 0


def _weights_of(folder, stem: str, recipe, data):
    """``<stem>-<config>.npz``, reused only if it is a finished run of ``recipe`` on
    ``data`` (:func:`neubtf_mi.jobs.job.matches_run`: its configuration and training
    options); another recipe (``--set``) gets ``<stem>-<digest>-<config>.npz``, the
    digest of its sections."""
    import hashlib
    import json

    from neubtf_mi.data import load_dataset
    from neubtf_mi.jobs.job import matches_run
    path = folder / f"{stem}-{recipe.model.config}.npz"
    if path.is_file():
        cfg = recipe.model_config(load_dataset(data))
        if not matches_run(path, recipe.options(cfg), cfg):
            sections = {k: v for k, v in recipe.to_dict().items()
                        if k not in ("name", "description")}
            digest = hashlib.sha1(json.dumps(sections, sort_keys=True).encode()).hexdigest()
            path = folder / f"{stem}-{digest[:8]}-{recipe.model.config}.npz"
    return path


if __name__ == "__main__":
    sys.exit(main())
