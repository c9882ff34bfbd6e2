"""The optimisation step: Dr.Jit autodiff + Adam on a neural BTF.

:func:`train_step` is the one place where a step is written; the BTF's objective
in the one training loop (:class:`neubtf_mi.train.trainer.BTFFit`, behind
``neubtf train`` and :func:`~neubtf_mi.train.trainer.train`) calls it on a batch
from a batch sampler (:mod:`neubtf_mi.train.batches`: ``sampler(step) -> Batch``).
"""

from __future__ import annotations

import drjit as dr

from ..model import gemm_backward
from ..model.pyramid import expanded_scatters
from .batches import Batch


def make_optimizer(model, lr: float = 1e-3, **adam_args) -> "dr.opt.Adam":
    """Adam over every parameter of ``model`` (pyramids and MLPs)."""
    opt = dr.opt.Adam(lr=lr, **adam_args)
    for key, value in model.params().items():
        opt[key] = value
    return opt


def backpropagate(model, batch: Batch, loss_fn, fast: bool = True):
    """Loss of ``model`` on ``batch``, and its gradient in the parameters' ``.grad``.

    The function differentiated is ``model.query``, the one the BSDF renders
    with. ``fast`` (what training uses) changes how the gradient is computed,
    not what it is (tests/test_gradients.py checks that it is the same):

    * the MLPs' weight gradients as one GEMM per layer over the batch
      (:mod:`neubtf_mi.model.gemm_backward`);
    * the pyramids' gradient scatters without atomics
      (:func:`neubtf_mi.model.pyramid.expanded_scatters`).

    ``fast=False`` is Dr.Jit's plain autodiff of the same function. ``loss_fn``
    is one of :data:`neubtf_mi.train.loss.LOSSES`. Returns the (lazy) loss.
    """
    with gemm_backward.enabled(fast):
        pred = model.query(batch.uv, batch.wi, batch.wo, batch.lod)
    loss = loss_fn(pred, batch.rgb, batch.wi)
    dr.schedule(loss)     # computed with the step, not again when it is read back
    pyramids = [m.pyramid for m in model.modules().values()] if fast else []
    with expanded_scatters(pyramids):
        dr.backward(loss)
    return loss


def train_step(model, opt, batch: Batch, loss_fn):
    """One Adam step on ``batch`` (docs/training.md, "Training speed"); returns the (lazy) loss."""
    model.set_params(opt)
    loss = backpropagate(model, batch, loss_fn)
    opt.step()
    return loss
