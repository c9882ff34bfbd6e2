"""The fidelity suite of docs/fidelity.md: recipes judged by renders against micro-geometry.

Eight generated materials (diffuse, rough plastic GGX α 0.1 / 0.2 / 0.3, rough
conductor α 0.1 / 0.25; preset maps and a photograph), each trained with every
recipe asked for and validated at four view/light configurations (the default
one, the mirror configuration, a grazing view, a grazing light) against its own
micro-geometry (neubtf_mi/jobs/fidelity.py). Reports relative RMSE (box-filtered
and per pixel), the mean ratio and the reference's noise floor, worst case and
median per material class, with the training time of each recipe. Writes
``<out>/fidelity.md`` / ``.json`` / ``.png`` and copies the table and the plot to
docs/results/fidelity.md / ``.png`` (``--result``). Every stage skips what an earlier run finished, so an interrupted
suite restarts where it stopped:

    python benchmarks/fidelity_suite.py --recipes default,poster
    python benchmarks/fidelity_suite.py --recipes default --ray       # training as Ray tasks
    python benchmarks/fidelity_suite.py --quick --out out/fid-quick --result -   # minutes
    python benchmarks/fidelity_suite.py --recipes default,experiments/loss/recipes/relative.toml

Recipes (--recipes, comma-separated): the built-in names and recipe files (.toml, or
a weights file's recorded recipe); ``--list`` shows the built-in ones and the
experiments' files.
"""

from __future__ import annotations

import sys

import _common
from neubtf_mi.cli.recipe_options import BUILTIN_NAMES


def main(argv=None) -> int:
    ap = _common.parser(__doc__, "fidelity.md", threads=2)
    ap.add_argument("--out", default="out/fidelity", help="data, weights, renders and tables")
    ap.add_argument("--recipes", default="default",
                    help=f"comma-separated recipes: built-in names ({BUILTIN_NAMES}) or "
                         ".toml / .npz files")
    ap.add_argument("--materials", default=None,
                    help="comma-separated suite material names (default: all eight)")
    ap.add_argument("--setups", default=None,
                    help="comma-separated configuration names (default: all four)")
    ap.add_argument("--seeds", type=int, default=1,
                    help="train each recipe from this many seeds (default 1; the others are "
                         "reported as <recipe>-seed<k>; docs/fidelity.md)")
    ap.add_argument("--steps", type=int, default=None,
                    help="training steps of every recipe (default: each recipe's)")
    ap.add_argument("--spp", type=int, default=None, help="validation spp (default 512)")
    ap.add_argument("--quick", action="store_true",
                    help="a smoke run: 16² data, 200 steps, 64 spp at 64²")
    ap.add_argument("--list", action="store_true", help="list materials and recipes, then exit")
    ap.add_argument("--ray", nargs="?", const="", default=None, metavar="ADDRESS",
                    help="run the training as Ray tasks (docs/cluster.md), one thread each")
    args = ap.parse_args(argv)

    import dataclasses

    import drjit as dr

    import neubtf_mi  # noqa: F401  (libLLVM first)
    from neubtf_mi.jobs import fidelity as fid
    if args.list:
        for m in fid.MATERIALS:
            alpha = "" if m.bsdf == "diffuse" else f" α {m.roughness:g}"
            print(f"material {m.name}: {m.maps} maps, {m.bsdf}{alpha} ({m.kind})")
        from pathlib import Path

        from neubtf_mi.train.recipe import BUILTIN
        for r in BUILTIN.values():
            print(f"recipe {r.name}: {r.description}")
        root = Path(__file__).resolve().parents[1] / "experiments"
        for path in sorted(root.glob("*/recipes/*.toml")):
            print(f"recipe {path.relative_to(root.parent)}")
        return 0
    if args.seeds < 1:
        ap.error(f"--seeds must be >= 1, got {args.seeds}")
    dr.set_thread_count(args.threads)
    materials = (fid.MATERIALS if args.materials is None else
                 list(_common.pick(args.materials, {m.name: m for m in fid.MATERIALS},
                                   "material").values()))
    from neubtf_mi.train.recipe import Recipe
    recipes = [Recipe.load(r) for r in args.recipes.split(",") if r]
    steps = {} if args.steps is None else {"train.steps": args.steps}
    if args.quick:
        steps = {"train.steps": 200, **steps}
    recipes = fid.with_seeds([r.with_changes(steps) if steps else r for r in recipes],
                             args.seeds)
    setups = None if args.setups is None else _common.pick(args.setups, fid.SETUPS, "setup")
    options = fid.SuiteOptions()
    if args.quick:
        options = dataclasses.replace(options, resolution=16, render=64, spp=64)
    if args.spp is not None:
        options = dataclasses.replace(options, spp=args.spp)
    ray = {} if args.ray is None else {"ray": args.ray, "node_ip": None}
    results = fid.run_suite(args.out, materials=materials, recipes=recipes, setups=setups,
                            options=options, threads=1 if args.ray is not None else None,
                            **ray)
    text = fid.markdown(results)
    print(text)
    _common.write_plotted_result(args, argv, text, lambda png: fid.plot(results, png),
                                 "every case")
    return 0


if __name__ == "__main__":
    sys.exit(main())
