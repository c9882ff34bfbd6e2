"""The learned importance sampler: an MLP that predicts a binned density of light directions.

A neural BTF sampled with the cosine alone has the sample weight
``eval / pdf = pi rho(wi)``, which varies over the light hemisphere as much as
the material's lobe does. The sampler gives each query ``(uv, wo, lod)`` a
density of the light direction ``wi`` that follows the BTF's own.

**The domain.** Mitsuba's cosine warp (Shirley and Chiu's concentric map,
``mi.warp.square_to_cosine_hemisphere``) takes the unit square to the
hemisphere with density ``cos(theta)/pi``: equal areas of the square are equal
shares of the cosine measure. The square is cut into ``N x N`` bins; bin
``b = (ix, iy)`` gets a probability ``P_b``, and the density of a light
direction ``wi`` whose square point lands in bin ``b`` is::

    pdf(wi | wo) = cos(theta_i)/pi * (c + (1 - c) N^2 P_b)

- ``c`` (:attr:`SamplerConfig.cosine_share`): the fixed share of plain cosine
  sampling, so every direction where the BTF is non-zero keeps a density, and
  the sample weight stays bounded: ``eval / pdf = pi rho / (c + (1 - c) N^2 P_b)
  <= pi rho / c`` (:func:`cos_over_pdf`), the plain cosine's weight ``pi rho``
  divided by the bins' *relative* density: nothing divides by a cosine near 0.
- Why the concentric square, not polar bins (rings of ``1 - cos^2`` by sectors
  of ``phi``)? With the best histogram each can hold (the bin masses of the BTF
  itself), the concentric square's bins lower the variance of ``f / p`` more on
  every shipped material measured (experiments/sampler-family).

**Separable bins with bands.** ``P_(ix, iy) = R_iy C_g,ix``: a softmax ``R`` over
the ``N`` rows times, for the row's band ``g = iy // (N / B)``, a softmax ``C_g``
over the ``N`` columns (``B`` = :attr:`SamplerConfig.bands`), so ``(1 + B) N``
network outputs give ``N^2`` bins. ``B = 1``: one column marginal for all rows
(``2 N`` outputs); ``B = N``: the full histogram (``N^2 + N``). What each can
hold (the forward-KL optimum: the row marginal of the BTF's own bin masses times
each band's column marginal) grows with ``B``, and at equal outputs separable bins
hold more than a coarser full histogram (docs/training.md, "What to expect";
experiments/sampler-family).

**The network**: ``features + 3 -> hidden x depth -> (1 + B) N``, ReLU. It reads
the decoder's pyramid features at the query's parallax-shifted ``uv'`` and level
of detail (:meth:`NeuralBTF.lookup`: the texel state the decoder reads), and the
view ``wo`` (x, y, z). Its outputs are the logits of the row softmax, then of
each band's column softmax.

**Sampling** (``sample1`` picks the strategy and the bin, ``sample2`` the point
in the bin): below ``c`` the plain cosine of ``sample2``; else ``u = (sample1 -
c) / (1 - c)`` picks the row (:func:`walk`: the first bin whose cumulative mass
exceeds ``u S``, an unrolled loop of selects) and ``u``'s position inside the
row's share picks the column: two walks over ``N`` bins, not one over ``N^2``.
``((ix + s2.x) / N, (iy + s2.y) / N)`` is warped to the hemisphere. The returned
pdf is :meth:`ImportanceSampler.pdf` of the returned direction (its bin found
again by the inverse warp), so ``bs.pdf == pdf(bs.wo)`` holds by construction.

Training (:mod:`neubtf_mi.train.sampler_fit`): with the BTF frozen, the
forward KL of the bin masses, estimated with one jittered direction per bin.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import drjit as dr
import mitsuba as mi
import numpy as np

from . import mlp
from .config import from_fields

INV_PI = 1.0 / math.pi
#: The ``kind`` a weights file's sampler record names.
KIND = "separable"
#: The view direction's inputs (x, y, z).
VIEW_INPUTS = 3


@dataclass(frozen=True)
class SamplerConfig:
    """Sizes and constants of an :class:`ImportanceSampler` (see module doc).

    bins
        ``N``: the square is cut into ``N x N`` bins.
    hidden, depth
        width and number of hidden layers of the MLP.
    cosine_share
        ``c``: the fixed share of plain cosine sampling, in (0, 1]. Bounds the
        sample weight by ``pi rho / c``. The default 0.05 with 4,000 training
        steps gains more than 0.1 with 2,000 (experiments/sampler-family).
    bands
        ``B``: the rows fall into ``B`` bands of ``N / B`` consecutive rows, each
        with a column marginal of its own; must divide ``bins``.
    seed
        seed of the initial weights.
    """

    bins: int = 8
    hidden: int = 16
    depth: int = 2
    cosine_share: float = 0.05
    bands: int = 1
    seed: int = 0

    def __post_init__(self):
        for name in ("bins", "hidden", "depth", "bands"):
            v = getattr(self, name)
            if not isinstance(v, int) or isinstance(v, bool) or v < 1:
                raise self._error(name, "must be a positive integer")
        if not (math.isfinite(self.cosine_share) and 0 < self.cosine_share <= 1):
            raise self._error("cosine_share", "must be in (0, 1] (a zero share would leave "
                                              "directions where the BTF is non-zero unsampled)")
        if self.bins > 32:
            raise self._error("bins", "must be at most 32 (the sampler walks every bin of "
                                      "a row per query)")
        if self.bins % self.bands:
            raise self._error("bands", f"must divide bins={self.bins} (each band holds "
                                       f"whole rows)")

    def _error(self, name: str, why: str) -> ValueError:
        return ValueError(f"sampler configuration: {name}={getattr(self, name)!r} {why}")

    @property
    def n_out(self) -> int:
        """The network's outputs: ``(1 + bands) bins``."""
        return (1 + self.bands) * self.bins

    @property
    def shape(self) -> str:
        """The density's shape, in words (``neubtf info``)."""
        bands = f", {self.bands} bands of rows" if self.bands > 1 else ""
        return f"{self.bins} × {self.bins} bins, row × column{bands}"

    def to_dict(self) -> dict:
        """The weights file's sampler record: the fields and ``"kind": "separable"``."""
        return {**dataclasses.asdict(self), "kind": KIND}

    @classmethod
    def from_dict(cls, d: dict) -> "SamplerConfig":
        if not isinstance(d, dict):
            raise ValueError(f"sampler configuration: expected an object, got "
                             f"{type(d).__name__}")
        kind = d.get("kind")
        if kind != KIND:
            raise ValueError(f"kind {kind!r} is not supported (this neubtf_mi has "
                             f"the {KIND!r} sampler only; train one with neubtf "
                             f"train-sampler)")
        return from_fields(cls, {k: v for k, v in d.items() if k != "kind"},
                           "sampler configuration")


# -- shared maths: the cosine's density and the bounded sample weight ------------

def cos_over_pdf(cos_light, pdf_value, cosine_share: float):
    """``cos(theta_i) / pdf``, bounded by ``pi / c`` and 0 where ``pdf`` is 0.

    The sampler's density is at least ``c cos / pi``, so the ratio is at most
    ``pi / c`` wherever the sample is valid; the clamp only absorbs rounding.
    The sample weight ``eval / pdf`` is ``rho * cos_over_pdf``: no division by
    a vanishing density.
    """
    ok = (pdf_value > 0) & (cos_light > 0)
    ratio = cos_light / dr.select(ok, pdf_value, 1.0)
    return dr.select(ok, dr.minimum(ratio, math.pi / cosine_share), 0.0)


# -- histograms: softmax masses, the walk that samples them, lane-wise selects ---

@dataclass
class Histogram:
    """One softmax's masses per query (Dr.Jit Floats): ``mass[b] / total = P_b``."""
    mass: list
    total: object


@dataclass
class Marginals:
    """A query's row and column masses: ``P_b = P_row[iy] P_col,g[ix]``, ``g`` the band
    of row ``iy`` (``cols`` has one histogram per band)."""
    rows: Histogram
    cols: list


def maximum(values: list):
    """The lane-wise largest of a Python list of Floats (a softmax's shift)."""
    top = values[0]
    for x in values[1:]:
        top = dr.maximum(top, x)
    return top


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


def square_bin(point, n: int):
    """Bin ``(ix, iy)`` (UInt32) of a point of the unit square; the edge ``1.0`` joins the last bin."""
    ix = mi.UInt32(dr.clip(dr.floor(point.x * n), 0, n - 1))
    iy = mi.UInt32(dr.clip(dr.floor(point.y * n), 0, n - 1))
    return ix, iy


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


def band_columns(cols: list, iy) -> Histogram:
    """Per lane, the column histogram (one of ``cols``, one per band) of row ``iy``'s band."""
    if len(cols) == 1:
        return cols[0]
    n = len(cols[0].mass)
    band = iy // (n // len(cols))
    return Histogram([select_bin([c.mass[j] for c in cols], band) for j in range(n)],
                     select_bin([c.total for c in cols], band))


class ImportanceSampler:
    """The importance sampler of a material whose decoder hands it ``n_features`` features.

    ``ImportanceSampler(cfg, n_features)`` declares the network (no allocation, as
    :func:`neubtf_mi.model.weights.expected_shapes` needs); :meth:`create` allocates
    fresh weights, :meth:`set_layers` trained ones. Per query::

        marginals = sampler(features, view)
        sampler.pdf(marginals, view, light)                # density of a light direction
        sampler.sample(marginals, view, sample1, sample2)  # -> (light, pdf)
    """

    def __init__(self, cfg: SamplerConfig, n_features: int):
        self.cfg = cfg
        self.n_in = int(n_features) + VIEW_INPUTS
        self.structure = mlp.mlp_structure(self.n_in, cfg.hidden, cfg.depth, cfg.n_out, "relu")
        self.net = None

    @classmethod
    def create(cls, cfg: SamplerConfig, n_features: int) -> "ImportanceSampler":
        """Freshly initialised: PyTorch's ReLU init (seeded by ``cfg.seed``), the output
        layer's weights scaled by 0.1 and its bias 0, so every query starts near the
        uniform bins (the cosine)."""
        s = cls(cfg, n_features)
        rng = np.random.default_rng(cfg.seed)
        layers = mlp.init_layers(s.n_in, cfg.hidden, cfg.depth, cfg.n_out, "relu", 30.0, rng)
        w, _ = layers[-1]
        layers[-1] = (0.1 * w, np.zeros(cfg.n_out, np.float32))
        s.set_layers(layers)
        return s

    # -- the network ---------------------------------------------------------
    def set_layers(self, layers):
        self.net = mlp.pack_layers(self.structure, layers)

    def layers(self):
        return mlp.unpack_layers(self.net)

    def layer_sizes(self):
        return mlp.layer_sizes(self.n_in, self.cfg.hidden, self.cfg.depth, self.cfg.n_out)

    @property
    def float_count(self) -> int:
        return mlp.parameter_count(self.n_in, self.cfg.hidden, self.cfg.depth, self.cfg.n_out)

    @property
    def cosine_share(self) -> float:
        return self.cfg.cosine_share

    def logits(self, features: list, view) -> list:
        """The network's outputs (row logits, then each band's column logits) for decoder
        features ``features`` and unit view ``view``."""
        return mlp.evaluate(self.net, list(features) + [view.x, view.y, view.z])

    def __call__(self, features: list, view) -> Marginals:
        """The row and column masses (:func:`softmax`) of a query."""
        o = self.logits(features, view)
        n = self.cfg.bins
        return Marginals(softmax(o[:n]), [softmax(o[k:k + n]) for k in range(n, len(o), n)])

    def zero_marginals(self, width: int) -> Marginals:
        """All-zero :class:`Marginals` of this sampler's shape (a loop's initial state)."""
        def hist():
            return Histogram([dr.zeros(mi.Float, width) for _ in range(self.cfg.bins)],
                             dr.zeros(mi.Float, width))
        return Marginals(hist(), [hist() for _ in range(self.cfg.bands)])

    def log_probs(self, features: list, view) -> list:
        """``log P_b`` of every bin ``b = iy N + ix``, differentiable (training)."""
        o = self.logits(features, view)
        n = self.cfg.bins
        rows = log_softmax(o[:n])
        cols = [log_softmax(o[k:k + n]) for k in range(n, len(o), n)]
        per_band = n // self.cfg.bands
        return [r + k for iy, r in enumerate(rows) for k in cols[iy // per_band]]

    # -- density and sampling --------------------------------------------------
    def bin_probability(self, hist: Marginals, ix, iy):
        """``P_b`` of bin ``(ix, iy)``."""
        cols = band_columns(hist.cols, iy)
        return (select_bin(hist.rows.mass, iy) / hist.rows.total) * \
            (select_bin(cols.mass, ix) / cols.total)

    def pick_bin(self, hist: Marginals, u):
        """The bin ``(ix, iy)`` a uniform ``u`` picks with probability ``P_b``: the row,
        then the column from ``u``'s position inside the row's share."""
        iy, rest = walk(hist.rows, u)
        ix, _ = walk(band_columns(hist.cols, iy), rest)
        return ix, iy

    def relative_density(self, hist: Marginals, light):
        """``c + (1 - c) N^2 P_b``: the density of ``light`` relative to the cosine's."""
        n, c = self.cfg.bins, self.cfg.cosine_share
        ix, iy = square_bin(mi.warp.cosine_hemisphere_to_square(light), n)
        return dr.fma((1.0 - c) * n * n, self.bin_probability(hist, ix, iy), c)

    def pdf(self, hist: Marginals, view, light):
        """Density of sampling ``light`` for ``view``: 0 unless both are above the horizon."""
        ok = (view.z > 0) & (light.z > 0)
        p = light.z * INV_PI * self.relative_density(hist, light)
        return dr.select(ok & dr.isfinite(p), p, 0.0)

    def sample(self, hist: Marginals, view, sample1, sample2):
        """A light direction for ``view`` and its density ``(light, pdf)`` (module doc)."""
        n, c = self.cfg.bins, self.cfg.cosine_share
        u = dr.clip((sample1 - c) / (1.0 - c), 0.0, 1.0) if c < 1 else 0.0 * sample1
        ix, iy = self.pick_bin(hist, u)
        point = mi.Point2f((mi.Float(ix) + sample2.x) / n, (mi.Float(iy) + sample2.y) / n)
        point = dr.select(sample1 < c, sample2, point)
        light = mi.warp.square_to_cosine_hemisphere(point)
        return light, self.pdf(hist, view, light)

    def __repr__(self):
        return (f"ImportanceSampler[MLP {self.n_in}->{self.cfg.depth}x{self.cfg.hidden}->"
                f"{self.cfg.n_out} ({self.cfg.shape}), cosine share {self.cfg.cosine_share}]")
