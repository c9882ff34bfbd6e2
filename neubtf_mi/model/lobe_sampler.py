"""The learned importance sampler: a small MLP that predicts a lobe mixture per query.

A neural BTF sampled with the cosine alone has the sample weight
``eval / pdf = pi * rho(wi)``, which varies over the light hemisphere as much as
the material's lobe does: a glossy material renders several times noisier than
a stock glossy BSDF (issue 15: 7.1e-3 against 1.4e-3 relative MSE). This module
gives the material a density that follows its own lobe.

Design (after Zeltner et al. 2024, "Real-time neural appearance models", whose
sampler is a [16, 16] MLP reading the latent and the view; NeuSample, Xu et al.
2023, compares such analytic lobes with normalising flows and histograms and
finds the lobes the best trade at equal time on a budget like ours):

* **Input**: the decoder's pyramid features at the query's parallax-shifted
  ``uv'`` and level of detail (the latent the decoder itself reads, so the
  sampler sees the same texel state, and shares its lookup position), and the
  view direction ``wo`` (x, y, z). The light direction is what is sampled, so
  it is not an input.
* **Network**: ``features + 3 -> 16 -> 16 -> 7``, ReLU (:class:`SamplerConfig`).
  It is ~1/3 of the decoder's size; its cost is measured in docs/rendering.md.
* **Output**, a mixture of three lobes on the light hemisphere (local frame, z up)::

      pdf(wi | wo) = c cos(theta_i)/pi + (1 - c) [w max(0, n . wi)/pi + (1 - w) g(wi | wo)]

  - ``c`` (:attr:`SamplerConfig.cosine_share`, fixed, not learned): a share of
    plain cosine sampling, so that no direction where the BTF is non-zero has
    zero density, and the sample weight is bounded:
    ``eval / pdf = rho cos / pdf <= pi rho / c`` (:func:`cos_over_pdf`).
    Zeltner et al. warn that a sampler chases the decoder's spikes outside the
    data; this floor is the coverage that keeps those directions sampled.
  - ``w = sigmoid(o_0)``: the share of a cosine lobe around a *tilted normal*
    ``n = normalize(t_x, t_y, 1)``, ``t = max_tilt * (tanh(o_5), tanh(o_6))``
    (Zeltner et al.'s diffuse lobe). A relief's texel on a slope is lit like a
    Lambertian facet of that slope, shadowed from the other side: its BTF at
    fixed ``uv`` is ``~ max(0, n . wi) / cos(theta_i)``, which cosine sampling
    weights by ``pi rho``, unbounded at grazing light, and the tilted lobe
    follows. Its directions below the horizon are invalid samples (pdf 0,
    weight 0); ``n . wi`` is bounded, so the density needs no care. A diffuse,
    flat texel puts ``w`` near 1 and the tilt near 0.
  - ``g``: one GGX lobe of reflected directions, anisotropic (``alpha_x, alpha_y``
    in ``[alpha_min, alpha_max]`` by sigmoids of ``o_1, o_2``) with a *slope
    offset* ``(o_x, o_y)`` (``max_offset * tanh(o_3), tanh(o_4)``): the lobe's
    microfacet slopes are centred on ``(o_x, o_y)`` instead of 0, so the lobe
    need not be centred on the mirror direction (a tilted mean normal, an
    off-specular peak, the shift of a relief's highlight).
  - Samplers trained before the tilted lobe (5 outputs, ``tilt=False`` in
    their file) read with ``n = (0, 0, 1)``: the tilted lobe is the cosine, and
    they sample exactly as they did. The tilt was added because the first
    design (no tilt) gained nothing on the shipped ``bumps`` although a perfect
    sampler would gain ~7x there (``benchmarks/bench_sampling.py --oracle``);
    with it, 1.6x (docs/rendering.md).

Sampling the GGX lobe: slopes ``s = (alpha_x r cos phi, alpha_y r sin phi) + o``
with ``r = sqrt(u / (1 - u))``, ``phi = 2 pi v`` (the unit GGX slope
distribution ``P22(x, y) = 1 / (pi (1 + x^2 + y^2)^2)``, stretched and shifted),
microfacet normal ``m = normalize(-s_x, -s_y, 1)`` and the reflection
``wi = 2 (wo . m) m - wo``. Reflections below the horizon are invalid samples
(pdf 0, weight 0), as for Mitsuba's rough conductors; the density of a valid
``wi`` uses the half vector ``h = (wo + wi) / |wo + wi|``::

    p_m(h) = P22(s(h)) / h_z^3 = h_z / (pi a_x a_y q^2),
    q      = h_z^2 + ((h_x + o_x h_z) / a_x)^2 + ((h_y + o_y h_z) / a_y)^2
    g(wi)  = p_m(h) / (4 wo . h) = h_z / (2 pi a_x a_y q^2 |wo + wi|)

using ``wo . h = |wo + wi| / 2`` for unit vectors. Written in ``h`` (not in the
slopes ``-h_xy / h_z``), nothing divides by ``h_z``: ``q`` is a positive
definite quadratic form of the unit vector ``h`` (bounded below for bounded
``alpha`` and offset), and ``|wo + wi| > 0`` whenever both are above the
horizon. The density integrates to 1 over the sphere; the share that lands
below the horizon is lost (invalid samples), so the upper-hemisphere density
integrates to at most 1 (tests/test_sampler.py checks both with Mitsuba's
chi^2 test).

Training (``neubtf train-sampler``, :mod:`neubtf_mi.train.sampler_fit`): with
the BTF frozen, the Monte Carlo forward-KL estimator of Müller et al. 2019.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import drjit as dr
import mitsuba as mi
import numpy as np

from .config import from_fields
from .sampler_mlp import SamplerMLP, check_common, config_error

INV_PI = 1.0 / math.pi
#: MLP outputs: w logit, alpha_x, alpha_y (pre-sigmoid), offset x, y (pre-tanh),
#: and with ``SamplerConfig.tilt`` the tilted normal's slopes x, y (pre-tanh).
N_OUT_UNTILTED = 5
N_OUT_TILTED = 7
#: Largest first uniform variate used for the GGX radius ``sqrt(u / (1 - u))``:
#: the radius stays finite (4096) instead of infinite at ``u = 1 - 2^-24``.
U_MAX = 1.0 - 2.0 ** -24
#: The kind name in a weights file's sampler header (files without one are lobes).
KIND = "lobes"


@dataclass(frozen=True)
class SamplerConfig:
    """Sizes and constants of a :class:`LobeSampler` (see module doc).

    hidden, depth
        width and number of hidden layers of the MLP (Zeltner et al.: 16, 2).
    cosine_share
        ``c``: the fixed share of plain cosine sampling, in (0, 1]. Bounds the
        sample weight by ``pi rho / c``.
    alpha_min, alpha_max
        range of the GGX lobe's roughness (``alpha_min`` bounds the lobe's peak
        density, ``alpha_max`` keeps the lobe a lobe).
    max_offset
        largest slope offset of the GGX lobe's centre (1 = 45 degrees of tilt).
    tilt
        the cosine lobe is around a learned, tilted normal (7 outputs); False:
        around the geometric normal (5 outputs, the files before the tilt).
    max_tilt
        largest slope of the tilted normal (1 = 45 degrees).
    seed
        seed of the initial weights.
    kind
        ``"lobes"`` (:mod:`neubtf_mi.model.samplers` tells the sampler kinds apart).
    """

    hidden: int = 16
    depth: int = 2
    cosine_share: float = 0.1
    alpha_min: float = 0.02
    alpha_max: float = 1.0
    max_offset: float = 1.0
    tilt: bool = True
    max_tilt: float = 1.5
    seed: int = 0
    kind: str = KIND

    def __post_init__(self):
        check_common(self, KIND)

        def bad(name, why):
            raise config_error(self, name, why)
        if not (math.isfinite(self.alpha_min) and 0 < self.alpha_min):
            bad("alpha_min", "must be a positive number")
        if not (math.isfinite(self.alpha_max) and self.alpha_min < self.alpha_max <= 4):
            bad("alpha_max", f"must be in ({self.alpha_min}, 4]")
        if not (math.isfinite(self.max_offset) and 0 <= self.max_offset <= 4):
            bad("max_offset", "must be in [0, 4]")
        if not isinstance(self.tilt, bool):
            bad("tilt", "must be true or false")
        if not (math.isfinite(self.max_tilt) and 0 <= self.max_tilt <= 4):
            bad("max_tilt", "must be in [0, 4]")

    @property
    def n_out(self) -> int:
        return N_OUT_TILTED if self.tilt else N_OUT_UNTILTED

    @property
    def shape(self) -> str:
        """The density's shape, in words (``neubtf info``)."""
        return "tilted cosine + GGX" if self.tilt else "cosine + GGX"

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "SamplerConfig":
        if "tilt" not in d:           # written before the tilted lobe: 5 outputs
            d = {**d, "tilt": False}
        return from_fields(cls, d, "sampler configuration")


@dataclass
class Lobes:
    """The mixture's parameters per query (Dr.Jit Floats): see module doc."""
    plain: float           # c: the fixed share of the plain cosine
    tilt_weight: object    # (1 - c) w: the share of the tilted cosine lobe
    ax: object
    ay: object
    ox: object
    oy: object
    normal: object         # the tilted lobe's unit normal (Vector3f)


class LobeSampler(SamplerMLP):
    """The sampler MLP of a material whose decoder hands it ``n_features`` features."""

    @classmethod
    def create(cls, cfg: SamplerConfig, n_features: int) -> "LobeSampler":
        """Freshly initialised (:meth:`SamplerMLP.initial`): every query starts at the output
        biases (w = 1/2, alpha = 0.3, no offset or tilt)."""
        t = (0.3 - cfg.alpha_min) / (cfg.alpha_max - cfg.alpha_min)
        a0 = math.log(t / (1 - t)) if 0 < t < 1 else 0.0
        bias = np.zeros(cfg.n_out, np.float32)
        bias[1:3] = a0
        return cls(cfg, n_features).initial(bias)

    def __call__(self, features: list, view) -> Lobes:
        """The lobes for decoder features ``features`` and unit view ``view``."""
        o = self.outputs(features, view)
        c, lo, hi, k = (self.cfg.cosine_share, self.cfg.alpha_min, self.cfg.alpha_max,
                        self.cfg.max_offset)
        sig = lambda x: dr.rcp(1.0 + dr.exp(-x))
        if self.cfg.tilt:
            t = self.cfg.max_tilt
            normal = dr.normalize(mi.Vector3f(t * dr.tanh(o[5]), t * dr.tanh(o[6]), 1.0))
        else:
            normal = mi.Vector3f(0.0, 0.0, 1.0)
        return Lobes(plain=c, tilt_weight=(1.0 - c) * sig(o[0]),
                     ax=dr.fma(hi - lo, sig(o[1]), lo), ay=dr.fma(hi - lo, sig(o[2]), lo),
                     ox=k * dr.tanh(o[3]), oy=k * dr.tanh(o[4]), normal=normal)

    # The sampler interface the BSDF and the training use (module functions below).
    def pdf(self, lobes: Lobes, view, light):
        return pdf(lobes, view, light)

    def sample(self, lobes: Lobes, view, sample1, sample2):
        return sample(lobes, view, sample1, sample2)

    def __repr__(self):
        return (f"LobeSampler[MLP {self.n_in}->{self.cfg.depth}x{self.cfg.hidden}->"
                f"{self.cfg.n_out}, cosine share {self.cfg.cosine_share}"
                f"{', tilted' if self.cfg.tilt else ''}]")


def lobes_at(model, uv, view, lod, active=True, parallax: bool = True, features=None) -> Lobes:
    """The lobes of ``model.sampler`` at a query ``(uv, view, lod)`` (view unit, z > 0).

    Reads the decoder's features at the same ``uv'`` as the decoder does for
    this view (:meth:`NeuralBTF.lookup`), or takes them as ``features``.
    """
    if features is None:
        features = model.lookup(mi.Point2f(uv), view, lod, active, parallax)
    return model.sampler(features, view)


# -- the mixture's density and sampling (pure Dr.Jit, differentiable in the lobes) --

def ggx_pdf(lobes: Lobes, view, light):
    """Density ``g`` of the GGX lobe's reflected directions (module doc); valid for
    ``view.z > 0`` and ``light.z > 0`` (callers select on it)."""
    H = view + light
    inv_len = dr.rsqrt(dr.maximum(dr.squared_norm(H), 1e-30))   # |H| > 0 for valid pairs
    h = H * inv_len
    tx = dr.fma(lobes.ox, h.z, h.x) / lobes.ax
    ty = dr.fma(lobes.oy, h.z, h.y) / lobes.ay
    q = dr.fma(h.z, h.z, dr.fma(tx, tx, ty * ty))
    return h.z * inv_len / (2.0 * math.pi * lobes.ax * lobes.ay * dr.square(q))


def tilted_pdf(lobes: Lobes, light):
    """Density ``max(0, n . wi) / pi`` of the cosine lobe around the tilted normal ``n``
    (over the whole sphere; the part below the horizon is invalid samples)."""
    return dr.maximum(dr.dot(lobes.normal, light), 0.0) * INV_PI


def pdf(lobes: Lobes, view, light):
    """Mixture density of sampling ``light`` for ``view``: 0 unless both are above the horizon."""
    ok = (view.z > 0) & (light.z > 0)
    glossy = 1.0 - lobes.plain - lobes.tilt_weight
    p = dr.fma(lobes.plain, light.z * INV_PI,
               dr.fma(lobes.tilt_weight, tilted_pdf(lobes, light),
                      glossy * ggx_pdf(lobes, view, light)))
    return dr.select(ok & dr.isfinite(p), p, 0.0)


def sample(lobes: Lobes, view, sample1, sample2):
    """A light direction for ``view`` and its density ``(light, pdf)``.

    ``sample1`` picks the lobe (the plain cosine below ``plain``, the tilted one
    below ``plain + tilt_weight``, else GGX), ``sample2`` the direction in it.
    ``pdf`` is :func:`pdf` of the result: 0 for directions below the horizon
    (invalid samples).
    """
    cosine = mi.warp.square_to_cosine_hemisphere(sample2)
    # Frame3f(n) of n = (0, 0, 1) is the identity, so an untilted sampler's
    # tilted lobe draws exactly the plain cosine's direction.
    tilted = mi.Frame3f(lobes.normal).to_world(cosine)
    r = dr.sqrt(dr.minimum(sample2.x, U_MAX) / (1.0 - dr.minimum(sample2.x, U_MAX)))
    sin_phi, cos_phi = dr.sincos(2.0 * math.pi * sample2.y)
    sx = dr.fma(lobes.ax * r, cos_phi, lobes.ox)
    sy = dr.fma(lobes.ay * r, sin_phi, lobes.oy)
    m = dr.normalize(mi.Vector3f(-sx, -sy, 1.0))
    glossy = dr.fma(2.0 * dr.dot(view, m), m, -view)
    light = dr.select(sample1 < lobes.plain + lobes.tilt_weight, tilted, glossy)
    light = dr.normalize(dr.select(sample1 < lobes.plain, cosine, light))
    # A non-finite view (a NaN input) reflects to NaN: hand back a finite
    # direction; its pdf is 0 (the view is not above the horizon).
    light = dr.select(dr.isfinite(dr.squared_norm(light)), light, mi.Vector3f(0, 0, 1))
    return light, pdf(lobes, view, light)


def cos_over_pdf(cos_light, pdf_value, cosine_share: float):
    """``cos(theta_i) / pdf``, bounded by ``pi / c`` and 0 where ``pdf`` is 0.

    The mixture's density is at least ``c cos / pi``, so the ratio is at most
    ``pi / c`` wherever the sample is valid; the clamp only absorbs rounding.
    The sample weight ``eval / pdf`` is ``rho * cos_over_pdf``: no division by
    a vanishing density.
    """
    ok = (pdf_value > 0) & (cos_light > 0)
    ratio = cos_light / dr.select(ok, pdf_value, 1.0)
    return dr.select(ok, dr.minimum(ratio, math.pi / cosine_share), 0.0)
