"""The training loop: everything that optimises, with checkpoints, Ctrl-C and exact resumption.

    from neubtf_mi.data import load_dataset
    from neubtf_mi.train.trainer import train
    ds = load_dataset("data/bricks")
    result = train(ds, steps=5000, output="bricks.npz")      # the default recipe (configuration 5)
    result = train(ds, 4, output="bricks4.npz")              # the default recipe, configuration 4
    result = train(ds, "poster", output="poster.npz")          # a recipe (neubtf_mi.train.recipe)
    result.model, result.info["psnr_linear"]

What is optimised is an :class:`Objective`. :func:`optimise` runs one to the
end: it resumes from the output's checkpoint, runs :func:`run_steps` (the loop:
the learning rate, the step, the loss read back, the evaluation, the progress
bar), checkpoints every ``checkpoint_every`` steps and on Ctrl-C, and writes
the output atomically, removing the checkpoint. Two objectives use it:

* :class:`BTFFit` (:func:`train`, ``neubtf train``): a neural BTF fitted to a
  dataset, :func:`neubtf_mi.train.fit.train_step` on batches of a
  :class:`~neubtf_mi.train.batches.DatasetBatches` (any ``batches(step) ->
  Batch`` serves, e.g. :class:`~neubtf_mi.train.batches.ArrayBatches` on plain
  arrays), the held-out PSNR as its evaluation;
* :class:`~neubtf_mi.train.sampler_fit.SamplerFit`
  (:func:`~neubtf_mi.train.sampler_fit.fit_sampler`, ``neubtf train-sampler``):
  the importance sampler of a frozen BTF, the variance gain of ``f / pdf``
  against the cosine as its evaluation.

An objective provides (attributes, and methods the loop calls):

``opt``
    a ``dr.opt.Adam`` holding every parameter it optimises and nothing else:
    the checkpoint stores exactly these values and their Adam moments
    (:mod:`neubtf_mi.train.checkpoint`), so a resumed run continues bit for bit.
``steps``, ``learning_rate(k)``
    the number of steps and the learning rate of step ``k``
    (:func:`~neubtf_mi.train.options.learning_rate`: the one schedule, cosine, step or
    constant).
``step(k)``
    one optimisation step on batch ``k`` (the loop has set the learning rate):
    the model's parameters from ``opt``, the loss, its gradient,
    ``opt.step()``; returns the (lazy) loss. Batch ``k`` must be a function of
    the seed and ``k`` only: a resumed run then draws the batches an
    uninterrupted one would.
``metrics``, ``evaluate()``
    the names of what ``evaluate()`` measures (``{name: float}``, every
    ``eval_every`` steps and after the last, appended to ``history[name]`` as
    ``[step, value]``); ``()``: no evaluation.
``sync()``
    the optimiser's values into the model (before an evaluation, at the end).
``identity``, ``checkpoint_tag``
    what makes a checkpoint this run's (a dict of ``objective``, ``config`` and
    ``run``, compared with the checkpoint's header), and the tag in the
    checkpoint's name (``<stem>.<tag>.ckpt.npz``; ``""``: ``<stem>.ckpt.npz``).
``finish(run)``, ``save(output, info)``
    the output's ``info`` record from the :class:`Run` (steps, time, history),
    and writing the output (:func:`neubtf_mi.model.weights.save`, atomic).
``name``, ``postfix(history)``
    the progress bar's label and the fields it shows.

Fitting a material to rendered images through Mitsuba's ``prb`` is an
objective of the same shape: ``opt`` holds the ``neubtf`` BSDF's parameters
(``mi.traverse(scene)``: ``decoder.pyramid``, ``decoder.mlp``, ...), ``step(k)``
updates the scene parameters from ``opt``, renders with ``seed=k``, takes the
image loss against the target, ``dr.backward`` and ``opt.step()``;
``evaluate()`` is the image error at a fixed seed, ``save`` the material's
weights file. Its checkpoints, Ctrl-C and output come from :func:`optimise`.
"""

from __future__ import annotations

import signal
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import drjit as dr

from ..model import ModelConfig, NeuralBTF, config_name
from ..model.config import CONFIG_NAMES
from ..model import weights as weights_io
from .checkpoint import checkpoint_path, resume_state, save_checkpoint
from ..metrics import psnr_pair
from . import anneal, heldout
from .fit import make_optimizer, train_step
from .loss import loss_function
from .batches import DatasetBatches, heldout_subset, single_lod
from .options import TrainOptions
from .recipe import ModelRecipe, Recipe

def trained_lod_range(dataset, cfg: ModelConfig) -> tuple[float, float]:
    """Levels of detail the data covers (clamped to the pyramid): the render range."""
    lods = [float(l) for l in dataset.lods]
    top = float(cfg.levels - 1)
    return min(min(lods), top), min(max(lods), top)


def _describe_dataset(dataset) -> dict:
    # Provenance that travels with the file: the dataset's name and meta.json,
    # not an absolute path of this machine (weights.dataset_record).
    return weights_io.dataset_record(Path(dataset.path).resolve().name, dataset.meta)


@dataclass
class TrainResult:
    """What :func:`optimise` returns: the model, the ``info`` its output holds, the
    history (``{"loss": [[step, value], ...], <metric>: [...]}``) and the output path."""
    model: NeuralBTF
    info: dict
    history: dict = field(default_factory=dict)
    output: Path | None = None


@dataclass
class Run:
    """How a call of :func:`optimise` went: the step it started from (0, or the
    checkpoint's), the seconds of training over every call of the run (the
    checkpoint carries them), the history, and the ``time.perf_counter()`` after
    the first step of this call (kernels compiled) and after the last."""
    start: int
    elapsed: float
    history: dict
    t_warm: float | None
    t_end: float


class Objective:
    """What :func:`optimise` optimises (module doc). Subclasses set ``opt``, ``steps``,
    ``identity`` and ``model`` and implement :meth:`learning_rate`, :meth:`step`,
    :meth:`sync` and :meth:`finish`."""

    #: the progress bar's label
    name = "train"
    #: the checkpoint is ``<stem>.<tag>.ckpt.npz`` (``""``: ``<stem>.ckpt.npz``)
    checkpoint_tag = ""
    #: the names :meth:`evaluate` returns
    metrics: tuple = ()

    def learning_rate(self, step: int) -> float:
        raise NotImplementedError

    def step(self, step: int):
        """One optimisation step on batch ``step``; returns the (lazy) loss."""
        raise NotImplementedError

    def evaluate(self) -> dict:
        """``{name: value}`` for each of :attr:`metrics`."""
        return {}

    def sync(self) -> None:
        """Copy the optimiser's values into the model."""
        raise NotImplementedError

    def finish(self, run: Run) -> dict:
        """The output's ``info`` after the last step (the model synchronised)."""
        raise NotImplementedError

    def save(self, output, info: dict) -> None:
        weights_io.save(self.model, output, info=info)

    def new_history(self) -> dict:
        return {"loss": [], **{name: [] for name in self.metrics}}

    def postfix(self, history: dict) -> dict:
        """The progress bar's fields: the last loss and measurements."""
        return {name: f"{values[-1][1]:.4g}" if values else "-"
                for name, values in history.items()}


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


def run_steps(objective: Objective, *, start: int = 0, history: dict | None = None,
              eval_every: int = 0, after_step=None, progress: bool = False):
    """The training loop: steps ``start`` .. ``objective.steps - 1`` of ``objective``.

    Step ``k`` sets the learning rate ``objective.learning_rate(k)`` and runs
    ``objective.step(k)``. The loss is read back every ``min(10, eval_every)``
    steps (reading it waits for the step) and appended to ``history["loss"]`` as
    ``[step, loss]``; ``objective.evaluate()`` runs every ``eval_every`` steps and
    after the last (0: never). ``after_step(done, record)`` runs after every step
    (``done`` 1-based; ``record`` holds its lr, and the loss and measurements when
    taken): checkpoints, interruption, callbacks. On return the model holds the
    optimiser's values (``objective.sync()``).

    Returns the ``time.perf_counter()`` at which the first step of this call
    ended (kernels compiled: the start of the warm steps), or None if none ran.
    """
    history = objective.new_history() if history is None else history
    steps = objective.steps
    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=steps, initial=start, unit="it", dynamic_ncols=True,
                   desc=objective.name)
    log_every = max(1, min(10, eval_every)) if eval_every else 10
    t_warm = None
    try:
        for step in range(start, steps):
            lr = objective.learning_rate(step)
            objective.opt.set_learning_rate(lr)
            loss = objective.step(step)
            done = step + 1
            record = {"lr": lr}
            if done % log_every == 0 or done == steps:
                record["loss"] = float(loss[0])
                history["loss"].append([done, record["loss"]])
            if objective.metrics and eval_every and (done % eval_every == 0 or done == steps):
                for name, value in objective.evaluate().items():
                    record[name] = value
                    history.setdefault(name, []).append([done, value])
            if bar is not None:
                bar.set_postfix(objective.postfix(history), refresh=False)
                bar.update(1)
            if after_step is not None:
                after_step(done, record)
            if t_warm is None:
                t_warm = time.perf_counter()
    finally:
        if bar is not None:
            bar.close()
    dr.sync_thread()
    objective.sync()
    return t_warm


def optimise(objective: Objective, *, output=None, resume="auto", eval_every: int = 100,
             checkpoint_every: int = 100, progress: bool = False, callback=None) -> TrainResult:
    """Run ``objective`` to its last step: resume, :func:`run_steps`, checkpoints, output.

    output
        weights file to write at the end (``objective.save``); its checkpoint
        (:func:`~neubtf_mi.train.checkpoint.checkpoint_path` with the objective's
        tag) is written every ``checkpoint_every`` steps and on Ctrl-C, and
        removed once the output is written. None: no checkpoint, no file.
    resume
        ``"auto"``: continue from the output's checkpoint if there is one;
        ``True``: require one; ``False``: start over (discarding it). A checkpoint
        whose ``identity`` differs from the objective's is refused.
    callback
        ``callback(step, record)`` after every completed step ``step`` (1-based,
        after that step's checkpoint); ``record`` is a dict with the step's lr
        (and the loss and measurements when taken).
    """
    for name, k in (("eval_every", eval_every), ("checkpoint_every", checkpoint_every)):
        if not isinstance(k, int) or isinstance(k, bool) or k < 1:
            raise ValueError(f"training option {name}={k!r}: must be a positive integer")
    ckpt = checkpoint_path(output, objective.checkpoint_tag) if output is not None else None
    mine = objective.identity

    def mismatch(header):
        diff = [k for k in mine if mine[k] != header.get(k)]
        return f"its {' and '.join(diff)} differ from this one's" if diff else None
    start, elapsed, history = resume_state(ckpt, resume, objective.opt,
                                           objective.new_history(), mismatch)

    def after_step(done, record):
        nonlocal elapsed, t0
        if ckpt is not None and (done % checkpoint_every == 0 or interrupt.hit):
            elapsed += time.perf_counter() - t0
            t0 = time.perf_counter()
            save_checkpoint(ckpt, objective.opt, done,
                            {**mine, "history": history, "elapsed": elapsed})
        if interrupt.hit:
            where = (f"checkpoint {ckpt} written; run the same command again to resume"
                     if ckpt is not None else "no output path, so no checkpoint")
            print(f"\ninterrupted after step {done}: {where}", file=sys.stderr)
            raise KeyboardInterrupt(f"interrupted after step {done}")
        if callback is not None:
            callback(done, record)

    t0 = time.perf_counter()
    with _DeferredInterrupt() as interrupt:
        t_warm = run_steps(objective, start=start, history=history, eval_every=eval_every,
                           after_step=after_step, progress=progress)
    t_end = time.perf_counter()
    elapsed += t_end - t0
    info = objective.finish(Run(start, elapsed, history, t_warm, t_end))
    if output is not None:
        objective.save(output, info)
        if ckpt.exists():
            ckpt.unlink()
    return TrainResult(model=objective.model, info=info, history=history,
                       output=Path(output) if output is not None else None)


class BTFFit(Objective):
    """A neural BTF fitted to batches: every parameter of ``model`` (both pyramids and
    both MLPs), loss ``options.loss``, NeuMIP's blur annealing when ``options.blur_anneal``.

    batches
        ``batches(step) -> Batch``
        (:class:`~neubtf_mi.train.batches.DatasetBatches`, :class:`ArrayBatches`).
    options
        :class:`TrainOptions` with ``lr`` resolved (:meth:`TrainOptions.for_config`).
    opt
        the optimiser (default: a new Adam over the model's parameters).
    recipe
        the :class:`~neubtf_mi.train.recipe.Recipe` of the run, recorded in the output's
        ``info["recipe"]`` (None: none recorded).
    dataset
        the :class:`BTFDataset` ``batches`` draws from: its held-out PSNR
        (``eval_samples`` test samples) is the evaluation ``"psnr"``, its
        test split the final one, its name the provenance. None: no evaluation,
        and :meth:`finish` is not available (:func:`run_steps` only).
    """

    def __init__(self, model, batches, options: TrainOptions, *, opt=None, dataset=None,
                 eval_samples: int = 32768, recipe=None):
        self.model, self.batches, self.options, self.dataset = model, batches, options, dataset
        self.recipe = recipe
        self.steps = options.steps
        self.opt = make_optimizer(model, options.lr) if opt is None else opt
        self.loss_fn = loss_function(options.loss, options.relative_eps)
        self.blur_steps = anneal.schedule(options.steps) if options.blur_anneal else {}
        self.name = f"train {config_name(model.cfg)}"
        self.metrics = ("psnr",) if dataset is not None else ()
        self.identity = {"objective": "btf", "config": model.cfg.to_dict(),
                         "run": {"options": options.to_dict()}}
        if dataset is not None:
            self.held = heldout_subset(dataset, eval_samples)
            self.fixed_lod = single_lod(dataset)
            self.identity["run"]["dataset"] = str(Path(dataset.path).resolve())

    def learning_rate(self, step: int) -> float:
        return self.options.learning_rate(step)

    def step(self, step: int):
        loss = train_step(self.model, self.opt, self.batches(step), self.loss_fn)
        if step + 1 in self.blur_steps:
            anneal.apply(self.model, self.opt, self.blur_steps[step + 1])
        return loss

    def evaluate(self) -> dict:
        self.sync()
        held = self.held
        return {"psnr": psnr_pair(heldout.predict(self.model, *held[:4], self.fixed_lod),
                                  held[4])["psnr_linear"]}

    def sync(self) -> None:
        self.model.set_params(self.opt)

    def finish(self, run: Run) -> dict:
        dataset, opts = self.dataset, self.options
        warm = opts.steps - run.start - 1
        final = heldout.evaluate(self.model, dataset,
                                 "test" if len(dataset.test_indices) else "train")
        recipe = {} if self.recipe is None else {"recipe": self.recipe.to_dict()}
        return {"trained_by": "neubtf train", "config_name": config_name(self.model.cfg),
                "dataset": _describe_dataset(dataset), **recipe, "training": opts.to_dict(),
                "seconds": round(run.elapsed, 3),
                "steps_per_s": round(opts.steps / max(run.elapsed, 1e-9), 3),
                "steps_per_s_warm": (round(warm / (run.t_end - run.t_warm), 3)
                                     if warm > 0 else None),
                "psnr_linear": final["psnr_linear"], "psnr_srgb": final["psnr_srgb"],
                "eval_split": final["split"], "per_lod": final["per_lod"],
                "resumed_from": run.start or None}


def train(dataset, recipe="default", steps: int | None = None, *, output=None, resume="auto",
          eval_every: int = 100, checkpoint_every: int = 100, eval_samples: int = 32768,
          progress: bool = False, callback=None, **train_changes) -> TrainResult:
    """Train a neural BTF on ``dataset`` (a :class:`BTFDataset` or a path): :class:`BTFFit`
    run by :func:`optimise`, the recipe recorded in the output.

    recipe
        a :class:`~neubtf_mi.train.recipe.Recipe`, a built-in recipe name (by default
        ``"default"``) or a recipe file (:meth:`Recipe.load`), a configuration (1-5 or its
        name: the default recipe with it) or a :class:`ModelConfig` (the default recipe
        with that model, every field explicit); see :func:`as_recipe`.
    steps, train_changes
        fields of the recipe's ``train`` section (:class:`TrainOptions`), e.g. ``lr=1e-3``.
    output, resume, checkpoint_every, callback
        as for :func:`optimise`: the weights file, its checkpoint ``<stem>.ckpt.npz``.
    eval_every, eval_samples
        the held-out PSNR of ``eval_samples`` test samples every ``eval_every`` steps.
    """
    if not hasattr(dataset, "rgb"):
        from ..data import load_dataset
        dataset = load_dataset(dataset)
    if steps is not None:
        train_changes["steps"] = int(steps)
    recipe = as_recipe(recipe, **train_changes)
    cfg = recipe.model_config(dataset)
    opts = recipe.options(cfg)

    model = NeuralBTF.create(cfg)
    model.lod_range = trained_lod_range(dataset, cfg)
    batches = DatasetBatches(dataset, opts.batch_size, opts.seed, opts.uv_mode)
    objective = BTFFit(model, batches, opts, dataset=dataset, eval_samples=eval_samples,
                       recipe=recipe)
    return optimise(objective, output=output, resume=resume, eval_every=eval_every,
                    checkpoint_every=checkpoint_every, progress=progress, callback=callback)


def as_recipe(recipe, **train_changes):
    """A :class:`~neubtf_mi.train.recipe.Recipe` from what :func:`train` accepts, with
    ``train_changes`` (fields of its ``train`` section) applied."""
    if isinstance(recipe, ModelConfig):
        recipe = Recipe(model=ModelRecipe.of(recipe))
    elif isinstance(recipe, int) or (isinstance(recipe, str) and (
            recipe.isdigit() or recipe.lower() in CONFIG_NAMES)):
        recipe = Recipe.load("default").with_config(recipe)
    elif not isinstance(recipe, Recipe):
        recipe = Recipe.load(recipe)
    if train_changes:
        recipe = recipe.with_changes({f"train.{k}": v for k, v in train_changes.items()})
    return recipe
