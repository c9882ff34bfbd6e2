"""Image and BTF error metrics (numpy).

PSNR is reported two ways (docs/training.md, "Which PSNR"): on linear RGB as
stored, unclamped, peak 1 (what the loss optimises), and on sRGB-encoded
colours clamped to [0, 1] (what an image-comparison PSNR measures).

PSNR at peak 1 flatters dim materials (a render of mean 0.02 gets 50 dB for an
error of 15 %), so renders are also compared in scale-free units
(:func:`scale_free`): the relative RMSE (RMSE / mean of the reference) and the
mean ratio (mean / mean of the reference: a bias shows here even when the
RMSE is small).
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


def scale_free(pred: np.ndarray, ref: np.ndarray) -> dict:
    """``{"rel_rmse", "ratio"}`` of ``pred`` against ``ref`` (same shape, linear):
    ``sqrt(mean (pred - ref)^2) / mean(ref)`` and ``mean(pred) / mean(ref)``."""
    pred, ref = np.asarray(pred, np.float64), np.asarray(ref, np.float64)
    mean = float(ref.mean())
    if not mean > 0:
        raise ValueError(f"scale-free metrics need a reference of positive mean, got {mean}")
    return {"rel_rmse": float(np.sqrt(np.mean((pred - ref) ** 2))) / mean,
            "ratio": float(pred.mean()) / mean}
