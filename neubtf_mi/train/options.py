"""The optimisation options of the two objectives: :class:`TrainOptions` (a neural
BTF, the ``train`` section of a recipe) and :class:`SamplerOptions` (its importance
sampler), with the one learning-rate schedule, :func:`learning_rate`."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from .loss import LOSSES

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


@dataclass(frozen=True)
class TrainOptions:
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
    uv_mode: str = "centre"
    blur_anneal: bool = False     # NeuMIP's texture blur annealing (train/anneal.py)
    loss: str = "mse"             # a name in train/loss.LOSSES (the mean of noisy targets)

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

    def for_config(self, cfg) -> "TrainOptions":
        """These options with ``lr`` set: :data:`DEFAULT_LR` of ``cfg`` when it is None."""
        return self if self.lr is not None else dataclasses.replace(
            self, lr=DEFAULT_LR[cfg.activation])

    def learning_rate(self, step: int) -> float:
        """Learning rate of step ``step`` (0-based): :func:`learning_rate`."""
        if self.lr is None:
            raise ValueError("TrainOptions.lr is None: resolve it with for_config(cfg) first")
        return learning_rate(step, self.steps, self.lr, self.lr_final, self.schedule)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class SamplerOptions:
    """How the sampler is trained (with the BTF and the seed, these fix the result)."""
    steps: int = 4000
    batch_size: int = 1 << 13      # BTF evaluations per step: batch_size // N^2 queries
    lr: float = 1e-2
    lr_final: float = 0.1          # cosine decay to lr * lr_final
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

    def learning_rate(self, step: int) -> float:
        return learning_rate(step, self.steps, self.lr, self.lr_final, "cosine")

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)
