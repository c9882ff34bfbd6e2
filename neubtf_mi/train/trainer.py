"""The trainer: a neural BTF fitted to a dataset, with checkpoints and exact resumption.

    from neubtf_mi.data import load_dataset
    from neubtf_mi.train.trainer import train, dataset_config
    ds = load_dataset("data/bricks")
    result = train(ds, 4, steps=5000, output="bricks.npz")   # config 1-4, a name, or a ModelConfig
    result.model, result.info["psnr_linear"]

:func:`run_steps` is the one training loop: each step is
:func:`neubtf_mi.train.fit.train_step` (Dr.Jit autodiff + Adam over both
pyramids and both MLPs, loss ``MAE + 10 MSE``) at the learning rate of the
options' schedule, on a batch from a sampler (for :func:`train`, a
:class:`~neubtf_mi.train.batches.DatasetSampler`; any ``sampler(step) -> Batch``
serves, e.g. :class:`~neubtf_mi.train.batches.ArraySampler` on plain arrays). Batch ``k`` and the learning
rate at step ``k`` are functions of ``(seed, k)`` and the options only, and a
checkpoint stores the parameters and Adam's moments bit for bit, so a run that
is interrupted (Ctrl-C, a kill, a crash) and resumed ends with the same weights
as one that was not.
"""

from __future__ import annotations

import dataclasses
import math
import signal
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import drjit as dr

from ..model import ModelConfig, NeuralBTF, config_name, poster_config
from ..model import weights as weights_io
from .checkpoint import checkpoint_path, resume_state, save_checkpoint
from .heldout import evaluate, predict
from ..metrics import psnr_pair
from . import anneal
from .fit import make_optimizer, train_step
from .loss import LOSSES
from .batches import DatasetSampler, heldout_subset, single_lod

SCHEDULES = ("constant", "cosine", "step")

#: Peak learning rate when ``TrainOptions.lr`` is None, by the configuration's
#: activation. Sine networks fall behind at 3e-3 with a longer budget: at 1e-3
#: configs 2 and 4 gain +1.95 and +0.96 dB (mean over the 5-preset suite,
#: 2,000 steps), the ReLU ones lose 0.64 and 0.07 dB (docs/ablation.md, "The
#: Sin question").
DEFAULT_LR = {"relu": 3e-3, "sine": 1e-3}


@dataclass(frozen=True)
class TrainOptions:
    """How to train (everything that, with the dataset and config, fixes the result).

    Defaults are the *quick* budget for a 2-core CPU (docs/training.md, "Budgets");
    :meth:`full` is the poster's schedule.
    """
    steps: int = 5000
    batch_size: int = 1 << 14
    lr: float | None = None       # None: DEFAULT_LR of the configuration's activation
    schedule: str = "cosine"
    lr_final: float = 0.05        # cosine/step: final lr as a fraction of lr
    seed: int = 0
    uv_mode: str = "centre"
    blur_anneal: bool = False     # NeuMIP's texture blur annealing (train/anneal.py)
    loss: str = "poster"          # a name in train/loss.LOSSES

    def __post_init__(self):
        def bad(name, why):
            raise ValueError(f"training option {name}={getattr(self, name)!r}: {why}")
        if not isinstance(self.steps, int) or self.steps < 1:
            bad("steps", "must be a positive integer")
        if not isinstance(self.batch_size, int) or self.batch_size < 1:
            bad("batch_size", "must be a positive integer")
        if self.lr is not None and not (math.isfinite(self.lr) and self.lr > 0):
            bad("lr", "must be a positive number (or None: the configuration's default)")
        if self.schedule not in SCHEDULES:
            bad("schedule", f"must be one of {SCHEDULES}")
        if not 0 < self.lr_final <= 1:
            bad("lr_final", "must be in (0, 1]")
        if self.loss not in LOSSES:
            bad("loss", f"must be one of {tuple(LOSSES)}")

    @classmethod
    def full(cls, **changes) -> "TrainOptions":
        """The poster's budget: 15,000 steps of 4 x 512^2 queries."""
        return cls(**{"steps": 15000, "batch_size": 4 * 512 * 512, "lr": 1e-3, **changes})

    def for_config(self, cfg) -> "TrainOptions":
        """These options with ``lr`` set: :data:`DEFAULT_LR` of ``cfg`` when it is None."""
        return self if self.lr is not None else dataclasses.replace(
            self, lr=DEFAULT_LR[cfg.activation])

    def learning_rate(self, step: int) -> float:
        """Learning rate of step ``step`` (0-based)."""
        if self.lr is None:
            raise ValueError("TrainOptions.lr is None: resolve it with for_config(cfg) first")
        if self.schedule == "constant" or self.steps <= 1:
            return self.lr
        t = step / (self.steps - 1)
        if self.schedule == "cosine":
            f = self.lr_final + (1 - self.lr_final) * 0.5 * (1 + math.cos(math.pi * t))
        else:   # step decay: full lr, then /sqrt(1/lr_final) at 50 %, lr_final at 75 %
            f = 1.0 if t < 0.5 else math.sqrt(self.lr_final) if t < 0.75 else self.lr_final
        return self.lr * f

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


@dataclass
class TrainResult:
    model: NeuralBTF
    info: dict
    history: dict = field(default_factory=dict)
    output: Path | None = None


def dataset_config(dataset, which=4, **overrides) -> ModelConfig:
    """A poster configuration (1-4 or name) sized for ``dataset``.

    The neural texture resolution defaults to the dataset's texel resolution,
    and the offset (parallax) module is dropped when the data has no parallax.
    """
    h, w = dataset.resolution
    base = {"resolution": max(h, w), "parallax": bool(dataset.effects.get("parallax", True))}
    if isinstance(which, ModelConfig):
        return which.replace(**overrides) if overrides else which
    return poster_config(which, **{**base, **overrides})


def trained_lod_range(dataset, cfg: ModelConfig) -> tuple[float, float]:
    """Levels of detail the data covers (clamped to the pyramid): the render range."""
    lods = [float(l) for l in dataset.lods]
    top = float(cfg.levels - 1)
    return min(min(lods), top), min(max(lods), top)


def _describe_dataset(dataset) -> dict:
    # Provenance that travels with the file: the dataset's name and meta.json,
    # not an absolute path of this machine (weights.dataset_record).
    return weights_io.dataset_record(Path(dataset.path).resolve().name, dataset.meta)


class _DeferredInterrupt:
    """Turns Ctrl-C into a flag checked between steps (so a checkpoint is consistent)."""

    def __init__(self):
        self.hit = False
        self.previous = None

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            self.previous = signal.signal(signal.SIGINT, self._handler)
        return self

    def _handler(self, signum, frame):
        if self.hit:          # second Ctrl-C: give up at once
            raise KeyboardInterrupt
        self.hit = True

    def __exit__(self, *exc):
        if self.previous is not None:
            signal.signal(signal.SIGINT, self.previous)


def run_steps(model, opt, sampler, opts: TrainOptions, *, start: int = 0,
              history: dict | None = None, eval_every: int = 0, heldout_psnr=None,
              after_step=None, progress: bool = False, desc: str = "train"):
    """The training loop: steps ``start`` .. ``opts.steps - 1`` on ``sampler``'s batches.

    Step ``k`` sets the learning rate ``opts.learning_rate(k)`` (``opts.lr``
    resolved, see :meth:`TrainOptions.for_config`), runs
    :func:`~neubtf_mi.train.fit.train_step` with ``opts.loss`` on
    ``sampler(k)``, and applies NeuMIP's blur annealing when ``opts.blur_anneal``.
    The loss is read back every ``min(10, eval_every)`` steps (reading it waits
    for the step) and appended to ``history["loss"]`` as ``[step, loss]``;
    ``heldout_psnr()`` every ``eval_every`` steps to ``history["psnr"]`` (0: never).
    ``after_step(done, record)`` runs after every step (``done`` 1-based;
    ``record`` holds its lr, and loss/psnr when measured): checkpoints,
    interruption, callbacks. On return the model holds the optimiser's values.

    Returns the ``time.perf_counter()`` at which the first step of this call
    ended (kernels compiled: the start of the warm steps), or None if none ran.
    """
    history = {"loss": [], "psnr": []} if history is None else history
    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=opts.steps, initial=start, unit="it", dynamic_ncols=True, desc=desc)
    log_every = max(1, min(10, eval_every)) if eval_every else 10
    blur_steps = anneal.schedule(opts.steps) if opts.blur_anneal else {}
    loss_fn = LOSSES[opts.loss]
    t_warm = None
    try:
        for step in range(start, opts.steps):
            lr = opts.learning_rate(step)
            opt.set_learning_rate(lr)
            loss = train_step(model, opt, sampler(step), loss_fn)
            done = step + 1
            if done in blur_steps:
                anneal.apply(model, opt, blur_steps[done])
            record = {"lr": lr}
            if done % log_every == 0 or done == opts.steps:
                record["loss"] = float(loss[0])
                history["loss"].append([done, record["loss"]])
            if eval_every and (done % eval_every == 0 or done == opts.steps):
                record["psnr"] = heldout_psnr()
                history["psnr"].append([done, record["psnr"]])
            if bar is not None:
                post = {"loss": f"{history['loss'][-1][1]:.4g}" if history["loss"] else "-",
                        "psnr": f"{history['psnr'][-1][1]:.2f}" if history["psnr"] else "-"}
                bar.set_postfix(post, refresh=False)
                bar.update(1)
            if after_step is not None:
                after_step(done, record)
            if t_warm is None:
                t_warm = time.perf_counter()
    finally:
        if bar is not None:
            bar.close()
    dr.sync_thread()
    model.set_params(opt)
    return t_warm


def train(dataset, config=4, steps: int | None = None, *, options: TrainOptions | None = None,
          output=None, resume="auto", eval_every: int = 100, checkpoint_every: int = 100,
          eval_samples: int = 32768, progress: bool = False, callback=None,
          **option_changes) -> TrainResult:
    """Train a neural BTF on ``dataset`` (a :class:`BTFDataset` or a path).

    config
        1-4, a poster name (``neumip``, ``sin``, ``cat``, ``sincat``) or a
        :class:`ModelConfig`; see :func:`dataset_config`.
    steps, option_changes
        override fields of ``options`` (:class:`TrainOptions`), e.g. ``lr=1e-3``.
    output
        weights file to write at the end; its checkpoint ``<stem>.ckpt.npz`` is
        written every ``checkpoint_every`` steps (and on Ctrl-C) and removed when
        the run completes.
    resume
        ``"auto"``: continue from the output's checkpoint if there is one;
        ``True``: require one; ``False``: start over (discarding it).
    callback
        ``callback(step, record)`` after every completed step ``step`` (1-based);
        ``record`` is a dict with the step's lr (and loss/psnr when measured).
    """
    if not hasattr(dataset, "rgb"):
        from ..data import load_dataset
        dataset = load_dataset(dataset)
    opts = options or TrainOptions()
    if steps is not None:
        option_changes["steps"] = int(steps)
    if option_changes:
        opts = dataclasses.replace(opts, **option_changes)
    cfg = dataset_config(dataset, config)
    opts = opts.for_config(cfg)
    for name, k in (("eval_every", eval_every), ("checkpoint_every", checkpoint_every)):
        if not isinstance(k, int) or k < 1:
            raise ValueError(f"training option {name}={k!r}: must be a positive integer")

    model = NeuralBTF.create(cfg)
    model.lod_range = trained_lod_range(dataset, cfg)
    opt = make_optimizer(model, opts.lr)
    sampler = DatasetSampler(dataset, opts.batch_size, opts.seed, opts.uv_mode)
    held = heldout_subset(dataset, eval_samples)
    fixed_lod = single_lod(dataset)
    run = {"options": opts.to_dict(), "dataset": str(Path(dataset.path).resolve())}
    ckpt = checkpoint_path(output) if output is not None else None
    mine = {"config": cfg.to_dict(), "run": run}

    def mismatch(header):
        diff = [k for k in ("config", "run") if mine[k] != header.get(k)]
        return f"its {' and '.join(diff)} differ from this one's" if diff else None
    start, elapsed, history = resume_state(ckpt, resume, opt, {"loss": [], "psnr": []},
                                           mismatch)

    def checkpoint(step):
        save_checkpoint(ckpt, opt, step, {"config": cfg.to_dict(), "run": run,
                                          "history": history, "elapsed": elapsed})

    def heldout_psnr():
        model.set_params(opt)
        return psnr_pair(predict(model, *held[:4], fixed_lod), held[4])["psnr_linear"]

    def after_step(done, record):
        nonlocal elapsed, t0
        if ckpt is not None and (done % checkpoint_every == 0 or interrupt.hit):
            elapsed += time.perf_counter() - t0
            t0 = time.perf_counter()
            checkpoint(done)
        if interrupt.hit:
            where = (f"checkpoint {ckpt} written; run the same command again to resume"
                     if ckpt is not None else "no output path, so no checkpoint")
            print(f"\ninterrupted after step {done}: {where}", file=sys.stderr)
            raise KeyboardInterrupt(f"interrupted after step {done}")
        if callback is not None:
            callback(done, record)

    t0 = time.perf_counter()
    with _DeferredInterrupt() as interrupt:
        t_warm = run_steps(model, opt, sampler, opts, start=start, history=history,
                           eval_every=eval_every, heldout_psnr=heldout_psnr,
                           after_step=after_step, progress=progress,
                           desc=f"train {config_name(cfg)}")
    t_end = time.perf_counter()
    elapsed += t_end - t0
    warm = opts.steps - start - 1

    final = evaluate(model, dataset, "test" if len(dataset.test_indices) else "train")
    info = {"trained_by": "neubtf train", "config_name": config_name(cfg),
            "dataset": _describe_dataset(dataset), "training": opts.to_dict(),
            "seconds": round(elapsed, 3),
            "steps_per_s": round(opts.steps / max(elapsed, 1e-9), 3),
            "steps_per_s_warm": round(warm / (t_end - t_warm), 3) if warm > 0 else None,
            "psnr_linear": final["psnr_linear"], "psnr_srgb": final["psnr_srgb"],
            "eval_split": final["split"], "per_lod": final["per_lod"],
            "resumed_from": start or None}
    if output is not None:
        weights_io.save(model, output, info=info)
        if ckpt.exists():
            ckpt.unlink()
    return TrainResult(model=model, info=info, history=history,
                       output=Path(output) if output is not None else None)
