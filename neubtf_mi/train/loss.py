"""The training loss of NeuMIP and the poster: ``MAE + 10 × MSE`` on linear RGB."""

from __future__ import annotations

import drjit as dr

MSE_WEIGHT = 10.0


def btf_loss(pred, target):
    """Mean over samples and channels of ``|d| + 10 d²`` with ``d = pred - target``."""
    d = pred - target
    per_sample = dr.sum(dr.abs(d) + MSE_WEIGHT * dr.square(d)) / 3.0   # sum of 3 channels
    return dr.mean(per_sample)
