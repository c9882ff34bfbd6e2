"""Training losses on linear RGB: ``relative`` (the default), ``10 × MSE`` weighed by the
local radiance, ``mse`` and the poster's (and NeuMIP's) ``MAE + 10 × MSE``.

``LOSSES`` names the choices of ``TrainOptions.loss``: ``poster`` (``neubtf
ablate``'s, to reproduce the poster) and ``log``, the same ``MAE + 10 × MSE`` on
``T(x) = sign(x) log(1 + |x|)``:
an HDR-aware variant, linear for dark values (``T(x) ~ x``) and compressing
bright ones (``T(1.2) = 0.79``), so a few glints weigh less against the rest.
``T`` is smooth, monotone and defined for the raw network's negative outputs.
``mse`` (the default before configuration 5, the ``mse`` recipe's): the ``10 × MSE``
term alone. Why: the targets are Monte Carlo estimates (a few spp per texel), and the
minimiser of ``E|pred - target|`` is the *median* of the target's noise distribution,
that of ``E(pred - target)²`` its mean, which is the value a BTF sample stands for.
Glossy noise is heavy-tailed (most samples miss the highlight, a few hit it hard:
median < mean), so the MAE term pulls highlights dark. On the fidelity suite ``mse``
has the smaller worst mean bias in every class at an equal median than the poster's
(experiments/default-recipe); it is unbiased (tests/test_training_options.py).
``relative`` (the default): ``10 d² / (sg(m) + ε)²``, ε ``train.relative_eps`` (default
:data:`RELATIVE_EPS`), ``m`` the mean of the prediction's
three channels and ``sg`` a stop-gradient (RawNeRF's loss, Mildenhall et al. 2022,
eq. 6): each residual weighs relative to the local radiance, so glints do not
dominate the dim texels, and it stays unbiased, since the weight depends on the
prediction alone: for a fixed query, the expected gradient ``2 w(p) E[p - t]``
vanishes at ``p = E[t]``, the mean. Per query only: a network that cannot fit every
query trades residuals between queries by their weights, and a mean over many queries
(a pixel, a render) is not kept. On the fidelity suite's photographed diffuse material
under a grazing light, configuration 5 with this loss renders 6-10 % dark at
ε 0.05 and 0.2 alike, where MSE is within 1-5 % (experiments/diffuse-seeds,
experiments/relative-eps). The default ε 1 weighs a residual by ``1 / (1 + m)²``:
within a factor 0.6 of MSE's weight up to ``m = 0.3`` (the suite's diffuse data average
0.03-0.04), a quarter at ``m = 1``, and relative at the glints above it (0.04-0.08 % of a
plastic's values), which keeps the photograph's mean (ratio 0.96-1.00) and part of the
glossy and conductor gains.
``cosine``: ``10 d² / max(cos θ_l, COSINE_FLOOR)²``, the MSE of the reflectance factor
``ρ = B / cos θ_l`` rather than of the BTF value ``B`` (docs/radiometry.md: ``B``
carries the light's foreshortening). Under plain MSE a residual at a light 75° from the
normal weighs ``cos² 75° = 0.07`` of one at normal light, for the same relative error;
this one weighs them alike. Unbiased too: the weight depends on the query alone.

Every loss takes ``(pred, target, wi)``, ``wi`` the light direction of each sample
(local frame, ``z`` the normal); only ``cosine`` reads it.
"""


from __future__ import annotations

import functools

import drjit as dr

MSE_WEIGHT = 10.0


def poster_loss(pred, target, wi=None):
    """Mean over samples and channels of ``|d| + 10 d²`` with ``d = pred - target``."""
    d = pred - target
    per_sample = dr.sum(dr.abs(d) + MSE_WEIGHT * dr.square(d)) / 3.0   # sum of 3 channels
    return dr.mean(per_sample)


def _log_encode(x):
    return dr.copysign(dr.log(1.0 + dr.abs(x)), x)


def log_loss(pred, target, wi=None):
    """:func:`poster_loss` on ``sign(x) log(1 + |x|)`` of both sides."""
    return poster_loss(_log_encode(pred), _log_encode(target))


def mse_loss(pred, target, wi=None):
    """Mean over samples and channels of ``10 d²``: unbiased for noisy targets."""
    d = pred - target
    return dr.mean(dr.sum(MSE_WEIGHT * dr.square(d)) / 3.0)


#: Radiance added to the prediction in the ``relative`` loss's weight, the default of
#: ``train.relative_eps``: below it a residual weighs about as in plain MSE (a white
#: diffuse texel under normal light is 1/pi; the fidelity suite's diffuse data average
#: 0.03-0.04; 0.05, 0.2 and 1 were measured in experiments/relative-eps; 0.05 is the
#: ``lobe-relative`` recipe's).
RELATIVE_EPS = 1.0


def relative_loss(pred, target, wi=None, eps: float = RELATIVE_EPS):
    """Mean over samples of ``10 |d|² / 3 / (sg(mean rgb of pred) + eps)²``."""
    d = pred - target
    scale = dr.detach(dr.abs(pred.x + pred.y + pred.z)) / 3.0 + eps
    return dr.mean(dr.sum(MSE_WEIGHT * dr.square(d)) / (3.0 * dr.square(scale)))


#: The light cosine below which the ``cosine`` loss's weight stops growing: the data's
#: cap is 80° (``data/directions.py``, cos 80° = 0.17), so it only guards the weight.
COSINE_FLOOR = 0.1


def cosine_loss(pred, target, wi):
    """Mean over samples of ``10 |d|² / 3 / max(cos θ_l, COSINE_FLOOR)²``."""
    d = pred - target
    cos = dr.maximum(wi.z, COSINE_FLOOR)
    return dr.mean(dr.sum(MSE_WEIGHT * dr.square(d)) / (3.0 * dr.square(cos)))


#: The losses by name: ``LOSSES[k]`` is the function ``<k>_loss`` of this module.
LOSSES = {f.__name__.removesuffix("_loss"): f
          for f in (mse_loss, poster_loss, log_loss, relative_loss, cosine_loss)}


def loss_function(name: str, relative_eps: float = RELATIVE_EPS):
    """``LOSSES[name]`` with its constant: ``relative_eps`` for the ``relative`` loss."""
    if name == "relative":
        return functools.partial(relative_loss, eps=relative_eps)
    return LOSSES[name]
