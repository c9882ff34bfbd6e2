"""UBO2014 ``.btf`` -> the neubtf dataset format (``neubtf convert-ubo``).

Reads with :mod:`neubtf_mi.data.ubo2014`, writes with :class:`~neubtf_mi.data.dataset.DatasetWriter`.
Per image: each stored image is one measured (view, light) pair. Per texel: each
texel of each training image its own pair of all 22,801, the held-out images whole
fixed-pair images. numpy only. See ``docs/ubo2014.md``.
"""

from __future__ import annotations

import os
from typing import Iterator

import numpy as np

from .ubo2014 import EFFECTS, COLOR_MODELS, UBOBTF, read_btf

def select_pairs(num_views: int, num_lights: int, pairs=None, seed: int = 0) -> np.ndarray:
    """(view, light) index pairs [N, 2]: all (None), a random subset (int), or as given."""
    total = num_views * num_lights
    if pairs is None:
        flat = np.arange(total)
    elif isinstance(pairs, (int, np.integer)):
        if not 1 <= int(pairs) <= total:
            raise ValueError(f"pairs must be in [1, {total}], got {pairs}")
        flat = np.sort(np.random.default_rng(seed).choice(total, int(pairs), replace=False))
    else:
        p = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
        if p.size and (p[:, 0].min() < 0 or p[:, 0].max() >= num_views
                       or p[:, 1].min() < 0 or p[:, 1].max() >= num_lights):
            raise ValueError("pairs contain out-of-range (view, light) indices")
        return p
    return np.stack([flat // num_lights, flat % num_lights], axis=1)


def _area_matrix(n_in: int, n_out: int) -> np.ndarray:
    """[n_out, n_in] box-filter weights (exact overlap of pixel footprints)."""
    edges = np.linspace(0.0, n_in, n_out + 1)
    lo, hi = edges[:-1, None], edges[1:, None]
    x = np.arange(n_in)[None, :]
    w = np.clip(np.minimum(hi, x + 1) - np.maximum(lo, x), 0.0, None)
    return (w / w.sum(axis=1, keepdims=True)).astype(np.float32)


def resize_area(images: np.ndarray, height: int, width: int) -> np.ndarray:
    """Area-average resampling of [N, H, W, C] to [N, height, width, C] (downsampling)."""
    n, h, w, c = images.shape
    if (h, w) == (height, width):
        return images
    if height > h or width > w:
        raise ValueError(f"resolution {height} x {width} exceeds the BTF's {h} x {w} texels")
    ry, rx = _area_matrix(h, height), _area_matrix(w, width)
    return np.einsum("yh,nhwc,xw->nyxc", ry, images, rx, optimize=True).astype(np.float32)


def _resolution(btf: UBOBTF, resolution):
    if resolution is None:
        return btf.height, btf.width
    if isinstance(resolution, (int, np.integer)):
        return int(resolution), int(resolution)
    h, w = resolution
    return int(h), int(w)


def iter_samples(btf: UBOBTF, pairs: np.ndarray, *, resolution=None, scale: float = 1.0,
                 flip_rows: bool = False, chunk: int = 16
                 ) -> Iterator[tuple[int, np.ndarray, np.ndarray, np.ndarray, np.ndarray]]:
    """Yield ``(start, rgb [n,H,W,3], wi [n,3], wo [n,3], lod [n])`` in our convention.

    ``wi`` is the light direction, ``wo`` the view direction (unit, z up, away from the
    surface); ``rgb`` is :meth:`UBOBTF.radiance` (cos(theta_i) included), clipped at 0
    (the truncated factorisation rings slightly negative), optionally area-resampled.
    """
    h, w = _resolution(btf, resolution)
    for start in range(0, len(pairs), chunk):
        p = pairs[start:start + chunk]
        rgb = btf.radiance(p[:, 0], p[:, 1], scale=scale)
        if flip_rows:
            rgb = rgb[:, ::-1]
        rgb = np.maximum(resize_area(rgb, h, w), 0.0).astype(np.float32)
        yield (start, np.ascontiguousarray(rgb), btf.lights[p[:, 1]].astype(np.float32),
               btf.views[p[:, 0]].astype(np.float32), np.zeros(len(p), np.float32))


def dataset_meta(btf: UBOBTF, pairs: np.ndarray, *, resolution=None, scale: float = 1.0,
                 flip_rows: bool = False, seed: int = 0) -> dict:
    """The ``meta`` dictionary written with a converted dataset."""
    h, w = _resolution(btf, resolution)
    return {
        "source": "UBO2014",
        "file": os.path.basename(btf.path),
        "signature": btf.signature,
        "effects": dict(EFFECTS),
        "num_views": btf.num_views, "num_lights": btf.num_lights,
        "num_pairs": int(len(pairs)),
        "original_resolution": [btf.height, btf.width],
        "resolution": [h, w],
        "color_model": COLOR_MODELS.get(btf.color_model, str(btf.color_model)),
        "cosine_flag_in_file": bool(btf.cosine_flag),
        "radiometry": "radiance toward wo for unit irradiance perpendicular to wi "
                      "(cos(theta_i) included); value = scale * ABRDF * cos(theta_i)",
        "scale": float(scale),
        "flip_rows": bool(flip_rows),
        "seed": int(seed),
        "measurement_setup": btf.meta["measurement_setup"],
        "ppmm": btf.meta["ppmm"],
    }


def texel_pair_map(n_images: int, texels: int, total: int, seed=0,
                   chunk: int = 4096) -> np.ndarray:
    """Per-texel pair indices [n_images, texels] (uint16/uint32) into ``total`` pairs.

    Stratified over the flat pair index ``view * n_lights + light``: every texel takes
    exactly one pair from each of ``n_images`` equal blocks of the index range (so it
    sees every view about equally often, lights at random within a block), the block
    that lands in image ``n`` being a random permutation per texel. Texels are drawn
    ``chunk`` at a time, each chunk from its own seed ``(seed, chunk start)``.
    """
    if not 1 <= n_images <= total:
        raise ValueError(f"per-texel images must be in [1, {total}] (one pair per block "
                         f"of the {total} pairs), got {n_images}")
    out = np.empty((n_images, texels), np.uint16 if total < 1 << 16 else np.uint32)
    ranks = np.arange(n_images)
    for t0 in range(0, texels, chunk):
        t1 = min(texels, t0 + chunk)
        rng = np.random.default_rng([*np.atleast_1d(seed).tolist(), t0])
        block = rng.permuted(np.broadcast_to(ranks, (t1 - t0, n_images)), axis=1)
        flat = np.floor((block + rng.random(block.shape)) * (total / n_images))
        out[:, t0:t1] = np.minimum(flat, total - 1).astype(out.dtype).T
    return out


def _iter_texel_samples(btf: UBOBTF, pair_map: np.ndarray, *, resolution, scale: float,
                        flip_rows: bool, chunk: int = 2):
    """Yield ``(start, rgb [k,h,w,3], wi [k,h,w,3], wo [k,h,w,3], lod [k])`` for per-texel
    pairs ``pair_map`` [N, h*w] (flat indices, output texels). Downsampling must be by
    whole factors: output texel (y, x) is the mean of its f x f block of input texels,
    all decoded with that output texel's pair."""
    h, w = resolution
    H, W = btf.height, btf.width
    if H % h or W % w:
        raise ValueError(f"{btf.path}: per-texel conversion needs a resolution that divides "
                         f"the BTF's {H} x {W} texels (got {h} x {w})")
    fy, fx = H // h, W // w
    for start in range(0, len(pair_map), chunk):
        flat = pair_map[start:start + chunk].astype(np.int64).reshape(-1, h, w)
        src = flat[:, ::-1] if flip_rows else flat          # the map in the file's rows
        up = np.repeat(np.repeat(src, fy, 1), fx, 2)        # [k, H, W]
        rgb = btf.texel_radiance(up // btf.num_lights, up % btf.num_lights, scale=scale)
        rgb = rgb.reshape(len(flat), h, fy, w, fx, 3).mean(axis=(2, 4))
        if flip_rows:
            rgb = rgb[:, ::-1]
        v, l = flat // btf.num_lights, flat % btf.num_lights
        yield (start, np.ascontiguousarray(np.maximum(rgb, 0.0), np.float32),
               btf.lights[l].astype(np.float32), btf.views[v].astype(np.float32),
               np.zeros(len(flat), np.float32))


#: Images of a per-texel conversion when ``pairs`` is not given: the disk cost of the
#: per-image default of earlier releases (2,000 whole images).
PER_TEXEL_IMAGES = 2000


def convert(btf_path, out_dir, *, pairs=None, resolution=None, seed: int = 0,
            overwrite: bool = False, scale: float = 1.0, flip_rows: bool = False,
            dtype: str = "float16", test_fraction: float = 0.1, chunk: int = 16,
            progress=None, per_texel: bool = False) -> dict:
    """Convert a UBO ``.btf`` into our dataset format (lod 0 only; UBO has one scale).

    ``pairs``: None = all 151 x 151, an int = that many random pairs (``seed``), or an
    explicit [N, 2] array of (view, light) indices. ``resolution``: None, R or (H, W)
    (area downsampling). ``progress``: optional callable ``progress(n_new_images)``.
    ``per_texel``: ``pairs`` (an int, default :data:`PER_TEXEL_IMAGES`) is the number of
    images; ``test_fraction`` of them are whole fixed-pair images (the held-out split),
    the others draw one pair per texel from all measured pairs (:func:`texel_pair_map`).
    Returns the meta dictionary handed to the dataset writer.
    """
    from .dataset import DatasetWriter

    btf = read_btf(btf_path)
    if per_texel:
        return _convert_per_texel(btf, out_dir, images=PER_TEXEL_IMAGES if pairs is None
                                  else pairs, resolution=resolution, seed=seed,
                                  overwrite=overwrite, scale=scale, flip_rows=flip_rows,
                                  dtype=dtype, test_fraction=test_fraction, chunk=chunk,
                                  progress=progress)
    p = select_pairs(btf.num_views, btf.num_lights, pairs, seed)
    if len(p) == 0:
        raise ValueError(f"{btf_path}: no (view, light) pairs selected")
    meta = dataset_meta(btf, p, resolution=resolution, scale=scale, flip_rows=flip_rows, seed=seed)
    h, w = meta["resolution"]
    with DatasetWriter(out_dir, len(p), h, w, dtype, meta, test_fraction=test_fraction,
                       seed=seed, overwrite=overwrite) as writer:
        for start, rgb, wi, wo, lod in iter_samples(btf, p, resolution=(h, w), scale=scale,
                                                    flip_rows=flip_rows, chunk=chunk):
            writer.write(start, rgb, wi, wo, lod)
            if progress is not None:
                progress(len(rgb))
        writer.close()
    return meta


def _convert_per_texel(btf: UBOBTF, out_dir, *, images, resolution, seed, overwrite, scale,
                       flip_rows, dtype, test_fraction, chunk, progress) -> dict:
    from .dataset import DatasetWriter

    if not isinstance(images, (int, np.integer)) or images < 2:
        raise ValueError(f"{btf.path}: a per-texel conversion takes a number of images "
                         f"(>= 2) as pairs, got {images!r}")
    total = btf.num_views * btf.num_lights
    n_test = min(max(1, int(round(test_fraction * images))), images - 1) if test_fraction else 0
    fixed = select_pairs(btf.num_views, btf.num_lights, n_test, seed) if n_test else \
        np.zeros((0, 2), np.int64)
    meta = dataset_meta(btf, fixed, resolution=resolution, scale=scale, flip_rows=flip_rows,
                        seed=seed)
    h, w = meta["resolution"]
    n_train = int(images) - n_test
    meta["num_pairs"] = total
    meta["per_texel"] = {"images": int(images), "fixed_pair_test_images": n_test,
                         "design": "per texel, one pair from each of n_train equal blocks "
                                   "of the flat (view, light) index"}
    pair_map = texel_pair_map(n_train, h * w, total, seed=[seed, 1])
    with DatasetWriter(out_dir, int(images), h, w, dtype, meta, test_fraction=test_fraction,
                       seed=seed, overwrite=overwrite, per_texel=True,
                       test_images=np.arange(n_test)) as writer:
        for start, rgb, wi, wo, lod in iter_samples(btf, fixed, resolution=(h, w), scale=scale,
                                                    flip_rows=flip_rows, chunk=chunk):
            writer.write(start, rgb, wi, wo, lod)
            if progress is not None:
                progress(len(rgb))
        for start, rgb, wi, wo, lod in _iter_texel_samples(btf, pair_map, resolution=(h, w),
                                                           scale=scale, flip_rows=flip_rows):
            writer.write(n_test + start, rgb, wi, wo, lod)
            if progress is not None:
                progress(len(rgb))
        writer.close()
    return meta
