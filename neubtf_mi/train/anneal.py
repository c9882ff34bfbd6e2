"""Blur annealing of the neural textures (NeuMIP's trick, kept by the anchor code).

During the first half of training the neural textures are, a few times,
replaced by a mix of themselves and a Gaussian blur of themselves::

    T <- 0.4 T + 0.6 G_sigma * T

with ``sigma`` decaying from :data:`SIGMA0` texels. Early on this couples
neighbouring texels, so the features organise into a smooth map before they
fit detail; the second half of training has no blur. The anchor code
(Traverse-Research/NeuBTF, ``NeuBTF.fuse_blur``) applies it after each of the
first half of its 15 epochs, ``sigma = 8 * 2^(-epoch / 3)``, a kernel of 17
texels at the finest level and about half as many per coarser level. Here:
:data:`APPLICATIONS` times, evenly spaced over the first half of the steps,
with the same ``sigma`` sequence; on level ``k`` the blur is ``sigma / 2^k``
texels of that level (the same extent on the surface), periodic (the textures
tile), truncated at 3 sigma.

Adam's moments are kept (as the anchor's in-place ``copy_`` keeps them).
"""

from __future__ import annotations

import math

import numpy as np

SIGMA0 = 8.0
APPLICATIONS = 7
MIX = 0.4            # weight of the unblurred texture
MIN_SIGMA = 0.3      # a blur narrower than this (in texels) is skipped


def schedule(steps: int) -> dict[int, float]:
    """``{step: sigma}``: after which completed steps (1-based) to blur, and how much."""
    half = steps // 2
    if half < APPLICATIONS:
        return {}
    every = half // APPLICATIONS
    return {every * (k + 1): SIGMA0 * 2.0 ** (-k / 3) for k in range(APPLICATIONS)}


def gaussian_wrap(level: np.ndarray, sigma: float) -> np.ndarray:
    """Separable periodic Gaussian blur of an ``(s, s, C)`` array, ``sigma`` in texels."""
    size = level.shape[0]
    radius = min(int(math.ceil(3 * sigma)), (size - 1) // 2)
    if sigma < MIN_SIGMA or radius < 1:
        return level
    taps = np.exp(-0.5 * (np.arange(-radius, radius + 1) / sigma) ** 2)
    taps /= taps.sum()
    out = level.astype(np.float64)
    for axis in (0, 1):
        out = sum(w * np.roll(out, i - radius, axis=axis) for i, w in enumerate(taps))
    return out.astype(np.float32)


def fuse_blur(pyramid, sigma: float) -> list[np.ndarray]:
    """The levels of ``pyramid`` after one annealing step (as new arrays)."""
    return [MIX * lev + (1 - MIX) * gaussian_wrap(lev, sigma / 2 ** k)
            for k, lev in enumerate(pyramid.to_numpy())]


def apply(model, opt, sigma: float) -> None:
    """Blur-mix every neural texture of ``model`` in the optimiser ``opt``."""
    model.set_params(opt)
    for name, module in model.modules().items():
        opt[f"{name}.pyramid"] = module.pyramid.from_numpy(fuse_blur(module.pyramid, sigma)).buffer
    model.set_params(opt)
