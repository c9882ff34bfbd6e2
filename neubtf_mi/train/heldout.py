"""Held-out quality of a trained neural BTF on a dataset (its speed: :mod:`neubtf_mi.evaluate.network_speed`).

PSNR is reported two ways (see docs/training.md, "Which PSNR"):

``psnr_linear``
    on linear RGB radiance as stored, unclamped, peak 1:
    ``10 log10(1 / MSE)``. This is the quantity the loss optimises.
``psnr_srgb``
    on displayable colours: both images clamped to [0, 1] and sRGB-encoded
    (IEC 61966-2-1 curve), peak 1. This is what an image-comparison PSNR of
    rendered/tonemapped BTF images measures.

Queries are texel centres (see :mod:`neubtf_mi.train.batches`), evaluated with
the robust :meth:`NeuralBTF.eval` (clamped >= 0, as the renderer sees it).
"""

from __future__ import annotations


import mitsuba as mi
import numpy as np

from ..metrics import psnr_pair
from .batches import single_lod, texel_queries

CHUNK = 1 << 20


def predict(model, uv, wi, wo, lod, fixed_lod: float | None = None) -> np.ndarray:
    """``model.eval`` on numpy queries (in chunks); returns ``[N, 3]`` float32."""
    out = []
    for a in range(0, len(uv), CHUNK):
        b = slice(a, a + CHUNK)
        q_lod = fixed_lod if fixed_lod is not None else mi.Float(np.asarray(lod[b], np.float32))
        rgb = model.eval(mi.Point2f(*np.asarray(uv[b], np.float32).T),
                         mi.Vector3f(*np.asarray(wi[b], np.float32).T),
                         mi.Vector3f(*np.asarray(wo[b], np.float32).T), q_lod)
        out.append(np.asarray(rgb.numpy(), np.float32).T)    # Color3f.numpy() is [3, N]
    return np.concatenate(out) if out else np.zeros((0, 3), np.float32)


def evaluate(model, dataset, split: str = "test") -> dict:
    """PSNR of ``model`` on every texel of a split's images, overall and per level.

    Returns ``{"split", "images", "samples", "psnr_linear", "psnr_srgb",
    "per_lod": {"0": {...}, ...}}``.
    """
    if split not in ("test", "train"):
        raise ValueError(f"split={split!r}: must be 'test' or 'train'")
    idx = dataset.test_indices if split == "test" else dataset.train_indices
    if len(idx) == 0:
        raise ValueError(f"{dataset.path}: the {split} split is empty; nothing to evaluate")
    uv, wi, wo, lod, ref = texel_queries(dataset, idx)
    pred = predict(model, uv, wi, wo, lod, single_lod(dataset))
    out = {"split": split, "images": int(len(idx)), "samples": int(len(ref)),
           **psnr_pair(pred, ref), "per_lod": {}}
    for level in np.unique(lod):
        m = lod == level
        out["per_lod"][f"{float(level):g}"] = {"samples": int(m.sum()), **psnr_pair(pred[m], ref[m])}
    return out
