"""The optimisation step: Dr.Jit autodiff + Adam on a neural BTF.

:func:`train_step` is the one place where a step is written; the full trainer
(checkpoints, dataset sampling) and :func:`fit` both call it. A *sampler* is any
callable ``sampler(step) -> Batch``; :class:`ArraySampler` draws random batches
from arrays of ``(uv, wi, wo, lod) -> rgb`` samples, deterministically for a
given seed and step (so an interrupted run can resume exactly).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import drjit as dr
import mitsuba as mi
import numpy as np

from ..model import gemm_backward
from ..model.pyramid import expanded_scatters
from .loss import btf_loss


@dataclass
class Batch:
    uv: mi.Point2f
    wi: mi.Vector3f
    wo: mi.Vector3f
    lod: object          # mi.Float, or a Python float for single-level data
    rgb: mi.Color3f


def make_optimizer(model, lr: float = 1e-3, **adam_args) -> "dr.opt.Adam":
    """Adam over every parameter of ``model`` (pyramids and MLPs)."""
    opt = dr.opt.Adam(lr=lr, **adam_args)
    for key, value in model.params().items():
        opt[key] = value
    return opt


def backpropagate(model, batch: Batch, fast: bool = True, loss_fn=btf_loss):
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
    loss = loss_fn(pred, batch.rgb)
    dr.schedule(loss)     # computed with the step, not again when it is read back
    pyramids = [m.pyramid for m in model.modules().values()] if fast else []
    with expanded_scatters(pyramids):
        dr.backward(loss)
    return loss


def train_step(model, opt, batch: Batch, loss_fn=btf_loss):
    """One Adam step on ``batch`` (docs/training.md, "Training speed"); returns the (lazy) loss."""
    model.set_params(opt)
    loss = backpropagate(model, batch, loss_fn=loss_fn)
    opt.step()
    return loss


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


class ArraySampler:
    """Random batches (with replacement) from flat sample arrays.

    ``uv [N,2]``, ``wi [N,3]``, ``wo [N,3]``, ``lod [N]`` (or a scalar) and
    ``rgb [N,3]`` as numpy arrays; batch ``k`` depends only on ``(seed, k)``.
    """

    def __init__(self, uv, wi, wo, lod, rgb, batch_size: int = 65536, seed: int = 0):
        n = len(rgb)
        for name, a, w in (("uv", uv, 2), ("wi", wi, 3), ("wo", wo, 3), ("rgb", rgb, 3)):
            a = np.asarray(a)
            if a.shape != (n, w):
                raise ValueError(f"fit: {name} has shape {a.shape}, expected ({n}, {w})")
            if not np.all(np.isfinite(a)):
                raise ValueError(f"fit: {name} contains NaN or Inf")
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
        # which then cost time proportional to the *source* size (measured:
        # 1.3 s instead of 0.06 s per step with 2.3 M samples).
        dr.eval(batch.uv, batch.wi, batch.wo, batch.lod, batch.rgb)
        return batch


def fit(model, sampler, steps: int, lr: float = 1e-3, *, opt=None, start: int = 0,
        progress: bool = False, callback=None, log_every: int = 50) -> dict:
    """Run ``steps`` Adam steps; returns ``{"loss": [...], "seconds": float}``.

    ``callback(step, loss_value)`` is called every ``log_every`` steps (the loss
    is read back only then, so steps otherwise stay asynchronous).
    """
    opt = opt or make_optimizer(model, lr)
    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=steps, initial=start, desc="fit", unit="step")
    losses = []
    t0 = time.perf_counter()
    for step in range(start, steps):
        loss = train_step(model, opt, sampler(step))
        if (step + 1) % log_every == 0 or step + 1 == steps:
            value = float(loss[0])
            losses.append((step + 1, value))
            if callback:
                callback(step + 1, value)
            if bar:
                bar.set_postfix(loss=f"{value:.4g}")
        if bar:
            bar.update(1)
    model.set_params(opt)
    if bar:
        bar.close()
    return {"loss": losses, "seconds": time.perf_counter() - t0, "optimizer": opt}
