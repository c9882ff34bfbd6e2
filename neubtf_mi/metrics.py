"""Image and BTF error metrics (numpy).

PSNR is reported two ways (docs/training.md, "Which PSNR"): on linear RGB as
stored, unclamped, peak 1 (what the loss optimises), and on sRGB-encoded
colours clamped to [0, 1] (what an image-comparison PSNR measures).
"""

from __future__ import annotations

import numpy as np

from .color import srgb_encode


def psnr(mse: float) -> float:
    """PSNR in dB for peak 1 (``inf`` for a perfect match)."""
    return float("inf") if mse <= 0 else float(-10.0 * np.log10(mse))


def psnr_pair(pred: np.ndarray, ref: np.ndarray) -> dict:
    """``{"psnr_linear", "psnr_srgb"}`` of two ``[..., 3]`` linear-RGB arrays."""
    pred, ref = np.asarray(pred, np.float64), np.asarray(ref, np.float64)
    return {"psnr_linear": psnr(float(np.mean((pred - ref) ** 2))),
            "psnr_srgb": psnr(float(np.mean((srgb_encode(pred) - srgb_encode(ref)) ** 2)))}
