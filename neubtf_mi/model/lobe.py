"""The analytic lobe of configuration 5: a GGX microfacet term in a learned shading frame.

The decoder of configuration 5 (``ModelConfig.lobe``) outputs, besides its neural
``rho``, the parameters of one microfacet lobe per query (:data:`OUTPUTS` raw values):
a tilt ``(t_x, t_y)`` of the shading normal, a roughness logit and an RGB Fresnel
logit. The lobe is added to the neural ``rho``, so the network only has to produce
smooth parameters of a lobe, not the lobe's narrow shape itself (docs/fidelity.md,
"Known answers").

With ``n = normalize(t_x, t_y, 1)`` (the patch's normal at ``t = 0``), ``h`` the half
vector of ``wi`` and ``wo``, ``c_i = n . wi``, ``c_o = n . wo``:

* ``D(h) = alpha^2 / (pi ((n . h)^2 (alpha^2 - 1) + 1)^2)``, the GGX / Trowbridge-Reitz
  distribution (Walter et al. 2007, "Microfacet models for refraction through rough
  surfaces", eq. 33);
* ``G2 = G1(c_i) G1(c_o)``, ``G1(c) = 2 / (1 + sqrt(1 + alpha^2 (1 - c^2) / c^2))``:
  Smith's separable masking-shadowing of GGX (Walter et al. 2007, eq. 34), as
  Mitsuba 3's ``MicrofacetDistribution::G`` has it, so that the lobe is the specular
  term of Mitsuba's ``roughplastic`` and ``roughconductor`` (the generator's bases);
* ``F = F0 + (1 - F0) (1 - h . wi)^5`` (Schlick 1994).

A BTF value is ``rho * cos(theta_i)`` with the patch's ``cos(theta_i) = wi.z``
(docs/radiometry.md). A lobe in a tilted frame has the foreshortening ``c_i`` of its
facet: ``B = F D G2 / (4 c_o)``, i.e. ``rho = F D G2 / (4 c_o wi.z)``. That is unbounded
where the patch is grazed but the facet is not (``wi.z -> 0 < c_i``); the lobe divides by
``max(wi.z, KAPPA c_i)`` instead, which is exact wherever ``wi.z >= KAPPA c_i`` and keeps
``rho`` below ``1 / KAPPA`` times the in-frame BRDF ``F D G2 / (4 c_i c_o)`` (and so the
BSDF's sample weight bounded). ``KAPPA = 1``: the lobe never exceeds its in-frame BRDF
(a smaller one, exact for every light of the data on facets tilted up to 35 degrees,
fitted the facets' known answer worse: experiments/lobe). Below the facet's horizon
(``c_i`` or ``c_o <= 0``) the lobe is 0.
"""

from __future__ import annotations

import math

import drjit as dr
import mitsuba as mi

#: Raw decoder outputs of the lobe: tilt x, y; roughness logit; Fresnel logits R, G, B.
OUTPUTS = 6
#: Index of the first logit among them (``ModelConfig.lobe_gain`` scales the logits).
LOGITS = 2
#: The roughness ``alpha = ALPHA_MIN + (1 - ALPHA_MIN) sigmoid(a)``.
ALPHA_MIN = 0.02
#: Initial roughness and Fresnel reflectance (a plastic's ``F0``): the last layer's
#: biases start at their logits (:func:`initial_biases`).
ALPHA_INIT = 0.3
F0_INIT = 0.04
#: Cosines below which a direction counts as below the facet's horizon.
COS_EPS = 1e-4
#: ``rho`` is at most ``1 / KAPPA`` times the lobe's in-frame BRDF (module doc).
KAPPA = 1.0


def _logit(p: float) -> float:
    return math.log(p / (1.0 - p))


def initial_biases() -> list[float]:
    """Biases added to the lobe's outputs at initialisation: no tilt, ``ALPHA_INIT``,
    ``F0_INIT``."""
    a = _logit((ALPHA_INIT - ALPHA_MIN) / (1.0 - ALPHA_MIN))
    return [0.0, 0.0, a] + [_logit(F0_INIT)] * 3


def _sigmoid(x):
    return dr.rcp(1.0 + dr.exp(-x))


def smith_g1(cos, alpha2):
    """Smith's ``G1`` of GGX for a direction at cosine ``cos`` to the normal."""
    c2 = dr.maximum(cos * cos, COS_EPS * COS_EPS)
    return 2.0 * dr.rcp(1.0 + dr.sqrt(1.0 + alpha2 * (1.0 - c2) / c2))


def ggx(cos_h, alpha2):
    """The GGX distribution ``D`` at ``cos_h = n . h``."""
    t = dr.fma(cos_h * cos_h, alpha2 - 1.0, 1.0)
    return alpha2 / (dr.pi * t * t)


def reflectance(raw: list, wi, wo) -> list:
    """The lobe's ``rho`` (3 channels) from the decoder's :data:`OUTPUTS` raw values and
    the unit directions ``wi`` (light), ``wo`` (view) in the patch frame (module doc)."""
    tx, ty, a = raw[0], raw[1], raw[2]
    n = dr.normalize(mi.Vector3f(tx, ty, 1.0))
    alpha = ALPHA_MIN + (1.0 - ALPHA_MIN) * _sigmoid(a)
    alpha2 = alpha * alpha
    h = dr.normalize(wi + wo)          # wi.z, wo.z > 0: |wi + wo| > 0
    c_i, c_o = dr.dot(n, wi), dr.dot(n, wo)
    visible = (c_i > COS_EPS) & (c_o > COS_EPS)
    g2 = smith_g1(c_i, alpha2) * smith_g1(c_o, alpha2)
    d = ggx(dr.dot(n, h), alpha2)
    m = 1.0 - dr.clip(dr.dot(h, wi), 0.0, 1.0)
    m5 = dr.square(dr.square(m)) * m
    scale = d * g2 / (4.0 * dr.maximum(c_o, COS_EPS) * dr.maximum(wi.z, KAPPA * c_i))
    scale = dr.select(visible, scale, 0.0)
    out = []
    for logit in raw[3:6]:
        f0 = _sigmoid(logit)
        out.append(dr.fma(1.0 - f0, m5, f0) * scale)
    return out
