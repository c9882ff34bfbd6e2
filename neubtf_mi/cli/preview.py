"""``neubtf preview DIR -o sheet.png``: contact sheet of a dataset (rows = direction
pairs, columns = levels of detail), each tile tiled 2 x 2 to show the seams."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from ..atomic import atomic_savefig
from ..color import srgb_encode


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("dataset", type=Path, help="dataset directory")
    p.add_argument("-o", "--output", type=Path, default=None,
                   help="PNG to write (default: DATASET/preview.png)")
    p.add_argument("--pairs", type=int, default=4, help="number of direction pairs (rows)")
    p.add_argument("--exposure", type=float, default=None,
                   help="multiply radiance by this before sRGB encoding (default: automatic, "
                        "99th percentile -> white)")
    p.add_argument("--tiles", type=int, default=2, help="repeat each image N x N times")


def pick_pairs(ds, n: int) -> list[np.ndarray]:
    """Image indices of ``n`` direction pairs spread over view elevation, one array per
    pair (its images sorted by level). Only fixed-pair images can be shown as one pair:
    of a per-texel dataset, those are its held-out images."""
    images = ds.pair_images()
    wi, wo = zip(*(ds.image_pair(int(i)) for i in images))
    key = np.round(np.concatenate([np.stack(wi), np.stack(wo)], 1), 5)
    pairs, inverse = np.unique(key, axis=0, return_inverse=True)
    inverse = inverse.reshape(-1)
    lod = ds.lod[images]
    order = np.argsort(pairs[:, 5] + 1e-3 * pairs[:, 2])[::-1]  # top view first
    chosen = order[np.unique(np.linspace(0, len(order) - 1, min(n, len(order))).astype(int))]
    return [images[inverse == c][np.argsort(lod[inverse == c])] for c in chosen]


def sheet_title(ds) -> str:
    """The dataset's folder name, and its material when that is another name (a
    preset's, a measured material's): ``data/suite/bricks`` -> ``bricks``,
    ``data/mine`` made from the preset bricks -> ``mine (bricks)``."""
    name = Path(ds.path).resolve().name
    material = ds.meta.get("material")
    return name if not material or material == name else f"{name} ({material})"


def contact_sheet(path, output, pairs: int = 4, exposure: float | None = None,
                  tiles: int = 2) -> Path:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from ..data.dataset import load_dataset

    ds = load_dataset(path)
    rows = pick_pairs(ds, pairs)
    cols = max(len(r) for r in rows)
    images = {int(i): np.asarray(ds.rgb[i], np.float32) for r in rows for i in r}
    if exposure is None:
        exposure = 1.0 / max(np.percentile(np.stack(list(images.values())), 99), 1e-6)
    fig, axes = plt.subplots(len(rows), cols, figsize=(2.2 * cols, 2.4 * len(rows)),
                             squeeze=False)
    for ax in axes.ravel():
        ax.axis("off")
    for r, idx in enumerate(rows):
        for c, i in enumerate(idx):
            wi, wo = ds.image_pair(int(i))
            ti, to = np.degrees(np.arccos(np.clip([wi[2], wo[2]], -1, 1)))
            pi_, po = np.degrees(np.arctan2([wi[1], wo[1]], [wi[0], wo[0]]))
            img = np.tile(images[int(i)], (tiles, tiles, 1))
            axes[r, c].imshow(srgb_encode(img * exposure), origin="lower",
                              interpolation="nearest")
            axes[r, c].set_title(f"lod {ds.lod[i]:g}\nwi {ti:.0f}°/{pi_:.0f}° "
                                 f"wo {to:.0f}°/{po:.0f}°", fontsize=7)
    fig.suptitle(f"{sheet_title(ds)}: {len(ds)} images, effects {ds.effects}", fontsize=8)
    output = Path(output)
    output.parent.mkdir(parents=True, exist_ok=True)
    atomic_savefig(fig, output, dpi=100)      # a half-written sheet never replaces a good one
    plt.close(fig)
    return output


def run(args) -> int:
    out = contact_sheet(args.dataset, args.output or args.dataset / "preview.png",
                        pairs=args.pairs, exposure=args.exposure, tiles=args.tiles)
    print(f"wrote {out}")
    return 0
