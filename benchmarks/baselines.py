"""When a neural BTF pays: the neural model against a factorised table and a PBR fit.

For materials of the fidelity suite (neubtf_mi/jobs/fidelity.py), the suite's
``default`` recipe (data, neural model, validation against the micro-geometry) and,
on the same configurations, renders and reference, the baselines of
neubtf_mi/jobs/baselines.py: the material's 81 x 81 full table factorised to the
neural model's bytes, 4x and 16x them (``btftable``), the full table, and the
``fit-pbr`` maps under stock ``normalmap`` + ``roughplastic`` (``roughconductor`` for
the conductors); every family's render time on the plane as a ratio to diffuse
(``neubtf bench --materials``). ``--recipes`` adds neural recipes beside the default
(e.g. configuration 5's, ``neural-lobe``). Writes
``<out>/baselines.md`` / ``.json`` / ``.png`` and the table and plot to
docs/results/baselines.md / ``.png`` (``--result``). Every stage reuses what an
earlier run (of this or of ``benchmarks/fidelity_suite.py`` on the same ``--out``)
finished:

    python benchmarks/baselines.py                       # every suite material
    python benchmarks/baselines.py --recipes default,experiments/lobe/recipes/lobe.toml
    python benchmarks/baselines.py --quick --out out/baselines-quick --result -   # minutes
"""

from __future__ import annotations

import json
import sys

import _common


def main(argv=None) -> int:
    ap = _common.parser(__doc__, "baselines.md", threads=2)
    ap.add_argument("--out", default="out/fidelity", help="the suite's folder: data, weights, "
                                                          "tables, renders")
    ap.add_argument("--materials", default=None,
                    help="comma-separated suite material names (default: all)")
    ap.add_argument("--recipes", default="default",
                    help="comma-separated neural recipes (names or .toml files) trained "
                         "beside the baselines; the tables are sized on the first")
    ap.add_argument("--setups", default=None,
                    help="comma-separated configuration names (default: all four)")
    ap.add_argument("--steps", type=int, default=None, help="neural training steps "
                                                            "(default: the suite's)")
    ap.add_argument("--spp", type=int, default=None, help="validation spp (default: the "
                                                          "suite's)")
    ap.add_argument("--trained-only", action="store_true",
                    help="train nothing: each material's neural rows are the recipes whose "
                         "weights --out already holds (the report names what is missing)")
    ap.add_argument("--quick", action="store_true",
                    help="a smoke run: 16² data, 200 steps, 64 spp at 64²")
    args = ap.parse_args(argv)

    import dataclasses

    import drjit as dr

    import neubtf_mi  # noqa: F401  (libLLVM first)
    from neubtf_mi.atomic import atomic_write_text
    from neubtf_mi.jobs import baselines as bl
    from neubtf_mi.jobs import fidelity as fid
    dr.set_thread_count(args.threads)
    materials = list(fid.MATERIALS if args.materials is None else _common.pick(
        args.materials, {m.name: m for m in fid.MATERIALS}, "material").values())
    setups = dict(fid.SETUPS if args.setups is None else
                  _common.pick(args.setups, fid.SETUPS, "setup"))
    from neubtf_mi.train.recipe import Recipe
    options = fid.SuiteOptions()
    recipes = [Recipe.load(r) for r in args.recipes.split(",")]
    if len({r.data.name for r in recipes}) > 1:     # the baselines fit one dataset
        ap.error("--recipes: every recipe must share one data design, got "
                 + ", ".join(f"{r.name}: {r.data.name}" for r in recipes))
    changes = {}
    if args.quick:
        options = dataclasses.replace(options, resolution=16, render=64, spp=64)
        changes["train.steps"] = 200
    if args.steps is not None:
        changes["train.steps"] = args.steps
    recipes = [r.with_changes(changes) for r in recipes]
    if args.spp is not None:
        options = dataclasses.replace(options, spp=args.spp)
    if not args.trained_only:
        fid.run_suite(args.out, materials=materials, recipes=recipes, setups=setups,
                      options=options)
    from pathlib import Path
    out = Path(args.out)
    rows, missing = [], []
    for m in materials:
        neural = {("neural" if r.name == "default" else f"neural-{r.name}"):
                  out / "weights" / f"{m.name}-{r.name}.npz" for r in recipes}
        missing += [f"{m.name} {f}" for f, w in neural.items() if not w.is_file()]
        neural = {f: w for f, w in neural.items() if w.is_file()}
        if not neural:
            continue
        rows += bl.baseline_cases(m, out / "data" / f"{m.name}-{recipes[0].data.name}",
                                  neural, options, out, setups)
    rows.sort(key=lambda r: (r["material"], bl.family_order(r["family"]), r["family"],
                             r["setup"]))
    trained = ", ".join(f"{r.name} (configuration {r.model.config}, {r.train.steps} steps)"
                        for r in recipes)
    head = (f"Materials {', '.join(m.name for m in materials)}; data {options.resolution}², "
            f"neural: {trained}; "
            f"validation {options.render}², {options.spp} spp, "
            f"{options.tiles} × {options.tiles} tiles, {options.downsample}× box; render "
            f"time: {bl.BENCH['res']}², {bl.BENCH['spp']} spp, median of "
            f"{bl.BENCH['repeats']}." + (f" Not trained (--trained-only): {', '.join(missing)}."
                                         if missing else ""))
    text = head + "\n\n" + bl.markdown(rows)
    print(text)
    atomic_write_text(out / "baselines.md", text + "\n")
    atomic_write_text(out / "baselines.json", json.dumps(rows, indent=1))
    bl.plot(rows, out / "baselines.png")
    _common.write_plotted_result(args, argv, text, lambda png: bl.plot(rows, png),
                                 "relative RMSE against bytes")
    return 0


if __name__ == "__main__":
    sys.exit(main())
