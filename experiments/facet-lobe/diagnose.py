"""Where a configuration-5 network misses the glossy facets' known answer.

Reads a weights file trained on ``facets-plastic-0.2``
(neubtf_mi/evaluate/known_answers.py) and prints, for every column of a facet period, at
the mirror configuration of the facets tilted towards -x (view along the patch normal,
light 40 degrees towards -x): the lobe's decoded tilt (degrees about y; the exact facet
is at -20 or +20), its spread over the column's 256 texels, and the network's BTF against
the exact one (a kink's column, marked ½, is half facet, half flat). Then, over 48 random
lights (up to 80 degrees) at the view along the normal, on the columns away from the
kinks (where the view ray meets the texel's own facet), the network's error split into
the column's mean error (``bias``: the same at every texel of the column) and the spread
around it (``texel``: each texel's latent on its own), as relative RMSE per band of light
elevation.

With ``DATA``, the ``facets-plastic-0.2-no-parallax`` dataset the weights were trained on,
it also splits the network's error on 24 of its training images (the columns away from
the kinks, where its targets are exact) into the pairs near a facet's horizon (the light
or the view within a cosine of 0.25 of it, in the facet's frame) and the rest.

The exact BTF at the view along the normal is analytic (``known_answers.analytic_btf``:
the base BSDF in the texel's facet frame): a view along the normal sees the texel's own
facet, with or without parallax.

    python experiments/facet-lobe/diagnose.py \\
        out/known_answers/weights/facets-plastic-0.2-default-5.npz
    python experiments/facet-lobe/diagnose.py \\
        out/known_answers/weights/facets-plastic-0.2-no-parallax-default-5.npz \\
        out/known_answers/data/facets-plastic-0.2-no-parallax
"""

from __future__ import annotations

import math
import sys

import mitsuba as mi
import numpy as np


def main(weights: str, data: str | None = None) -> None:
    mi.set_variant("llvm_ad_rgb")
    from neubtf_mi.evaluate.known_answers import (BANDS, BY_NAME, FACET_DEGREES,
                                                  FACET_PERIOD, RESOLUTION, analytic_btf,
                                                  facet_tilts)
    from neubtf_mi.model import mlp
    from neubtf_mi.model import weights as weights_io
    model = weights_io.load(weights)
    n = RESOLUTION
    ys, xs = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    uv = np.stack([(xs.ravel() + 0.5) / n, (ys.ravel() + 0.5) / n], 1).astype(np.float32)
    col = xs.ravel() % FACET_PERIOD
    tilt, kink = facet_tilts(FACET_PERIOD)
    up = np.float32([0, 0, 1])
    answer = BY_NAME["facets-plastic-0.2-no-parallax"]     # the same BTF along the normal

    def exact_columns(light):
        return analytic_btf(answer, np.tile(light, (FACET_PERIOD, 1)),
                            np.tile(up, (FACET_PERIOD, 1)), np.arange(FACET_PERIOD))

    def query(light):
        wi, wo = np.tile(np.float32(light), (len(uv), 1)), np.tile(up, (len(uv), 1))
        args = mi.Point2f(*uv.T), mi.Vector3f(*wi.T), mi.Vector3f(*wo.T)
        btf = np.asarray(model.eval(*args, 0.0).numpy())[0]
        if not model.cfg.lobe:                   # configurations 1-4: no lobe to read
            return btf, np.full(len(uv), np.nan)
        features = model.lookup(args[0], args[2], 0.0, True, True)
        out = mlp.evaluate(model.decoder.net, features[:model.cfg.features]
                           + model._pair_inputs(args[1], args[2]))
        return btf, np.degrees(np.arctan(np.asarray(out[3].numpy())))

    a = math.radians(2 * FACET_DEGREES)
    light = np.array([-math.sin(a), 0.0, math.cos(a)])
    btf, lobe_tilt = query(light)
    exact = exact_columns(light)
    print(f"{weights}\nmirror configuration of the facets at {-FACET_DEGREES:g}° "
          f"(view along the normal, light {2 * FACET_DEGREES:g}° towards -x):")
    print(" column | exact tilt | lobe tilt (sd over texels) | BTF: network / exact (sd)")
    for c in range(FACET_PERIOD):
        m = col == c
        mark = " (½)" if kink[c] else "    "
        print(f" {c:6d} | {tilt[c]:5.0f}{mark} | {lobe_tilt[m].mean():7.2f} "
              f"({lobe_tilt[m].std():4.2f})           | {btf[m].mean() / exact[c]:.3f} "
              f"({btf[m].std() / exact[c]:.3f})")

    rng = np.random.default_rng(1)
    cos = rng.uniform(math.cos(math.radians(BANDS[-1][1])), 1, 48)
    phi = rng.uniform(0, 2 * math.pi, 48)
    lights = np.stack([np.sqrt(1 - cos ** 2) * np.cos(phi), np.sqrt(1 - cos ** 2) * np.sin(phi),
                       cos], 1)
    inner = [c for c in range(FACET_PERIOD) if not kink[c]]
    sums = {b: np.zeros(4) for b in BANDS}    # squared bias, squared spread, exact, count
    for light in lights:
        btf, _ = query(light)
        exact = exact_columns(light)
        theta = math.degrees(math.acos(light[2]))
        band = next(b for b in BANDS if b[0] <= theta < b[1])
        for c in inner:
            p = btf[col == c]
            sums[band] += [(p.mean() - exact[c]) ** 2, p.var(), exact[c], 1]
    print("view along the normal, 48 lights, columns away from the kinks: relative RMSE")
    print(" light θ | bias | texel | total")
    for (lo, hi), (bias2, var, mean, k) in sums.items():
        mean /= k
        bias, texel = math.sqrt(bias2 / k) / mean, math.sqrt(var / k) / mean
        print(f" {lo:2d}–{hi:2d}°  | {bias:.4f} | {texel:.4f} | {math.hypot(bias, texel):.4f}")
    if data is not None:
        horizon_split(model, data)


def horizon_split(model, data: str, images: int = 24, near: float = 0.25) -> None:
    """The error on the training pairs of a facets answer without parallax, near the
    facets' horizon and away from it (module doc)."""
    from neubtf_mi.data.dataset import load_dataset
    from neubtf_mi.evaluate.known_answers import BANDS, BY_NAME, analytic_btf, facet_tilts
    from neubtf_mi.train.batches import texel_queries
    from neubtf_mi.train.heldout import predict
    ds = load_dataset(data)
    if ds.meta.get("effects", {}).get("parallax", True):
        sys.exit(f"{data}: rendered with parallax; its BTF is not analytic")
    level0 = ds.train_indices[ds.lod[ds.train_indices] == 0]
    idx = np.sort(np.random.default_rng(0).choice(level0, images, replace=False))
    uv, wi, wo, _, _ = texel_queries(ds, idx)
    wi, wo = (a / np.linalg.norm(a, axis=-1, keepdims=True) for a in (wi, wo))
    width = ds.resolution[1]
    column = (uv[:, 0] * width).astype(int)
    tilt, kink = facet_tilts(width)
    exact = analytic_btf(BY_NAME["facets-plastic-0.2-no-parallax"], wi, wo, column)
    pred = predict(model, uv, wi, wo, None, 0.0)[:, 0]
    t = np.radians(tilt[column])
    normal = np.stack([np.sin(t), np.zeros_like(t), np.cos(t)], 1)
    close = (np.sum(normal * wi, 1) < near) | (np.sum(normal * wo, 1) < near)
    theta = np.degrees(np.arccos(wi[:, 2]))
    print(f"{data}, {images} training images, columns away from the kinks: relative RMSE")
    print(f" light θ | all | away from the horizon | near it (cos < {near:g}) | "
          "share of the pairs near it | share of the squared error near it")
    for lo, hi in BANDS:
        band = ~kink[column] & (theta >= lo) & (theta < hi)
        mean = exact[band].mean()
        err = lambda m: np.sqrt(np.mean((pred[m] - exact[m]) ** 2)) / mean
        sq = lambda m: np.sum((pred[m] - exact[m]) ** 2)
        print(f" {lo:2d}–{hi:2d}°  | {err(band):.4f} | {err(band & ~close):.4f} | "
              f"{err(band & close):.4f} | {np.mean(close[band]):.2f} | "
              f"{sq(band & close) / sq(band):.2f}")


if __name__ == "__main__":
    main(*sys.argv[1:])
