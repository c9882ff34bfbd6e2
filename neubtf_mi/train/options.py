"""The optimisation options of the three objectives, checked on construction:
:class:`TrainOptions` (a neural BTF, the ``train`` section of a recipe),
:class:`SamplerOptions` (its importance sampler) and :class:`FitOptions` (a material
fitted to images), with the one learning-rate schedule, :func:`learning_rate`."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from .loss import LOSSES, RELATIVE_EPS

SCHEDULES = ("constant", "cosine", "step")

def learning_rate(step: int, steps: int, lr: float, lr_final: float,
                  schedule: str = "cosine") -> float:
    """The learning rate of step ``step`` (0-based) of ``steps``: the one schedule.

    ``cosine``: from ``lr`` down to ``lr * lr_final`` along half a cosine;
    ``step``: ``lr``, then ``lr * sqrt(lr_final)`` from 50 %, ``lr * lr_final``
    from 75 %; ``constant``: ``lr``.
    """
    if schedule == "constant" or steps <= 1:
        return lr
    t = step / (steps - 1)
    if schedule == "cosine":
        f = lr_final + (1 - lr_final) * 0.5 * (1 + math.cos(math.pi * t))
    else:
        f = 1.0 if t < 0.5 else math.sqrt(lr_final) if t < 0.75 else lr_final
    return lr * f


#: Peak learning rate when ``TrainOptions.lr`` is None, by the configuration's
#: activation: sine networks fall behind at the ReLU ones' rate with a longer budget
#: (docs/ablation.md, "Result").
DEFAULT_LR = {"relu": 3e-3, "sine": 1e-3}


#: How a sample's uv is drawn (``TrainOptions.uv_mode``; train/batches.py).
UV_MODES = ("centre", "jitter")
#: What ``FitOptions.fit`` may select: the parameter keys' suffixes.
FIT_CHOICES = {"all": (".pyramid", ".mlp"), "pyramids": (".pyramid",), "mlps": (".mlp",)}
#: Losses an image fit may use (the log variant compresses radiance; not offered).
IMAGE_LOSSES = ("poster", "mse")


class Checked:
    """Options checked field by field: each rule raises a ValueError that names the
    options (``WHAT``), the field and its value."""

    WHAT = "option"
    ERROR = ValueError

    def bad(self, name: str, why: str):
        raise self.ERROR(f"{self.WHAT} {name}={getattr(self, name)!r}: {why}")

    def positive_ints(self, *names):
        for name in names:
            v = getattr(self, name)
            if not isinstance(v, int) or isinstance(v, bool) or v < 1:
                self.bad(name, "must be a positive integer")

    def positive(self, name: str, why: str = "must be a positive number"):
        v = getattr(self, name)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not (
                math.isfinite(v) and v > 0):
            self.bad(name, why)

    def fraction(self, name: str):
        if not 0 < getattr(self, name) <= 1:
            self.bad(name, "must be in (0, 1]")

    def one_of(self, name: str, choices):
        if getattr(self, name) not in choices:
            self.bad(name, f"must be one of {tuple(choices)}")

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class TrainOptions(Checked):
    """How to train (everything that, with the dataset and config, fixes the result):
    the ``train`` section of a :class:`~neubtf_mi.train.recipe.Recipe`.

    Defaults are the *quick* budget for a 2-core CPU (docs/training.md, "Budgets");
    the ``poster`` recipe has the poster's.
    """
    steps: int = 5000
    batch_size: int = 1 << 14
    lr: float | None = None       # None: DEFAULT_LR of the configuration's activation
    schedule: str = "cosine"
    lr_final: float = 0.05        # cosine/step: final lr as a fraction of lr
    seed: int = 0
    uv_mode: str = "centre"       # UV_MODES
    blur_anneal: bool = False     # NeuMIP's texture blur annealing (train/anneal.py)
    loss: str = "relative"        # a name in train/loss.LOSSES (unbiased per query)
    relative_eps: float = RELATIVE_EPS   # the relative loss's constant (train/loss.py)

    WHAT = "training option"

    def __post_init__(self):
        self.positive_ints("steps", "batch_size")
        if self.lr is not None:
            self.positive("lr", "must be a positive number (or None: the configuration's "
                                "default)")
        self.one_of("schedule", SCHEDULES)
        self.fraction("lr_final")
        self.one_of("uv_mode", UV_MODES)
        self.one_of("loss", LOSSES)
        self.positive("relative_eps")

    def for_config(self, cfg) -> "TrainOptions":
        """These options with ``lr`` set: :data:`DEFAULT_LR` of ``cfg`` when it is None."""
        return self if self.lr is not None else dataclasses.replace(
            self, lr=DEFAULT_LR[cfg.activation])

    def learning_rate(self, step: int) -> float:
        """Learning rate of step ``step`` (0-based): :func:`learning_rate`."""
        if self.lr is None:
            raise ValueError("TrainOptions.lr is None: resolve it with for_config(cfg) first")
        return learning_rate(step, self.steps, self.lr, self.lr_final, self.schedule)


class _CosineDecay(Checked):
    """``steps``, ``lr`` and ``lr_final`` of a cosine decay, checked."""

    def check_schedule(self):
        self.positive_ints("steps")
        self.positive("lr")
        self.fraction("lr_final")

    def learning_rate(self, step: int) -> float:
        return learning_rate(step, self.steps, self.lr, self.lr_final, "cosine")


@dataclass(frozen=True)
class SamplerOptions(_CosineDecay):
    """How the sampler is trained (with the BTF and the seed, these fix the result)."""
    steps: int = 4000
    batch_size: int = 1 << 13      # BTF evaluations per step: batch_size // N^2 queries
    lr: float = 1e-2
    lr_final: float = 0.1          # cosine decay to lr * lr_final
    seed: int = 0

    WHAT = "sampler training option"

    def __post_init__(self):
        self.check_schedule()
        self.positive_ints("batch_size")


@dataclass(frozen=True)
class FitOptions(_CosineDecay):
    """How a material is fitted to images (with the targets and the start, these fix
    the result; :mod:`neubtf_mi.render.fit_images`)."""
    steps: int = 300
    lr: float = 1e-2
    lr_final: float = 0.1          # cosine decay to lr * lr_final
    spp: int = 4                   # samples per pixel of each render of a step
    max_paths: int = 1 << 20       # camera paths per render pass (memory bound)
    images_per_step: int = 1       # targets rendered per step (at most all of them)
    loss: str = "poster"
    fit: str = "all"               # FIT_CHOICES
    integrator: str = "neubtf_path"  # the integrator plugin of the renders; "scene": the scene's
    max_depth: int = 3             # its max_depth (prb: 2 = direct light only; -1: unbounded)
    hinge_queries: int = 4096      # random queries of the hinge per step (0: off)
    seed: int = 0

    WHAT = "image fit option"

    def __post_init__(self):
        self.check_schedule()
        self.positive_ints("spp", "max_paths", "images_per_step")
        if not isinstance(self.max_depth, int) or self.max_depth == 0 or self.max_depth < -1:
            self.bad("max_depth", "must be -1 (unbounded) or a positive integer")
        if not isinstance(self.hinge_queries, int) or self.hinge_queries < 0:
            self.bad("hinge_queries", "must be an integer >= 0")
        self.one_of("loss", IMAGE_LOSSES)
        self.one_of("fit", FIT_CHOICES)
