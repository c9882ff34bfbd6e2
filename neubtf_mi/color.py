"""sRGB transfer curve (IEC 61966-2-1): linear radiance <-> displayable colours.

Used for PNGs (previews, comparisons) and for the sRGB PSNR of
:mod:`neubtf_mi.metrics`. Pure numpy.
"""

from __future__ import annotations

import numpy as np


def srgb_encode(x: np.ndarray) -> np.ndarray:
    """Linear -> sRGB-encoded, after clamping to [0, 1] (inverse of srgb_to_linear)."""
    x = np.clip(x, 0.0, 1.0)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1 / 2.4) - 0.055)


def srgb_to_linear(c: np.ndarray) -> np.ndarray:
    c = np.asarray(c, np.float32)
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4).astype(np.float32)
