"""The analytic lobe of configuration 5: a GGX microfacet term in a learned shading frame.

The decoder of configuration 5 (``ModelConfig.lobe``) outputs, besides its neural
``rho``, the parameters of one microfacet lobe per query (:data:`OUTPUTS` raw values):
a tilt ``(t_x, t_y)`` of the shading normal, a roughness logit and the Fresnel
term's logits: an RGB tint ``t``, a coat weight ``w`` and a coat's index of refraction
``eta``. The lobe is added to the neural ``rho``, so the network only has to produce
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
* ``F = t + (1 - t) w F_d(h . wi, eta)``, ``F_d`` the unpolarised Fresnel reflectance
  of a dielectric of relative index ``eta`` (Fresnel's equations, as Mitsuba 3's
  ``fresnel`` has them). A plastic's specular term is ``F_d`` exactly
  (``t = 0, w = 1``; Mitsuba's ``roughplastic``), a tinted mirror's is the constant
  ``t`` (``roughconductor`` with ``material = none``), and a metal's Schlick-like rise
  at grazing angles lies between. Schlick's ``F0 + (1 - F0) (1 - h . wi)^5`` is not a
  dielectric's: on the flat plastic known answers its error is a narrow function of the
  highlight that the neural term then has to cancel (experiments/fresnel).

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

#: Raw decoder outputs of the lobe: tilt x, y; the roughness logit; the Fresnel
#: term's tint logits R, G, B, coat weight logit and index-of-refraction logit.
OUTPUTS = 8
#: Index of the first logit among them (``ModelConfig.lobe_gain`` scales the logits).
LOGITS = 2
#: The roughness ``alpha = ALPHA_MIN + (1 - ALPHA_MIN) sigmoid(a)``.
ALPHA_MIN = 0.02
#: The coat's ``eta = 1 + ETA_SPAN sigmoid(e)``.
ETA_SPAN = 2.0
#: Initial roughness, tint, coat weight and index (a plastic's lobe): the last layer's
#: biases start at their logits (:func:`initial_biases`).
ALPHA_INIT = 0.3
TINT_INIT = 0.005
COAT_INIT = 0.95
ETA_INIT = 1.5
#: Cosines below which a direction counts as below the facet's horizon.
COS_EPS = 1e-4
#: ``rho`` is at most ``1 / KAPPA`` times the lobe's in-frame BRDF (module doc).
KAPPA = 1.0


def _logit(p: float) -> float:
    return math.log(p / (1.0 - p))


def initial_biases() -> list[float]:
    """Biases added to the lobe's outputs at initialisation: no tilt, ``ALPHA_INIT``,
    ``TINT_INIT``, ``COAT_INIT``, ``ETA_INIT``."""
    a = _logit((ALPHA_INIT - ALPHA_MIN) / (1.0 - ALPHA_MIN))
    return ([0.0, 0.0, a] + [_logit(TINT_INIT)] * 3
            + [_logit(COAT_INIT), _logit((ETA_INIT - 1.0) / ETA_SPAN)])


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


def fresnel_dielectric(cos, eta):
    """Mitsuba's ``fresnel(cos, eta)`` from outside (``0 <= cos <= 1``, ``eta > 1``): the
    mean of the s- and p-polarised reflectances of a dielectric interface."""
    # Snell: cos_t^2 = 1 - sin_i^2 / eta^2 > 0 for eta > 1 (no total internal reflection)
    cos_t = dr.sqrt(dr.maximum(1.0 - (1.0 - cos * cos) * dr.rcp(eta * eta), 0.0))
    r_s = (cos - eta * cos_t) * dr.rcp(cos + eta * cos_t)
    r_p = (eta * cos - cos_t) * dr.rcp(eta * cos + cos_t)
    return 0.5 * (r_s * r_s + r_p * r_p)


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
    eta = 1.0 + ETA_SPAN * _sigmoid(raw[7])
    coat = _sigmoid(raw[6]) * fresnel_dielectric(dr.clip(dr.dot(h, wi), 0.0, 1.0), eta)
    scale = d * g2 / (4.0 * dr.maximum(c_o, COS_EPS) * dr.maximum(wi.z, KAPPA * c_i))
    scale = dr.select(visible, scale, 0.0)
    out = []
    for logit in raw[3:6]:
        t = _sigmoid(logit)
        out.append(dr.fma(1.0 - t, coat, t) * scale)
    return out
