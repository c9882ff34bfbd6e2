"""Which emitters next-event estimation samples: all but the uniform environments.

Mitsuba's ``path`` picks an emitter for every emitter sample (by the emitters'
``sampling_weight``), the constant environment included, and combines the
sample with the BSDF's by MIS. A uniform environment's emitter sample is a
direction uniform on the whole sphere: half of them lie below the surface, and
the rest follow neither the light (which is the same everywhere) nor the BSDF.
MIS compensation (Karlík et al. 2019, "MIS compensation: optimizing sampling
techniques in multiple importance sampling", ACM TOG 38(6)) gives an emitter
sampling density proportional to ``max(0, L(w) - mean L)`` when it is combined
with BSDF sampling: for a uniform environment that is 0 everywhere, so its light
is left to BSDF sampling alone, and the emitter samples go to the other emitters.

Under a constant environment the learned BSDF sampler gains more over the
cosine this way than under ``path``'s MIS with the environment's samples, a scene
lit by the environment alone needs one BSDF evaluation per bounce, not two, and no
shadow ray, and under an environment and a sun every emitter sample goes to the
sun (the numbers: docs/rendering.md, "Uniform environments").

A *uniform environment* is an infinite emitter that is neither a delta
(``directional``) nor spatially varying (``envmap``): Mitsuba's ``constant``.
The selection here is otherwise Mitsuba's: each remaining emitter with
probability ``sampling_weight / sum``.
"""

from __future__ import annotations

import drjit as dr
import mitsuba as mi


def uniform_environment(flags):
    """Whether emitter flags ``flags`` (UInt32 or int) name a uniform environment."""
    return (mi.has_flag(flags, mi.EmitterFlags.Infinite)
            & ~mi.has_flag(flags, mi.EmitterFlags.SpatiallyVarying)
            & ~mi.has_flag(flags, mi.EmitterFlags.Delta))


def emitter_weights(scene) -> list:
    """``(emitter, is a uniform environment, sampling_weight)`` per emitter of ``scene``."""
    return [(e, bool(uniform_environment(e.flags())), float(e.sampling_weight()))
            for e in scene.emitters()]


class EmitterChoice:
    """The emitters of ``scene`` that next-event estimation samples, and their probabilities.

    ``sample_direction`` and ``pdf_direction`` are those of ``mi.Scene``, with
    (``skip_uniform``) every uniform environment's probability set to 0: a BSDF
    sample that reaches one has MIS weight 1.
    """

    def __init__(self, scene, skip_uniform: bool = True):
        self.skip_uniform = bool(skip_uniform)
        weights = [0.0 if self.skip_uniform and uniform else w
                   for _, uniform, w in emitter_weights(scene)]
        self.total = sum(weights)
        self.emitters = scene.emitters_dr()
        self.distribution = mi.DiscreteDistribution(weights) if self.total > 0 else None

    @property
    def empty(self) -> bool:
        """No emitter to sample (none, or only uniform environments)."""
        return self.distribution is None

    def sample_direction(self, scene, si, sample, active):
        """``(ds, weight)`` as ``scene.sample_emitter_direction(si, sample, True, active)``:
        ``weight`` is the emitted radiance over the direction's density (selection included),
        0 where the direction is occluded."""
        if self.empty:
            return dr.zeros(mi.DirectionSample3f), dr.zeros(mi.Spectrum)
        index, reused, pmf = self.distribution.sample_reuse_pmf(sample.x, active)
        emitter = dr.gather(mi.EmitterPtr, self.emitters, index, active)
        ds, weight = emitter.sample_direction(si, mi.Point2f(reused, sample.y), active)
        ds.pdf *= pmf
        weight = dr.select(pmf > 0, weight / pmf, 0.0)
        active &= ds.pdf != 0.0
        occluded = scene.ray_test(si.spawn_ray_to(ds.p), active)
        weight = dr.select(occluded, 0.0, weight)
        ds.pdf = dr.select(occluded, 0.0, ds.pdf)
        return ds, weight

    def pdf_direction(self, ref, ds, active):
        """Density of emitter sampling reaching ``ds`` from ``ref`` (as
        ``scene.pdf_emitter_direction``): 0 on a uniform environment."""
        if self.empty:
            return dr.zeros(mi.Float, dr.width(ds.pdf))
        emitter = ds.emitter
        pmf = emitter.sampling_weight() / self.total
        if self.skip_uniform:
            pmf = dr.select(uniform_environment(emitter.flags()), 0.0, pmf)
        return dr.select(pmf > 0, emitter.pdf_direction(ref, ds, active) * pmf, 0.0)


#: Mitsuba's integrators whose emitter samples meet BSDF samples by MIS (class names:
#: ``class_name()`` for C++ plugins, the Python class's name for Python ones).
MIS_INTEGRATORS = ("PathIntegrator", "VolumetricPathIntegrator", "VolpathMisIntegratorImpl",
                   "DirectIntegrator", "PRBIntegrator", "PRBVolpathIntegrator",
                   "DirectProjectiveIntegrator", "PathProjectiveIntegrator")


def stock_estimator_note(scene) -> str | None:
    """What the scene's integrator spends on a uniform environment beside other emitters.

    Mitsuba's integrators pick each emitter sample's emitter by ``sampling_weight``,
    so beside a lamp of the same weight half of them go to a constant environment,
    as directions uniform on the sphere, where BSDF sampling alone does better (the
    module doc). ``neubtf_path`` (``uniform_env="bsdf"``), or ``sampling_weight`` 0
    on the environment, sends them all to the other emitters, which lowers the error
    several-fold (docs/rendering.md, "Uniform environments").

    Returns the note, or ``None``: for an integrator not in :data:`MIS_INTEGRATORS`
    (``neubtf_path`` included), without a uniform environment of positive weight, or
    without another emitter of positive weight (a scene lit by the environment alone:
    Mitsuba refuses weight 0 there, and what ``neubtf_path`` gains depends on the
    BSDF's sampler).
    """
    integrator = scene.integrator()
    kind = integrator.class_name()
    if kind in ("SamplingIntegrator", "ADIntegrator"):
        kind = type(integrator).__name__   # a Python plugin
    if kind not in MIS_INTEGRATORS:
        return None
    weights = emitter_weights(scene)
    uniform = sum(w for _, is_uniform, w in weights if is_uniform and w > 0)
    other = sum(w for _, is_uniform, w in weights if not is_uniform and w > 0)
    if uniform == 0 or other == 0:
        return None
    names = ", ".join(repr(e.id()) for e, is_uniform, w in weights
                      if is_uniform and w > 0 and e.id())
    return (f"{kind} gives {uniform / (uniform + other):.0%} of its emitter samples to a "
            f"constant environment{f' ({names})' if names else ''}, as directions "
            f"uniform on the sphere. The 'neubtf_path' integrator, or "
            f"<float name=\"sampling_weight\" value=\"0\"/> on the constant emitter, "
            f"sends them all to the other emitters (docs/rendering.md, \"Uniform "
            f"environments\": 4.9-8.5x lower error where the share was 50%).")
