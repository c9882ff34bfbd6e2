"""Training the importance sampler of a trained, frozen neural BTF.

    from neubtf_mi.model import weights
    from neubtf_mi.train.sampler_fit import fit_sampler
    model = weights.load("bumps.npz")
    result = fit_sampler(model, output="bumps_sampled.npz")   # model.sampler is set

The sampler (:mod:`neubtf_mi.model.importance_sampler`) should draw the light
direction ``wi`` with a density ``p`` proportional to the BTF ``f(uv, wi, wo)``
at each query ``(uv, wo, lod)``. Minimising the KL divergence from the
normalised ``f`` to ``p`` is minimising ``-E_{wi ~ f}[log p(wi)]``; over the
bins of the cosine-warped square it is the cross-entropy of the bin
probabilities ``P_b`` against the BTF's own bin masses (:func:`kl_loss`).

On the square the BTF's share of bin ``b`` is the integral of ``pi rho`` over the
bin (equal areas are equal cosine measure), so one uniform point per bin is an
unbiased, stratified estimate of every bin's mass at once (:func:`draw_bins`):
no proposal from the current sampler is needed, and no bin goes unseen.

No dataset: the BTF is frozen and its value is the target, so ``uv`` is drawn
uniformly on the tile, the view uniformly on the hemisphere (grazing views
included), the level of detail uniformly in the material's trained range.
Batch ``k`` is a function of ``(seed, k)``
(:func:`neubtf_mi.train.batches.batch_rng`). :class:`SamplerFit` is the
objective that the one training loop (:func:`neubtf_mi.train.trainer.optimise`)
runs, with its checkpoints and exact resumption. Its evaluation is the
variance gain of ``f / pdf`` against the cosine on a fixed set of queries
(:meth:`SamplerFit.evaluate`): what the training improves, where the loss,
a cross-entropy bounded below by the BTF's own entropy, barely moves.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path

import drjit as dr
import mitsuba as mi
import numpy as np

from ..model import gemm_backward
from ..model import weights as weights_io
from ..model.importance_sampler import ImportanceSampler, SamplerConfig
from .batches import batch_rng
from .checkpoint import checkpoint_path
from .options import SamplerOptions
from .trainer import Objective, Run, TrainResult, optimise

#: The optimiser's key of the sampler's packed MLP weights.
KEY = "sampler.mlp"
#: The seed and the number of the evaluation's queries (fixed: the same set at every
#: evaluation and for every training seed).
EVAL_SEED = 1009
EVAL_QUERIES = 256


@dataclass
class BinQueries:
    """A batch of queries and the BTF at one jittered direction per bin (all detached)."""
    view: mi.Vector3f
    features: list        # the decoder's features at the query (the sampler's input)
    targets: list         # per bin b: rho (mean of RGB) at bin b's direction, per query
    norm: mi.Float        # the sum of every target of the batch (the loss's scale)


def sampler_queries(model, seed: int, step: int, n: int):
    """``(uv, view, lod)`` of ``n`` random queries of batch ``step`` (module doc)."""
    nxt = batch_rng(seed, step, n).next_float32
    uv = mi.Point2f(nxt(), nxt())
    view = mi.warp.square_to_uniform_hemisphere(mi.Point2f(nxt(), nxt()))
    lo, hi = model.lod_range
    lod = lo if hi == lo else dr.fma(hi - lo, nxt(), lo)
    return uv, view, lod


def draw_bins(model, seed: int, step: int, queries: int) -> BinQueries:
    """Batch ``step``: ``queries`` random queries, each with one direction per bin of
    ``model.sampler``, jittered uniformly inside it (module doc)."""
    n = model.sampler.cfg.bins
    bins = n * n
    uv, view, lod = sampler_queries(model, seed, step, queries)
    with dr.suspend_grad():
        features = model.lookup(uv, view, lod)
        lane = dr.arange(mi.UInt32, queries * bins)
        q, b = lane // bins, lane % bins
        jitter = batch_rng(seed + 1, step, queries * bins)
        point = mi.Point2f((mi.Float(b % n) + jitter.next_float32()) / n,
                           (mi.Float(b // n) + jitter.next_float32()) / n)
        light = mi.warp.square_to_cosine_hemisphere(point)
        per_lane = lambda x: x if isinstance(x, float) else dr.gather(type(x), x, q)
        rho, _ = model.reflectance(per_lane(uv), light, per_lane(view), per_lane(lod),
                                   features=[per_lane(x) for x in features])
        rho = (rho.x + rho.y + rho.z) / 3.0
        first = dr.arange(mi.UInt32, queries) * bins
        targets = [dr.gather(mi.Float, rho, first + k) for k in range(bins)]
        norm = dr.maximum(dr.sum(dr.sum(targets)), 1e-30)
    batch = BinQueries(view, features, targets, norm)
    dr.eval(batch.view, *batch.features, *batch.targets, batch.norm)
    return batch


def kl_loss(model, batch: BinQueries):
    """``-sum_q sum_b T_qb log P_qb / sum T``: the forward KL of the bin masses.

    Per query it is the cross-entropy of the sampler's ``P`` against the
    estimated masses ``T_q`` (minimised by ``P_b = T_qb / sum_b T_qb``), weighted
    by the query's total ``sum_b T_qb``: bright queries, whose noise dominates an
    image's error, count more. The weight gradient is one GEMM per layer
    (:mod:`neubtf_mi.model.gemm_backward`, as the BTF's training step): faster
    than Dr.Jit's per-query atomics, and deterministic, which exact resumption needs.
    """
    with gemm_backward.enabled():
        log_p = model.sampler.log_probs(batch.features, batch.view)
    cross = dr.sum([t * x for t, x in zip(batch.targets, log_p)])
    return -dr.sum(cross) / batch.norm


def variance_gain(sampler, batch: BinQueries) -> float:
    """The cosine's variance of ``f / p`` over the sampler's, estimated on ``batch``.

    With one uniform point per bin, ``mean_b T_b^2`` estimates the cosine's second
    moment ``E[(f/p)^2]`` and ``mean_b T_b^2 / r_b`` the sampler's (its density
    relative to the cosine's, ``r_b = c + (1 - c) N^2 P_b``, is constant in a bin),
    both without bias; ``mean_b T_b`` the mean, the same for both. Returns
    ``sum_q Var_cos / sum_q Var_learned``: the samples the sampler saves at equal
    error, the quantity :func:`relative_variance` measures by sampling.
    """
    with dr.suspend_grad():
        log_p = sampler.log_probs(batch.features, batch.view)
    t = np.stack([np.asarray(x.numpy(), np.float64) for x in batch.targets])
    p = np.exp(np.stack([np.asarray(x.numpy(), np.float64) for x in log_p]))
    c, bins = sampler.cfg.cosine_share, len(batch.targets)
    r = c + (1 - c) * bins * p
    mean_sq = t.mean(0) ** 2
    cosine = np.sum((t * t).mean(0) - mean_sq)
    learned = np.sum((t * t / r).mean(0) - mean_sq)
    return float(cosine / max(learned, 1e-30))


def relative_variance(model, queries: int = 256, directions: int = 256, seed: int = 7) -> dict:
    """Relative variance of the one-sample estimate ``f / p`` of ``∫ f dwi``, cosine vs learned.

    ``queries`` random ``(uv, view, lod)`` (views uniform on the hemisphere),
    ``directions`` samples each; returns ``mean_q Var[f/p] / mean_q E[f/p]^2``
    per strategy (lower is better; the ratio is the sampler's gain in samples
    at equal error for a light-independent integrand).
    """
    n = queries * directions
    rng = batch_rng(seed, 0, n)
    idx = dr.arange(mi.UInt32, n) // directions      # the same query for a block of lanes
    q = batch_rng(seed, 1, queries)
    pick = lambda a: dr.gather(type(a), a, idx)
    uv = mi.Point2f(pick(q.next_float32()), pick(q.next_float32()))
    view = mi.warp.square_to_uniform_hemisphere(mi.Point2f(pick(q.next_float32()),
                                                           pick(q.next_float32())))
    lo, hi = model.lod_range
    lod = lo if hi == lo else dr.fma(hi - lo, pick(q.next_float32()), lo)
    s1, s2 = rng.next_float32(), mi.Point2f(rng.next_float32(), rng.next_float32())
    out = {}
    with dr.suspend_grad():
        cos = mi.warp.square_to_cosine_hemisphere(s2)
        strategies = {"cosine": (cos, mi.warp.square_to_cosine_hemisphere_pdf(cos))}
        if model.sampler is not None:
            sampler = model.sampler
            strategies["learned"] = sampler.sample(sampler(model.lookup(uv, view, lod), view),
                                                   view, s1, s2)
        for name, (light, p) in strategies.items():
            f = model.eval(uv, light, view, lod)
            f = (f.x + f.y + f.z) / 3.0
            w = np.asarray(dr.select(p > 0, f / dr.select(p > 0, p, 1.0), 0.0).numpy())
            w = w.reshape(queries, directions)
            out[name] = float(np.mean(w.var(1)) / max(np.mean(w.mean(1) ** 2), 1e-30))
    return out


def material_digest(model) -> str:
    """SHA-256 of the BTF's arrays (sampler excluded): what a checkpoint was trained for."""
    h = hashlib.sha256()
    for key, a in sorted(weights_io.to_arrays(model).items()):
        if not key.startswith("sampler."):
            h.update(key.encode())
            h.update(a.tobytes())
    return h.hexdigest()


class SamplerFit(Objective):
    """The objective of a new importance sampler of ``config`` for ``model`` (a
    :class:`NeuralBTF`, left frozen): only the sampler's MLP is optimised, on
    :func:`draw_bins` batches with :func:`kl_loss`; its evaluation
    ``variance_gain`` is :func:`variance_gain` on a fixed set of
    :data:`EVAL_QUERIES` queries. ``info``: the output's ``info`` besides
    ``info["sampler"]`` (default: the model's own). ``gate``: see :func:`fit_sampler`."""

    name = "train sampler"
    checkpoint_tag = "sampler"
    metrics = ("variance_gain",)

    def __init__(self, model, options: SamplerOptions, config: SamplerConfig,
                 info: dict | None = None, gate=None):
        self.model, self.options, self.cfg, self.gate = model, options, config, gate
        self.base_info = info if info is not None else getattr(model, "info", {}) or {}
        self.steps = options.steps
        model.sampler = ImportanceSampler.create(config, model.cfg.lookup_features)
        self.queries = max(1, options.batch_size // (config.bins * config.bins))
        self.opt = dr.opt.Adam(lr=options.lr)
        self.opt[KEY] = model.sampler.net["weights"]
        self.identity = {"objective": "sampler", "config": config.to_dict(),
                         "run": {"options": options.to_dict(),
                                 "material": material_digest(model)}}
        self.held = None

    def learning_rate(self, step: int) -> float:
        return self.options.learning_rate(step)

    def step(self, step: int):
        self.sync()
        loss = kl_loss(self.model, draw_bins(self.model, self.options.seed, step, self.queries))
        dr.backward(loss)
        self.opt.step()
        return loss

    def evaluate(self) -> dict:
        if self.held is None:
            self.held = draw_bins(self.model, EVAL_SEED, 0, EVAL_QUERIES)
        self.sync()
        return {"variance_gain": variance_gain(self.model.sampler, self.held)}

    def sync(self) -> None:
        self.model.sampler.net["weights"] = self.opt[KEY]    # in place: the packed views follow

    def postfix(self, history: dict) -> dict:
        gain = history.get("variance_gain")
        return {"f/pdf variance gain": f"{gain[-1][1]:.2f}x" if gain else "-"}

    def finish(self, run: Run) -> dict:
        loss, gain = run.history["loss"], run.history.get("variance_gain")
        record = {"trained_by": "neubtf train-sampler", "options": self.options.to_dict(),
                  "relative_variance": relative_variance(self.model),
                  "variance_gain": gain[-1][1] if gain else None,
                  "seconds": round(run.elapsed, 3),
                  "steps_per_s": round(self.steps / max(run.elapsed, 1e-9), 3),
                  "final_loss": loss[-1][1] if loss else None,
                  "resumed_from": run.start or None}
        keep = True
        if self.gate is not None:
            keep, record["image_gain"] = self.gate(self.model)
            if not keep:
                self.model.sampler = None
        self.model.info = sampler_info(self.base_info, record, keep)
        return self.model.info


def sampler_info(info: dict, record: dict, kept: bool) -> dict:
    """``info`` with a sampler's ``record`` as ``"sampler"`` (``kept``: the file carries
    the sampler) or as ``"sampler_refused"`` (it was trained and left out); any earlier
    record of either kind is dropped."""
    rest = {k: v for k, v in info.items() if k not in ("sampler", "sampler_refused")}
    return {**rest, "sampler" if kept else "sampler_refused": record}


def sampler_checkpoint_path(output) -> Path:
    """``<stem>.sampler.ckpt.npz``: apart from the BTF's ``<stem>.ckpt.npz``, so that
    ``neubtf train --sampler`` interrupted in its second phase resumes that phase."""
    return checkpoint_path(output, SamplerFit.checkpoint_tag)


def fit_sampler(model, options: SamplerOptions | None = None,
                config: SamplerConfig | None = None, *, output=None, resume="auto",
                eval_every: int = 100, checkpoint_every: int = 100, progress: bool = False,
                callback=None, info: dict | None = None, gate=None) -> TrainResult:
    """Train a new sampler for ``model`` (a :class:`NeuralBTF`; left frozen) and set it:
    :class:`SamplerFit` run by :func:`~neubtf_mi.train.trainer.optimise`.

    output
        weights file to write at the end (the BTF unchanged, plus the sampler;
        ``info["sampler"]`` records how it was trained); its checkpoint is
        :func:`sampler_checkpoint_path`.
    config
        the sampler's (default: :class:`SamplerConfig` seeded by the options' seed).
    resume, eval_every, checkpoint_every, progress, callback
        as for :func:`~neubtf_mi.train.trainer.optimise`.
    info
        the ``info`` the output gets besides ``info["sampler"]`` (default: the
        model's own, e.g. what it was trained on).
    gate
        ``gate(model) -> (keep, record)``, called once the sampler is trained and
        before the output is written (``neubtf train-sampler`` measures the gain in
        image space, :mod:`neubtf_mi.evaluate.sampler_gain`). ``record`` goes into
        the sampler's record as ``"image_gain"``. ``keep`` False detaches the
        sampler: ``model.sampler`` is None, the output has no sampler (renders
        sample the cosine) and the record is ``info["sampler_refused"]`` instead.

    Returns the :class:`~neubtf_mi.train.trainer.TrainResult`; its ``info`` is the
    output's, ``info["sampler"]`` the sampler's record (``info["sampler_refused"]``
    when the gate refused it). Any earlier ``"sampler"`` or ``"sampler_refused"``
    record of ``info`` is replaced.
    """
    opts = options or SamplerOptions()
    cfg = config or SamplerConfig(seed=opts.seed)
    return optimise(SamplerFit(model, opts, cfg, info, gate), output=output, resume=resume,
                    eval_every=eval_every, checkpoint_every=checkpoint_every,
                    progress=progress, callback=callback)
