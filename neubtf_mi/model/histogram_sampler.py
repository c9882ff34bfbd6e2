"""The learned histogram sampler: an MLP that predicts a piecewise-constant density per query.

The lobe mixture (:mod:`neubtf_mi.model.lobe_sampler`) gains 1.6x on ``bumps``
where a perfect sampler gains ~7x (``benchmarks/bench_sampling.py --oracle``):
one tilted cosine lobe and one GGX lobe cannot hold a relief texel lit from two
grazing sides. NeuSample (Xu et al. 2023) names the other families: normalising
flows and histograms. A histogram is the one that is exact in the limit, cheap to
sample without iterations, and has a closed-form density.

**The domain.** Mitsuba's cosine warp (Shirley and Chiu's concentric map,
``mi.warp.square_to_cosine_hemisphere``) takes the unit square to the
hemisphere with density ``cos(theta)/pi``: equal areas of the square are equal
shares of the cosine measure. The square is cut into ``N x N`` bins; the
network gives bin ``b`` a probability ``P_b`` (a softmax), and the density of
a light direction ``wi`` whose square point lands in bin ``b`` is::

    pdf(wi | wo) = cos(theta_i)/pi * (c + (1 - c) N^2 P_b)

- ``c`` (:attr:`HistogramConfig.cosine_share`): the fixed share of plain cosine
  sampling, so every direction where the BTF is non-zero keeps a density, and
  the sample weight stays bounded: ``eval / pdf = pi rho / (c + (1 - c) N^2 P_b)
  <= pi rho / c``, the plain cosine's weight ``pi rho`` divided by the
  histogram's *relative* density -- nothing divides by a cosine near 0.
- Why the concentric square, not polar bins (rings of ``1 - cos^2`` by sectors
  of ``phi``)? Measured with the best histogram each family can hold (the bin
  masses of the BTF itself, 128 random queries, 8 x 8 bins, variance of
  ``f / p`` against the cosine's): concentric 14.3x / 17.4x / 25.6x on
  bumps / bricks / grooves, polar 11.2x / 12.3x / 12.6x; the lobe mixture's
  trained network reaches 2.7x / 1.9x / 9.3x there, and 4 x 4 concentric bins
  would already hold 5.4x / 6.2x / 8.7x.

**The network**: ``features + 3 -> hidden x depth -> N^2``, ReLU; it reads what
the lobe sampler reads (the decoder's features at the query's ``uv'``, and the
view). Outputs are the bins' logits ``l_b``; ``P_b = exp(l_b - max l) / S``.

**Sampling** (``sample1`` picks the strategy, then the bin; ``sample2`` the point in
the bin): below ``c`` the plain cosine of ``sample2``; else ``u = (sample1 - c) /
(1 - c)`` walks the cumulative masses to the first bin ``b`` whose cumulative
mass exceeds ``u S`` (an unrolled loop over the bins, selects only), and
``(ix + s2.x, iy + s2.y) / N`` is warped to the hemisphere. The returned pdf is
:func:`HistogramSampler.pdf` of the returned direction (its bin found again by the
inverse warp), so ``bs.pdf == pdf(bs.wo)`` holds by construction.

Training (:mod:`neubtf_mi.train.sampler_fit`): the forward KL, with one
jittered direction per bin as the proposal (a stratified cosine sample), so
every bin's mass is estimated at every step.

:class:`SeparableSampler` (kind ``"separable"``, the default) keeps the bins
and the density and makes ``P_b`` a row's softmax times a column's: ``2N``
outputs for ``N^2`` bins, which holds more than a full histogram of as many
outputs (its docstring).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import ClassVar

import drjit as dr
import mitsuba as mi
import numpy as np

from .config import from_fields
from .sampler_mlp import SamplerMLP, check_common, config_error, maximum

INV_PI = 1.0 / math.pi
#: The kind names in a weights file's sampler header.
KIND = "histogram"
SEPARABLE_KIND = "separable"


@dataclass(frozen=True)
class HistogramConfig:
    """Sizes and constants of a :class:`HistogramSampler` (see module doc).

    bins
        ``N``: the square is cut into ``N x N`` bins (``N^2`` network outputs).
    hidden, depth
        width and number of hidden layers of the MLP.
    cosine_share
        ``c``: the fixed share of plain cosine sampling, in (0, 1]. Bounds the
        sample weight by ``pi rho / c``.
    seed
        seed of the initial weights.
    """

    bins: int = 4
    hidden: int = 16
    depth: int = 2
    cosine_share: float = 0.1
    seed: int = 0
    kind: str = KIND
    KIND: ClassVar[str] = KIND
    #: the fields that must be positive integers
    INTEGERS: ClassVar[tuple] = ("bins", "hidden", "depth")

    def __post_init__(self):
        check_common(self, self.KIND, self.INTEGERS)
        if self.bins > 32:
            raise config_error(self, "bins", "must be at most 32 (the sampler walks every "
                                             "bin per query)")

    @property
    def n_out(self) -> int:
        return self.bins * self.bins

    @property
    def shape(self) -> str:
        """The density's shape, in words (``neubtf info``)."""
        return f"{self.bins} × {self.bins} bins"

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "HistogramConfig":
        return from_fields(cls, d, "sampler configuration")


@dataclass(frozen=True)
class SeparableConfig(HistogramConfig):
    """A :class:`SeparableSampler`'s: ``N x N`` bins from ``(1 + bands) N`` outputs (the
    fields are :class:`HistogramConfig`'s, and ``bands``).

    bands
        the rows fall into ``bands`` bands of ``N / bands`` consecutive rows, each
        with a column marginal of its own (1: one for all rows, ``2 N`` outputs;
        ``N``: the full histogram's ``N^2``, plus ``N``).

    Its cosine share is 0.05, not 0.1: with 4,000 training steps it gained 3.43x
    against 3.31x (bumps), 3.74x against 3.39x (glossy) and 3.46x against 3.23x
    (bricks) at equal spp under ``neubtf_path`` and an environment
    (docs/training.md); the weight bound ``pi rho / c`` doubles."""

    bins: int = 8
    cosine_share: float = 0.05
    bands: int = 1
    kind: str = SEPARABLE_KIND
    KIND: ClassVar[str] = SEPARABLE_KIND
    INTEGERS: ClassVar[tuple] = HistogramConfig.INTEGERS + ("bands",)

    def __post_init__(self):
        super().__post_init__()
        if self.bins % self.bands:
            raise config_error(self, "bands", f"must divide bins={self.bins} (each band "
                                              f"holds whole rows)")

    @property
    def n_out(self) -> int:
        return (1 + self.bands) * self.bins

    @property
    def shape(self) -> str:
        bands = f", {self.bands} bands of rows" if self.bands > 1 else ""
        return f"{self.bins} × {self.bins} bins, row × column{bands}"


@dataclass
class Histogram:
    """One query's bin masses (Dr.Jit Floats): ``mass[b] / total = P_b``."""
    mass: list
    total: object


def square_bin(point, n: int):
    """Bin ``(ix, iy)`` (UInt32) of a point of the unit square; the edge ``1.0`` joins the last bin."""
    ix = mi.UInt32(dr.clip(dr.floor(point.x * n), 0, n - 1))
    iy = mi.UInt32(dr.clip(dr.floor(point.y * n), 0, n - 1))
    return ix, iy


def softmax(logits: list) -> Histogram:
    """The masses ``exp(l_b - max l)`` and their sum (never 0: the largest is 1)."""
    top = maximum(logits)
    # A non-finite logit (a NaN input) would make every mass NaN: such a
    # query gets the uniform histogram, whose density is the cosine's.
    ok = dr.isfinite(top)
    mass = [dr.select(ok, dr.exp(x - top), 1.0) for x in logits]
    total = mass[0]
    for m in mass[1:]:
        total = total + m
    return Histogram(mass, total)


def log_softmax(logits: list) -> list:
    """``log P_b`` of the softmax of ``logits``, differentiable (training's cross-entropy);
    the shift is detached, which changes no value and no gradient."""
    top = maximum([dr.detach(x) for x in logits])
    log_total = dr.log(dr.sum([dr.exp(x - top) for x in logits])) + top
    return [x - log_total for x in logits]


def walk(hist: Histogram, u):
    """The bin a uniform ``u`` in [0, 1) picks with probability ``P_b``, and ``u``'s
    position inside that bin's share, again uniform in [0, 1) (sample reuse).

    The first bin whose cumulative mass exceeds ``u S`` (the last one if rounding
    leaves ``u`` at the total); an unrolled loop over the bins, selects only.
    """
    target = u * hist.total
    chosen = mi.UInt32(len(hist.mass) - 1)
    below = mi.Float(0.0)           # the cumulative mass before the chosen bin
    width = hist.mass[-1]
    found = mi.Bool(False)
    cum = mi.Float(0.0)
    for b, m in enumerate(hist.mass):
        hit = ~found & (target < cum + m)
        chosen = dr.select(hit, b, chosen)
        below = dr.select(hit, cum, below)
        width = dr.select(hit, m, width)
        found |= hit
        cum = cum + m
    below = dr.select(found, below, cum - width)
    # width > 0 whenever a bin was found; the last bin's mass may be 0 otherwise.
    rest = dr.select(width > 0, (target - below) / dr.select(width > 0, width, 1.0), 0.5)
    return chosen, dr.clip(rest, 0.0, 0.99999994)


def select_bin(values: list, index):
    """``values[index]`` per lane, for a Python list of Floats (an unrolled select chain)."""
    out = values[0]
    for b in range(1, len(values)):
        out = dr.select(index == b, values[b], out)
    return out


class HistogramSampler(SamplerMLP):
    """The histogram sampler of a material whose decoder hands it ``n_features`` features."""

    @classmethod
    def create(cls, cfg: HistogramConfig, n_features: int) -> "HistogramSampler":
        """Freshly initialised (:meth:`SamplerMLP.initial`): every query starts near the
        uniform histogram (the cosine)."""
        return cls(cfg, n_features).initial(np.zeros(cfg.n_out))

    def logits(self, features: list, view) -> list:
        """The bins' logits for decoder features ``features`` and unit view ``view``."""
        return self.outputs(features, view)

    def __call__(self, features: list, view) -> Histogram:
        """The bin masses (:func:`softmax`) of a query."""
        return softmax(self.logits(features, view))

    def log_probs(self, features: list, view) -> list:
        """``log P_b`` of every bin ``b = iy N + ix``, differentiable (training)."""
        return log_softmax(self.logits(features, view))

    # -- density and sampling --------------------------------------------------
    def bin_probability(self, hist: Histogram, ix, iy):
        """``P_b`` of bin ``(ix, iy)``."""
        return select_bin(hist.mass, iy * self.cfg.bins + ix) / hist.total

    def pick_bin(self, hist: Histogram, u):
        """The bin ``(ix, iy)`` a uniform ``u`` picks with probability ``P_b``."""
        chosen, _ = walk(hist, u)
        n = self.cfg.bins
        return chosen % n, chosen // n

    def relative_density(self, hist: Histogram, light):
        """``c + (1 - c) N^2 P_b``: the density of ``light`` relative to the cosine's."""
        n, c = self.cfg.bins, self.cfg.cosine_share
        ix, iy = square_bin(mi.warp.cosine_hemisphere_to_square(light), n)
        return dr.fma((1.0 - c) * n * n, self.bin_probability(hist, ix, iy), c)

    def pdf(self, hist: Histogram, view, light):
        """Density of sampling ``light`` for ``view``: 0 unless both are above the horizon."""
        ok = (view.z > 0) & (light.z > 0)
        p = light.z * INV_PI * self.relative_density(hist, light)
        return dr.select(ok & dr.isfinite(p), p, 0.0)

    def sample(self, hist: Histogram, view, sample1, sample2):
        """A light direction for ``view`` and its density ``(light, pdf)`` (module doc)."""
        n, c = self.cfg.bins, self.cfg.cosine_share
        u = dr.clip((sample1 - c) / (1.0 - c), 0.0, 1.0) if c < 1 else 0.0 * sample1
        ix, iy = self.pick_bin(hist, u)
        point = mi.Point2f((mi.Float(ix) + sample2.x) / n, (mi.Float(iy) + sample2.y) / n)
        point = dr.select(sample1 < c, sample2, point)
        light = mi.warp.square_to_cosine_hemisphere(point)
        return light, self.pdf(hist, view, light)

    def __repr__(self):
        return (f"{type(self).__name__}[MLP {self.n_in}->{self.cfg.depth}x{self.cfg.hidden}->"
                f"{self.cfg.n_out} ({self.cfg.shape}), "
                f"cosine share {self.cfg.cosine_share}]")


@dataclass
class Marginals:
    """A separable query's row and column masses: ``P_b = P_row[iy] P_col,g[ix]``, ``g``
    the band of row ``iy`` (``cols`` has one histogram per band)."""
    rows: Histogram
    cols: list


def band_columns(cols: list, iy) -> Histogram:
    """Per lane, the column histogram (one of ``cols``, one per band) of row ``iy``'s band."""
    if len(cols) == 1:
        return cols[0]
    n = len(cols[0].mass)
    band = iy // (n // len(cols))
    return Histogram([select_bin([c.mass[j] for c in cols], band) for j in range(n)],
                     select_bin([c.total for c in cols], band))


class SeparableSampler(HistogramSampler):
    """The histogram sampler whose ``N x N`` bin probabilities are a product of two
    marginals, ``P_(ix, iy) = R_iy C_ix`` (each a softmax of ``N`` outputs).

    Why: at the same 16 outputs as the full 4 x 4 histogram, separable 8 x 8
    bins hold more. The best each can hold (the bins' masses of the BTF itself;
    for the separable one the product of their marginals, the forward-KL
    optimum; 128 random queries, variance of ``f / p`` against the cosine's):
    full 4 x 4 5.35x / 6.24x / 8.67x / 5.67x on bumps / bricks / grooves / a
    glossy photographic material, separable 8 x 8 7.49x / 12.6x / 14.3x /
    6.84x, separable 16 x 16 (32 outputs) 9.86x / 19.5x / 19.2x / 8.28x (at lod
    0; over the trained lod range separable 8 x 8 holds 6.49x on bumps, and its
    trained sampler reaches 5.64x of it: docs/training.md, "Bands").

    Sampling draws the row from ``u`` and the column from ``u``'s position inside
    the row's share (:func:`walk`): two walks over ``N`` bins, not one over ``N^2``.

    **Bands** (``cfg.bands`` = B): row ``iy`` takes its column marginal from its
    band ``g = iy // (N / B)``, so ``P_(ix, iy) = R_iy C_g,ix`` from ``(1 + B) N``
    outputs; the forward-KL optimum is then the row marginal times each band's
    own column marginal. What each can hold on the trained lod range (a throw-away
    script, the bins' masses of the BTF itself, cosine share 0.05): bumps 6.49x /
    8.47x / 11.4x for B = 1 / 2 / 4 (the full 8 x 8 14.0x), a glossy photographic
    material 4.85x / 7.34x / 11.2x (16.7x).
    """

    def __call__(self, features: list, view) -> Marginals:
        o = self.logits(features, view)
        n = self.cfg.bins
        return Marginals(softmax(o[:n]), [softmax(o[k:k + n])
                                          for k in range(n, len(o), n)])

    def log_probs(self, features: list, view) -> list:
        o = self.logits(features, view)
        n = self.cfg.bins
        rows = log_softmax(o[:n])
        cols = [log_softmax(o[k:k + n]) for k in range(n, len(o), n)]
        per_band = n // self.cfg.bands
        return [r + k for iy, r in enumerate(rows) for k in cols[iy // per_band]]

    def bin_probability(self, hist: Marginals, ix, iy):
        cols = band_columns(hist.cols, iy)
        return (select_bin(hist.rows.mass, iy) / hist.rows.total) * \
            (select_bin(cols.mass, ix) / cols.total)

    def pick_bin(self, hist: Marginals, u):
        iy, rest = walk(hist.rows, u)
        ix, _ = walk(band_columns(hist.cols, iy), rest)
        return ix, iy
