"""Training batches and held-out samples drawn from a :class:`BTFDataset`.

A *sample* is one texel ``(x, y)`` of one image ``n`` of the dataset: the query
``(uv, wi[n], wo[n], lod[n])`` and the target ``rgb[n, y, x]``; with per-texel
directions the query's pair is ``wi[n, y, x], wo[n, y, x]``,
gathered with the same index as the target (one gather per query either way).

Where in the texel? The generator renders texel ``(x, y)`` at level ``k`` as
the box average over the ``2^k x 2^k``-texel footprint *centred on the texel
centre* ``((x + 0.5) / W, (y + 0.5) / H)`` (docs/generator.md). So the value
belongs to the texel centre, and that is the default (``uv_mode="centre"``):
with a neural texture of the dataset's resolution, bilinear sampling at a
texel centre reads exactly one neural texel, so every neural texel is fitted to
its own data texel. ``uv_mode="jitter"`` draws uv uniformly inside the texel
instead; it asks the (bilinear) texture to reproduce the texel's value at every
sub-texel position, which blurs it (lower PSNR at the centres) but is an
option for data whose texels are point samples at random positions.

:class:`DatasetBatches` has the ``batches(step) -> Batch`` shape of
:class:`ArrayBatches` (below): batch ``k`` depends only on
``(seed, k)`` (a PCG32 stream per step, :func:`batch_rng`),
so a resumed run draws exactly the batches an uninterrupted one would.
"""

from __future__ import annotations

from dataclasses import dataclass

import drjit as dr
import mitsuba as mi
import numpy as np

UV_MODES = ("centre", "jitter")

#: Train images larger than this stay on the host (memory-mapped) and batches
#: are gathered with numpy from the same random indices.
DEVICE_BYTES_LIMIT = 1 << 30


def single_lod(dataset) -> float | None:
    """The dataset's only level of detail as a Python float, or None if it has several.

    Passing a Python float to the model resolves the level while tracing, so a
    single-level dataset pays nothing for level of detail.
    """
    lods = dataset.lods
    return float(lods[0]) if len(lods) == 1 else None


class DatasetBatches:
    """Random ``(image, texel)`` batches from the train (or any) split of a dataset."""

    def __init__(self, dataset, batch_size: int = 65536, seed: int = 0,
                 uv_mode: str = "centre", indices=None):
        if uv_mode not in UV_MODES:
            raise ValueError(f"uv_mode={uv_mode!r}: must be one of {UV_MODES}")
        if int(batch_size) < 1:
            raise ValueError(f"batch_size={batch_size}: must be a positive integer")
        idx = np.asarray(dataset.train_indices if indices is None else indices, np.int64)
        if idx.size == 0:
            raise ValueError(f"{dataset.path}: the split to train on is empty "
                             "(meta.json 'split' lists no images)")
        self.batch_size, self.seed, self.uv_mode = int(batch_size), int(seed), uv_mode
        self.h, self.w = dataset.resolution
        self.n = int(idx.size)
        self.lod = single_lod(dataset)
        self.per_texel = dataset.per_texel
        self.lods = mi.Float(dataset.lod[idx].astype(np.float32))
        nbytes = self.n * self.h * self.w * 12 * (3 if self.per_texel else 1)
        self.host = nbytes > DEVICE_BYTES_LIMIT
        if not self.host:
            def flat(a):
                return np.asarray(a[idx], dtype=np.float32).reshape(-1, 3).T
            self.rgb = mi.Color3f(*flat(dataset.rgb))
            self.wi, self.wo = mi.Vector3f(*flat(dataset.wi)), mi.Vector3f(*flat(dataset.wo))
        else:
            self.dataset, self.host_idx = dataset, idx

    def __call__(self, step: int) -> Batch:
        rng = batch_rng(self.seed, step, self.batch_size)
        img = rng.next_uint32_bounded(self.n)
        x = rng.next_uint32_bounded(self.w)
        y = rng.next_uint32_bounded(self.h)
        if self.uv_mode == "centre":
            jx = jy = 0.5
        else:
            jx, jy = rng.next_float32(), rng.next_float32()
        uv = mi.Point2f((mi.Float(x) + jx) / self.w, (mi.Float(y) + jy) / self.h)
        lod = self.lod if self.lod is not None else dr.gather(mi.Float, self.lods, img)
        if self.host:
            n, yy, xx = self.host_idx[img.numpy()], y.numpy(), x.numpy()
            ds = self.dataset
            rgb = mi.Color3f(*np.asarray(ds.rgb[n, yy, xx], np.float32).T)
            wi, wo = ds.directions(n, yy * self.w + xx) if self.per_texel else ds.directions(n)
            return Batch(uv, mi.Vector3f(*np.asarray(wi, np.float32).T),
                         mi.Vector3f(*np.asarray(wo, np.float32).T), lod, rgb)
        texel = (img * self.h + y) * self.w + x
        rgb = dr.gather(mi.Color3f, self.rgb, texel)
        pair = texel if self.per_texel else img
        return Batch(uv, dr.gather(mi.Vector3f, self.wi, pair),
                     dr.gather(mi.Vector3f, self.wo, pair), lod, rgb)


def texel_queries(dataset, images, texels=None):
    """Texel-centre queries of ``images`` (all texels, or the flat texel ids ``texels``
    paired one-to-one with ``images``). Returns numpy ``(uv, wi, wo, lod, rgb)``."""
    h, w = dataset.resolution
    images = np.asarray(images, np.int64)
    if texels is None:
        texels = np.tile(np.arange(h * w), len(images))
        images = np.repeat(images, h * w)
    y, x = np.divmod(np.asarray(texels, np.int64), w)
    uv = np.stack([(x + 0.5) / w, (y + 0.5) / h], 1).astype(np.float32)
    rgb = np.asarray(dataset.rgb[images, y, x], np.float32)
    wi, wo = dataset.directions(images, y * w + x if dataset.per_texel else None)
    return uv, wi, wo, dataset.lod[images], rgb


def heldout_subset(dataset, n_samples: int = 32768, seed: int = 1234):
    """A fixed random subset of test-split texels (the progress bar's PSNR).

    Falls back to the train split, with a note, when the dataset has no test split.
    Returns ``(uv, wi, wo, lod, rgb, split_name)`` as numpy arrays.
    """
    idx, split = dataset.test_indices, "test"
    if len(idx) == 0:
        idx, split = dataset.train_indices, "train (no test split)"
    h, w = dataset.resolution
    rng = np.random.default_rng(seed)
    total = len(idx) * h * w
    if total <= n_samples:
        return (*texel_queries(dataset, idx), split)
    pick = np.sort(rng.choice(total, size=n_samples, replace=False))
    img, tex = np.divmod(pick, h * w)
    return (*texel_queries(dataset, idx[img], tex), split)


# -- batches -------------------------------------------------------------------
# A *sampler* is any callable ``sampler(step) -> Batch`` (the BTF's training
# objective, neubtf_mi.train.trainer.BTFFit, asks one for each step's batch).

@dataclass
class Batch:
    uv: mi.Point2f
    wi: mi.Vector3f
    wo: mi.Vector3f
    lod: object          # mi.Float, or a Python float for single-level data
    rgb: mi.Color3f


def step_seed(seed: int, step: int) -> tuple[int, int]:
    """PCG32 ``(initstate, initseq)`` for a step: independent streams per step."""
    return (int(seed) * 0x9E3779B97F4A7C15 + 0x853C49E6748FEA9B) % 2**64, int(step)


def batch_rng(seed: int, step: int, size: int) -> "mi.PCG32":
    """The random stream of batch ``step``: a function of ``(seed, step)`` only.

    The seeds are opaque (not literals), so one compiled kernel serves every
    step instead of a recompilation per step.
    """
    state, seq = step_seed(seed, step)
    return mi.PCG32(size, dr.opaque(mi.UInt64, state),
                    dr.opaque(mi.UInt64, seq) + dr.arange(mi.UInt64, size))


class ArrayBatches:
    """Random batches (with replacement) from flat sample arrays.

    ``uv [N,2]``, ``wi [N,3]``, ``wo [N,3]``, ``lod [N]`` (or a scalar) and
    ``rgb [N,3]`` as numpy arrays; batch ``k`` depends only on ``(seed, k)``.
    """

    def __init__(self, uv, wi, wo, lod, rgb, batch_size: int = 65536, seed: int = 0):
        n = len(rgb)
        for name, a, w in (("uv", uv, 2), ("wi", wi, 3), ("wo", wo, 3), ("rgb", rgb, 3)):
            a = np.asarray(a)
            if a.shape != (n, w):
                raise ValueError(f"ArrayBatches: {name} has shape {a.shape}, expected ({n}, {w})")
            if not np.all(np.isfinite(a)):
                raise ValueError(f"ArrayBatches: {name} contains NaN or Inf")
        self.n = n
        self.batch_size = int(batch_size)
        self.seed = seed
        self.uv = mi.Point2f(*np.asarray(uv, np.float32).T)
        self.wi = mi.Vector3f(*np.asarray(wi, np.float32).T)
        self.wo = mi.Vector3f(*np.asarray(wo, np.float32).T)
        self.rgb = mi.Color3f(*np.asarray(rgb, np.float32).T)
        self.lod = float(lod) if np.ndim(lod) == 0 else mi.Float(np.asarray(lod, np.float32))

    def __call__(self, step: int) -> Batch:
        idx = batch_rng(self.seed, step, self.batch_size).next_uint32_bounded(self.n)
        g = lambda T, a: dr.gather(T, a, idx)
        lod = self.lod if isinstance(self.lod, float) else g(mi.Float, self.lod)
        batch = Batch(g(mi.Point2f, self.uv), g(mi.Vector3f, self.wi), g(mi.Vector3f, self.wo),
                      lod, g(mi.Color3f, self.rgb))
        # Materialise the batch in its own small kernel. Left lazy, the gathers
        # from the (large) sample arrays are fused into the training kernels,
        # which then cost time proportional to the *source* size
        # (experiments/training-step-layout).
        dr.eval(batch.uv, batch.wi, batch.wo, batch.lod, batch.rgb)
        return batch
