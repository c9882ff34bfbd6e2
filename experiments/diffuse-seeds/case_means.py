"""Per-case means over seeds from fidelity-suite result files.

Reads the per-case table (``| material | recipe | setup | rel. RMSE | ... | ratio |``) of
each ``benchmarks/fidelity_suite.py`` result file given, groups a recipe's seeds
(``NAME-seedK`` is ``NAME``), and prints, for every case, each recipe's box relative
RMSE averaged over its seeds (and the number of seeds), then per material class the
worst of those means. Later files win where two give the same recipe, seed and case.

    python experiments/diffuse-seeds/case_means.py experiments/diffuse-seeds/fidelity_suite_3seeds.md
"""
import re
import sys
from collections import defaultdict
from pathlib import Path

from neubtf_mi.jobs.fidelity import CLASSES, MATERIALS, base_recipe

KIND = {m.name: m.kind for m in MATERIALS}


def read_cases(paths):
    """``{recipe: {(material, setup): rel RMSE}}`` of the files, ``recipe`` as
    the files name it (``NAME-seedK`` one run of ``NAME``)."""
    runs = defaultdict(dict)
    for path in paths:
        for line in Path(path).read_text().splitlines():
            cells = [c.strip() for c in line.strip().strip("|").split("|")]
            if len(cells) != 11 or not re.fullmatch(r"[\d.]+", cells[3]):
                continue
            material, recipe, setup = cells[:3]
            runs[recipe][material, setup] = float(cells[3])
    return runs


def main(argv) -> int:
    if not argv:
        sys.exit(__doc__)
    runs = read_cases(argv)
    recipes = sorted({base_recipe(name) for name in runs})
    cases = sorted({case for run in runs.values() for case in run})
    means = {}
    for name in recipes:
        for case in cases:
            values = [run[case] for n, run in runs.items()
                      if base_recipe(n) == name and case in run]
            if values:
                means[name, case] = (sum(values) / len(values), len(values))
    print("| material | setup | " + " | ".join(recipes) + " |")
    print("|---|---|" + "---|" * len(recipes))
    for material, setup in cases:
        row = [f"{means[n, (material, setup)][0]:.3f} ({means[n, (material, setup)][1]})"
               if (n, (material, setup)) in means else "—" for n in recipes]
        print(f"| {material} | {setup} | " + " | ".join(row) + " |")
    print("\nworst per-case mean over seeds, by class:")
    for cls in CLASSES:
        cells = []
        for n in recipes:
            vals = [(m, c) for (r, c), m in means.items()
                    if r == n and KIND[c[0]] == cls]
            if vals:
                (worst, _), case = max(vals)
                cells.append(f"{n} {worst:.3f} ({case[0]} @ {case[1]})")
        print(f"  {cls}: " + "; ".join(cells))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
