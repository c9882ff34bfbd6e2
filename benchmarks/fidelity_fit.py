"""How far a trained network is from its own data: underfit, overfit, or the targets' noise.

For each ``LABEL=WEIGHTS:DATA`` the generator renders the exact BTF (256 samples per
texel) of 24 level-0 images of the dataset's training split (and of its held-out
split), at the images' own pairs, and compares, per band of light (and of view)
elevation and relative to the exact BTF's mean there: the stored targets (their
noise), the network (its error) and the mean ratio
(neubtf_mi.evaluate.oracle.training_fit). A network whose error on its training pairs
is well above the targets' noise underfits; the same error on held-out pairs says it
is not overfitting.

    python benchmarks/fidelity_fit.py --out out/fidelity \\
        mse-texel=photo-plastic-0.2-mse-texel:photo-plastic-0.2-per_texel=True

(names under the suite's ``--out``: ``weights/<name>.npz`` and ``data/<name>``; or
full paths).
"""

from __future__ import annotations

from pathlib import Path

import _common


def main(argv=None) -> int:
    ap = _common.parser(__doc__, "fidelity_fit.md", threads=2)
    ap.add_argument("runs", nargs="+", metavar="LABEL=WEIGHTS:DATA")
    ap.add_argument("--out", default="out/fidelity", help="the fidelity suite's folder")
    ap.add_argument("--images", type=int, default=24, help="images per split (default 24)")
    ap.add_argument("--by", choices=("light", "view", "both"), default="both",
                    help="bands of light elevation, of view elevation, or a table of each "
                         "(default both)")
    args = ap.parse_args(argv)

    import drjit as dr

    import neubtf_mi  # noqa: F401  (libLLVM first)
    from neubtf_mi.evaluate.oracle import training_fit
    dr.set_thread_count(args.threads)
    out = Path(args.out)

    def resolve(name: str, folder: str, suffix: str = "") -> Path:
        path = Path(name)
        return path if path.exists() else out / folder / f"{name}{suffix}"
    runs = []
    for run in args.runs:
        label, _, rest = run.partition("=")
        weights, _, data = rest.rpartition(":")
        if not (label and weights and data):
            ap.error(f"{run!r}: expected LABEL=WEIGHTS:DATA")
        runs.append((label, resolve(weights, "weights", ".npz"), resolve(data, "data")))
    with _common.recorded(args, argv):
        for by in (("light", "view") if args.by == "both" else (args.by,)):
            print(f"\n| run | split | {by} θ (°) | texels | targets' noise | network | "
                  "network / targets | mean ratio |")
            print("|---|---|---|---|---|---|---|---|")
            for label, weights, data in runs:
                for split in ("train", "test"):
                    for r in training_fit(weights, data, images=args.images, split=split,
                                          by=by):
                        lo, hi = r["band"]
                        print(f"| {label} | {split} | {lo}–{hi} | {r['texels']} | "
                              f"{r['target']:.3f} | {r['model']:.3f} | "
                              f"{r['model'] / r['target']:.1f}× | {r['ratio']:.3f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
