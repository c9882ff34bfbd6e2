"""Reading user height/albedo images and resampling them periodically (numpy + mi.Bitmap).

* A height map is a grey-level image (PNG 8/16 bit or EXR); PNG values are taken as
  they are (no gamma), scaled to [0, 1]. An RGB(A) file is accepted only if its colour
  channels are equal (a grey image saved as RGB).
* An albedo map is RGB (or grey); PNG/JPEG are sRGB-encoded and decoded to linear,
  EXR is linear already.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..bitmap_threads import bitmap_threads

from ..color import srgb_to_linear

LINEAR_SUFFIXES = (".exr", ".hdr", ".pfm")


def read_image(path) -> tuple[np.ndarray, np.ndarray | None, bool]:
    """``(pixels, alpha, linear)``: float32 ``[h, w, c]`` in the file's own encoding
    (integers scaled to [0, 1]), its alpha ``[h, w]`` or None, and whether the file
    is linear (EXR, HDR, PFM)."""
    import mitsuba as mi
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such image file")
    try:
        with bitmap_threads():           # Mitsuba's EXR reader deadlocks a pool of one
            raw = np.array(mi.Bitmap(str(path)), copy=True)
    except Exception as exc:  # Mitsuba raises RuntimeError with its own message
        raise ValueError(f"{path}: cannot read image ({exc})") from None
    if np.issubdtype(raw.dtype, np.integer):
        data = raw.astype(np.float32) / np.iinfo(raw.dtype).max
    else:
        data = raw.astype(np.float32)
    if data.ndim == 2:
        data = data[..., None]
    alpha = None
    if data.shape[2] in (2, 4):
        data, alpha = data[..., :-1], data[..., -1]
    if not np.isfinite(data).all():
        bad = int((~np.isfinite(data)).any(axis=2).sum())
        raise ValueError(f"{path}: {bad} pixels are NaN or infinite")
    return data, alpha, path.suffix.lower() in LINEAR_SUFFIXES


def load_height(path) -> np.ndarray:
    """Height map [h, w] float32 from a grey-level image."""
    data, _, _ = read_image(path)
    if data.shape[2] == 3:
        if np.abs(data - data[..., :1]).max() > 1.0 / 255:
            raise ValueError(f"{path}: a height map must be a grey-level image, this one "
                             "has colour (its R, G, B channels differ)")
        data = data[..., :1]
    height = data[..., 0]
    if height.min() < 0:
        raise ValueError(f"{path}: height map has negative values")
    if min(height.shape) < 2:
        raise ValueError(f"{path}: image of {height.shape[1]}x{height.shape[0]} is too small")
    return height


def load_albedo(path) -> np.ndarray:
    """Linear albedo [h, w, 3] float32 (sRGB-decoded unless the file is EXR/HDR)."""
    data, _, linear = read_image(path)
    if data.shape[2] == 1:
        data = np.repeat(data, 3, axis=2)
    if not linear:
        data = srgb_to_linear(data)
    if data.min() < 0 or data.max() > 1:
        raise ValueError(f"{path}: albedo values must lie in [0, 1] (found "
                         f"{data.min():.3g} .. {data.max():.3g})")
    return data.astype(np.float32)


def resample_periodic(img: np.ndarray, resolution: int) -> np.ndarray:
    """Resample [h, w] or [h, w, c] to [resolution, resolution(, c)], treating the image
    as periodic: bilinear with wrap-around, box-averaged over ceil(h/res) x ceil(w/res)
    sub-samples per output texel when shrinking."""
    img = np.asarray(img, np.float32)
    h, w = img.shape[:2]
    if (h, w) == (resolution, resolution):
        return img.copy()

    def axis(n_in):
        ss = max(1, -(-n_in // resolution))
        t = (np.arange(resolution)[:, None] + (np.arange(ss)[None, :] + 0.5) / ss)
        pos = t.ravel() / resolution * n_in - 0.5
        i0 = np.floor(pos).astype(int)
        return i0 % n_in, (i0 + 1) % n_in, (pos - i0).astype(np.float32), ss

    y0, y1, fy, sy = axis(h)
    x0, x1, fx, sx = axis(w)
    extra = (None,) * (img.ndim - 2)
    fyc = fy[(slice(None), None) + extra]
    fxc = fx[(None, slice(None)) + extra]
    top = img[y0][:, x0] * (1 - fxc) + img[y0][:, x1] * fxc
    bot = img[y1][:, x0] * (1 - fxc) + img[y1][:, x1] * fxc
    out = top * (1 - fyc) + bot * fyc
    out = out.reshape((resolution, sy, resolution, sx) + img.shape[2:]).mean(axis=(1, 3))
    return out.astype(np.float32)
