"""Training the learned importance sampler of a trained, frozen neural BTF.

    from neubtf_mi.model import weights
    from neubtf_mi.train.sampler_fit import fit_sampler
    model = weights.load("bumps.npz")
    result = fit_sampler(model, output="bumps_sampled.npz")   # model.sampler is set

The sampler (:mod:`neubtf_mi.model.lobe_sampler`) should draw the light
direction ``wi`` with a density ``p`` proportional to the BTF ``f(uv, wi, wo)``
at each query ``(uv, wo, lod)``. Minimising the KL divergence from the
normalised ``f`` to ``p`` is minimising ``-E_{wi ~ f}[log p(wi)]``; its Monte
Carlo estimate with directions drawn from a proposal ``q`` is (Müller et al.
2019, "Neural importance sampling"; Zeltner et al. 2024 train their sampler so)::

    loss = -mean( detach(f / q) * log p_theta(wi) ),   wi ~ q

The Pearson chi^2 divergence (the variance of ``f / p`` itself; Müller et al.
2019, Sec. 4: ``loss = -mean(detach(f^2 / (p q)) log p)``) was tried in its place
and gave the same samplers: relative variance of ``f / p`` 2.22x against 2.07x
fewer samples on ``bumps``, 5.56x / 5.47x on ``grooves``, 1.43x / 1.44x on
``bricks`` (1,500 steps each), so KL stays.

``q`` is a defensive mixture ``q = m * p_detached + (1 - m) * cos / pi``
(:attr:`SamplerOptions.proposal_share` = m): directions from the current
sampler refine the lobe where it already is, the cosine share keeps finding
the parts of ``f`` it does not cover yet (a fresh sampler's lobe is nowhere
near the highlight). Zeltner et al.'s warning that a sampler chases the
decoder's spikes outside the data is answered by the sampler's own fixed
cosine share, not here.

No dataset: the BTF is frozen and its value is the target, so ``uv`` is drawn
uniformly on the tile, the view uniformly on the hemisphere (grazing views
included: they are where a sampler's lobe leaves the hemisphere most), the
level of detail uniformly in the material's trained range. Batch ``k`` is a
function of ``(seed, k)`` (:func:`neubtf_mi.train.fit.batch_rng`), and
checkpoints (:mod:`neubtf_mi.train.checkpoint`) store the sampler's weights and
Adam's moments exactly, so an interrupted run resumes to the same result.
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import drjit as dr
import mitsuba as mi

from ..model import gemm_backward, histogram_sampler, lobe_sampler, samplers
from ..model import weights as weights_io
from .checkpoint import resume_state, save_checkpoint
from .batches import batch_rng
from .trainer import _DeferredInterrupt

#: The optimiser's key of the sampler's packed MLP weights.
KEY = "sampler.mlp"


def sampler_checkpoint_path(output) -> Path:
    """``<stem>.sampler.ckpt.npz``: apart from the BTF's ``<stem>.ckpt.npz``, so that
    ``neubtf train --sampler`` interrupted in its second phase resumes that phase."""
    output = Path(output)
    return output.with_name(output.stem + ".sampler.ckpt.npz")


@dataclass(frozen=True)
class SamplerOptions:
    """How the sampler is trained (with the BTF and the seed, these fix the result)."""
    steps: int = 4000               # 2,000 before (bumps f/pdf 5.12x, now 5.39x); 1,500
                                    # before the histogram sampler
    batch_size: int = 1 << 13
    lr: float = 1e-2               # 3e-3 before: f/pdf variance gain 2.07x, now 2.27x (bumps)
    lr_final: float = 0.1          # cosine decay to lr * lr_final
    proposal_share: float = 0.5    # m: share of proposals from the current sampler
    seed: int = 0

    def __post_init__(self):
        def bad(name, why):
            raise ValueError(f"sampler training option {name}={getattr(self, name)!r}: {why}")
        for name in ("steps", "batch_size"):
            v = getattr(self, name)
            if not isinstance(v, int) or isinstance(v, bool) or v < 1:
                bad(name, "must be a positive integer")
        if not (math.isfinite(self.lr) and self.lr > 0):
            bad("lr", "must be a positive number")
        if not 0 < self.lr_final <= 1:
            bad("lr_final", "must be in (0, 1]")
        if not 0 <= self.proposal_share < 1:
            bad("proposal_share", "must be in [0, 1) (the rest is cosine coverage)")

    def learning_rate(self, step: int) -> float:
        t = step / max(1, self.steps - 1)
        return self.lr * (self.lr_final + (1 - self.lr_final) * 0.5 * (1 + math.cos(math.pi * t)))

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


@dataclass
class Queries:
    """A batch of sampler-training queries and proposal directions (all detached)."""
    uv: mi.Point2f
    view: mi.Vector3f
    lod: object
    light: mi.Vector3f
    weight: mi.Float      # f / q: the estimator's detached weight
    features: list        # the decoder's features at the query (the sampler's input)


def random_queries(model, opts: SamplerOptions, step: int, n: int):
    """``(next_float32, uv, view, lod)`` of ``n`` random queries of batch ``step`` (see the
    module doc), and the batch's stream for what else the batch draws."""
    nxt = batch_rng(opts.seed, step, n).next_float32
    uv = mi.Point2f(nxt(), nxt())
    view = mi.warp.square_to_uniform_hemisphere(mi.Point2f(nxt(), nxt()))
    lo, hi = model.lod_range
    lod = lo if hi == lo else dr.fma(hi - lo, nxt(), lo)
    return nxt, uv, view, lod


def draw(model, opts: SamplerOptions, step: int) -> Queries:
    """Batch ``step``: random queries, directions from ``q``, their weights ``f / q``."""
    nxt, uv, view, lod = random_queries(model, opts, step, opts.batch_size)
    pick, s1, s2 = nxt(), nxt(), mi.Point2f(nxt(), nxt())
    m = opts.proposal_share
    with dr.suspend_grad():
        features = model.lookup(uv, view, lod)
        lobes = model.sampler(features, view)
        learned, p_now = lobe_sampler.sample(lobes, view, s1, s2)
        cosine = mi.warp.square_to_cosine_hemisphere(s2)
        use_learned = pick < m
        light = dr.select(use_learned, learned, cosine)
        p_now = dr.select(use_learned, p_now, lobe_sampler.pdf(lobes, view, light))
        q = dr.fma(m, p_now, (1.0 - m) * dr.maximum(light.z, 0.0) / math.pi)
        rho, cos = model.reflectance(uv, light, view, lod, features=features)
        f = (rho.x + rho.y + rho.z) * cos / 3.0
        weight = dr.select((q > 0) & (light.z > 0), f / dr.select(q > 0, q, 1.0), 0.0)
    batch = Queries(uv, view, lod, light, weight, features)
    # Materialise the batch in its own kernels: it is the backward's input.
    dr.eval(batch.uv, batch.view, batch.lod, batch.light, batch.weight, *features)
    return batch


@dataclass
class BinQueries:
    """A histogram sampler's batch: queries and the BTF at one jittered direction per bin."""
    view: mi.Vector3f
    features: list        # the decoder's features at the query (the sampler's input)
    targets: list         # per bin b: rho (mean of RGB) at bin b's direction, per query
    norm: mi.Float        # the sum of every target of the batch (the loss's scale)


def draw_bins(model, opts: SamplerOptions, step: int) -> BinQueries:
    """Batch ``step`` of a histogram sampler: ``batch_size // N^2`` queries (at least one),
    each with one direction per bin, jittered uniformly inside it.

    On the cosine-warped square the BTF's share of bin ``b`` is the integral of
    ``pi rho`` over the bin (equal areas are equal cosine measure), so one
    uniform point per bin is an unbiased, stratified estimate of every bin's
    mass at once: no proposal from the current sampler is needed, and no bin
    goes unseen.
    """
    n = model.sampler.cfg.bins
    bins = n * n
    queries = max(1, opts.batch_size // bins)
    _, uv, view, lod = random_queries(model, opts, step, queries)
    with dr.suspend_grad():
        features = model.lookup(uv, view, lod)
        lane = dr.arange(mi.UInt32, queries * bins)
        q, b = lane // bins, lane % bins
        jitter = batch_rng(opts.seed + 1, step, queries * bins)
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


def histogram_loss(model, batch: BinQueries):
    """``-sum_q sum_b T_qb log P_qb / sum T``: the forward KL of the bin masses.

    Per query it is the cross-entropy of the softmax ``P`` against the
    estimated masses ``T_q`` (minimised by ``P_b = T_qb / sum_b T_qb``), weighted
    by the query's total ``sum_b T_qb`` (the Monte Carlo KL estimator's weight,
    as :func:`kl_loss`'s ``f / q``): bright queries, whose noise dominates an
    image's error, count more. The GEMM backward as in :func:`kl_loss`.
    """
    with gemm_backward.enabled():
        log_p = model.sampler.log_probs(batch.features, batch.view)
    cross = dr.sum([t * x for t, x in zip(batch.targets, log_p)])
    return -dr.sum(cross) / batch.norm


def kl_loss(model, batch: Queries):
    """``-mean(weight * log p_theta(light))``; differentiable in the sampler's weights.

    The weight gradient is one GEMM per layer (:mod:`neubtf_mi.model.gemm_backward`,
    as the BTF's training step): faster than Dr.Jit's per-query atomics, and
    deterministic, which exact resumption needs (with atomics the float sums'
    order, hence the last bits of every step, depend on thread timing).
    """
    with gemm_backward.enabled():
        lobes = model.sampler(batch.features, batch.view)
    p = lobe_sampler.pdf(lobes, batch.view, batch.light)
    # p >= c cos / pi > 0 wherever weight > 0; the select keeps log(0) out of the graph.
    logp = dr.log(dr.select(batch.weight > 0, p, 1.0))
    return -dr.mean(batch.weight * logp)


def _bins_step(model, opts, step):
    return histogram_loss(model, draw_bins(model, opts, step))


#: Per sampler kind, the loss of training batch ``step``: ``loss(model, opts, step)``.
STEP_LOSSES = {
    histogram_sampler.KIND: _bins_step,
    histogram_sampler.SEPARABLE_KIND: _bins_step,        # the same bins, two marginals
    lobe_sampler.KIND: lambda model, opts, step: kl_loss(model, draw(model, opts, step)),
}


def relative_variance(model, queries: int = 256, directions: int = 256, seed: int = 7) -> dict:
    """Relative variance of the one-sample estimate ``f / p`` of ``∫ f dwi``, cosine vs learned.

    ``queries`` random ``(uv, view, lod)`` (views uniform on the hemisphere),
    ``directions`` samples each; returns ``mean_q Var[f/p] / mean_q E[f/p]^2``
    per strategy (lower is better; the ratio is the sampler's gain in samples
    at equal error for a light-independent integrand).
    """
    import numpy as np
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


def fit_sampler(model, options: SamplerOptions | None = None, config=None,
                *, output=None, resume="auto", checkpoint_every: int = 100,
                progress: bool = False, callback=None, log_every: int = 50,
                info: dict | None = None):
    """Train a new sampler for ``model`` (a :class:`NeuralBTF`; left frozen) and set it.

    output
        weights file to write at the end (the BTF unchanged, plus the sampler;
        ``info["sampler"]`` records how it was trained). Its checkpoint
        (:func:`sampler_checkpoint_path`) is written every ``checkpoint_every`` steps and on
        Ctrl-C, and removed when the run completes.
    resume
        ``"auto"``: continue from the output's checkpoint if there is one;
        ``True``: require one; ``False``: start over.
    callback
        ``callback(step, loss)`` every ``log_every`` steps (after that step's
        checkpoint; the loss is read back only then).
    info
        the ``info`` the output gets besides ``info["sampler"]`` (default: the
        model's own, e.g. what it was trained on).

    Returns ``{"model", "info", "history"}``.
    """
    opts = options or SamplerOptions()
    cfg = config or samplers.KINDS[samplers.DEFAULT_KIND][0](seed=opts.seed)
    if not isinstance(checkpoint_every, int) or checkpoint_every < 1:
        raise ValueError(f"checkpoint_every={checkpoint_every!r}: must be a positive integer")
    model.sampler = samplers.create(cfg, model.cfg.features)
    step_loss = STEP_LOSSES[cfg.kind]
    opt = dr.opt.Adam(lr=opts.lr)
    opt[KEY] = model.sampler.net["weights"]
    run = {"options": opts.to_dict(), "material": material_digest(model)}
    ckpt = sampler_checkpoint_path(output) if output is not None else None

    def mismatch(header):
        if header.get("kind") != "sampler" or header.get("config") != cfg.to_dict() \
                or header.get("run") != run:
            return ("another material, sampler configuration or options, or a BTF "
                    "training checkpoint")
        return None
    start, elapsed, history = resume_state(ckpt, resume, opt, {"loss": []}, mismatch)

    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=opts.steps, initial=start, unit="it", dynamic_ncols=True,
                   desc="train sampler")
    t0 = time.perf_counter()
    try:
        with _DeferredInterrupt() as interrupt:
            for step in range(start, opts.steps):
                opt.set_learning_rate(opts.learning_rate(step))
                model.sampler.net["weights"] = opt[KEY]      # in place: the packed views follow
                loss = step_loss(model, opts, step)
                dr.backward(loss)
                opt.step()
                done = step + 1
                logged = done % log_every == 0 or done == opts.steps
                if logged:
                    history["loss"].append([done, float(loss[0])])
                    if bar is not None:
                        bar.set_postfix(loss=f"{history['loss'][-1][1]:.4g}", refresh=False)
                if bar is not None:
                    bar.update(1)
                if ckpt is not None and (done % checkpoint_every == 0 or interrupt.hit):
                    elapsed += time.perf_counter() - t0
                    t0 = time.perf_counter()
                    save_checkpoint(ckpt, opt, done, {"kind": "sampler", "config": cfg.to_dict(),
                                                      "run": run, "history": history,
                                                      "elapsed": elapsed})
                if interrupt.hit:
                    where = (f"checkpoint {ckpt} written; run the same command again to resume"
                             if ckpt is not None else "no output path, so no checkpoint")
                    print(f"\ninterrupted after step {done}: {where}", file=sys.stderr)
                    raise KeyboardInterrupt(f"interrupted after step {done}")
                if logged and callback is not None:
                    callback(done, history["loss"][-1][1])
    finally:
        if bar is not None:
            bar.close()
    model.sampler.net["weights"] = opt[KEY]
    dr.sync_thread()
    elapsed += time.perf_counter() - t0
    record = {"trained_by": "neubtf train-sampler", "options": opts.to_dict(),
              "relative_variance": relative_variance(model),
              "seconds": round(elapsed, 3), "steps_per_s": round(opts.steps / max(elapsed, 1e-9), 3),
              "final_loss": history["loss"][-1][1] if history["loss"] else None,
              "resumed_from": start or None}
    out_info = {**(info if info is not None else getattr(model, "info", {}) or {}),
                "sampler": record}
    model.info = out_info
    if output is not None:
        weights_io.save(model, output, info=out_info)
        if ckpt.exists():
            ckpt.unlink()
    return {"model": model, "info": record, "history": history,
            "output": Path(output) if output is not None else None}
