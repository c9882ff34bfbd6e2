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

CLASS = {"diffuse": "diffuse", "conductor": "conductor"}


def material_class(material: str) -> str:
    return next((c for key, c in CLASS.items() if key in material), "glossy")


def read_cases(paths):
    """``{(recipe, seed): {(material, setup): (rel RMSE, ratio)}}`` of the files."""
    runs = defaultdict(dict)
    for path in paths:
        for line in Path(path).read_text().splitlines():
            cells = [c.strip() for c in line.strip().strip("|").split("|")]
            if len(cells) != 11 or not re.fullmatch(r"[\d.]+", cells[3]):
                continue
            material, recipe, setup = cells[:3]
            match = re.fullmatch(r"(.+)-seed(\d+)", recipe)
            name, seed = (match[1], int(match[2])) if match else (recipe, 0)
            runs[name, seed][material, setup] = (float(cells[3]), float(cells[5]))
    return runs


def main(argv) -> int:
    if not argv:
        sys.exit(__doc__)
    runs = read_cases(argv)
    recipes = sorted({name for name, _ in runs})
    cases = sorted({case for run in runs.values() for case in run})
    means = {}
    for name in recipes:
        for case in cases:
            values = [run[case][0] for (n, _), run in runs.items() if n == name and case in run]
            if values:
                means[name, case] = (sum(values) / len(values), len(values))
    print("| material | setup | " + " | ".join(recipes) + " |")
    print("|---|---|" + "---|" * len(recipes))
    for material, setup in cases:
        row = [f"{means[n, (material, setup)][0]:.3f} ({means[n, (material, setup)][1]})"
               if (n, (material, setup)) in means else "—" for n in recipes]
        print(f"| {material} | {setup} | " + " | ".join(row) + " |")
    print("\nworst per-case mean over seeds, by class:")
    for cls in ("diffuse", "glossy", "conductor"):
        cells = []
        for n in recipes:
            vals = [(m, c) for (r, c), m in means.items()
                    if r == n and material_class(c[0]) == cls]
            if vals:
                (worst, _), case = max(vals)
                cells.append(f"{n} {worst:.3f} ({case[0]} @ {case[1]})")
        print(f"  {cls}: " + "; ".join(cells))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
