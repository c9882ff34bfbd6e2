"""Known answers that isolate the decoder: patches whose exact BTF is one BSDF per facet.

* ``flat-*``: a flat patch of one constant albedo (no relief, so no parallax, shadows or
  interreflections): every texel holds the same BRDF, the base BSDF itself, and its
  data carry almost no Monte Carlo noise;
* ``facets-*``: a triangle wave along x (planar facets tilted by +-:data:`FACET_DEGREES`,
  :data:`FACET_PERIOD` texels a period), without shadows or interreflections: seen
  along the normal each texel's BTF is the base BSDF in its facet's frame; an oblique
  view also sees the neighbouring texels' facets (parallax and masking), so the offset
  network has to be right too;
* ``facets-*-shadows``: the same facets with their cast shadows;
* ``facets-*-no-parallax``: the same facets rendered without parallax (the generator's
  ``parallax`` off: each texel shades the point below it, a flat plane with the facets'
  normals): at every view each texel's BTF is exactly the base BSDF in its facet's frame
  (:func:`analytic_btf`), black where the view is below the facet's horizon.

Each is generated with the generator's defaults (:data:`SPP` samples per texel, one
level, :data:`SEED`); :func:`fit_table` holds a trained network against the exact BTF
of its own training pairs (:func:`neubtf_mi.evaluate.oracle.training_fit`: the same
pairs rendered again at 256 samples per texel) per band of light elevation
(:data:`BANDS`). ``benchmarks/known_answers.py`` is the command; docs/fidelity.md,
"Known answers", the table.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

#: Bands of light elevation (degrees from the normal) of the table.
BANDS = ((0, 30), (30, 45), (45, 60), (60, 80))
RESOLUTION = 64
SPP = 8
SEED = 3
ALBEDO = 0.5
FACET_DEGREES = 20.0
FACET_PERIOD = 16


@dataclass(frozen=True)
class KnownAnswer:
    """A known-answer patch: its relief (``flat`` or ``facets``), base BSDF, roughness,
    whether the facets cast shadows and whether the relief is seen with parallax."""
    name: str
    relief: str
    bsdf: str
    roughness: float = 0.3
    shadows: bool = False
    parallax: bool = True

    def maps(self, resolution: int = RESOLUTION):
        """``(height [H, W] in [0, 1], albedo [H, W, 3], height_scale)``."""
        albedo = np.full((resolution, resolution, 3), ALBEDO, np.float32)
        if self.relief == "flat":
            return np.zeros((resolution, resolution), np.float32), albedo, 0.0
        x = (np.arange(resolution) + 0.5) / FACET_PERIOD
        tri = 1.0 - np.abs(2.0 * (x - np.floor(x)) - 1.0)         # 0 .. 1 .. 0 a period
        height = np.broadcast_to(tri, (resolution, resolution)).astype(np.float32)
        # Slope of the triangle: 2 height_scale per half period (patch widths).
        half = FACET_PERIOD / 2 / resolution
        return height, albedo, math.tan(math.radians(FACET_DEGREES)) * half


KNOWN_ANSWERS = (
    KnownAnswer("flat-plastic-0.2", "flat", "roughplastic", 0.2),
    KnownAnswer("flat-plastic-0.1", "flat", "roughplastic", 0.1),
    KnownAnswer("flat-conductor-0.25", "flat", "roughconductor", 0.25),
    KnownAnswer("facets-diffuse", "facets", "diffuse"),
    KnownAnswer("facets-plastic-0.2", "facets", "roughplastic", 0.2),
    KnownAnswer("facets-plastic-0.2-shadows", "facets", "roughplastic", 0.2, shadows=True),
    KnownAnswer("facets-plastic-0.2-no-parallax", "facets", "roughplastic", 0.2,
                parallax=False),
)
BY_NAME = {k.name: k for k in KNOWN_ANSWERS}


def facet_tilts(resolution: int = RESOLUTION) -> tuple[np.ndarray, np.ndarray]:
    """Per texel column of a ``facets`` answer: its facet's tilt about y in degrees
    (negative on the rising half of the wave, whose normal leans towards -x) and whether
    it is a kink's column, half facet and half flat: the mesh's vertices sit at texel
    centres (data/geometry.py), so the quad between the two centres at a crest or a
    trough is flat."""
    x = np.arange(resolution) % FACET_PERIOD
    half = FACET_PERIOD // 2
    return (np.where(x < half, -FACET_DEGREES, FACET_DEGREES),
            np.isin(x % half, (0, half - 1)))


def analytic_btf(answer: KnownAnswer, wi, wo, column, albedo: float = ALBEDO) -> np.ndarray:
    """The exact BTF ``[N]`` (its grey albedo: one channel) of ``answer`` at texel columns
    ``column`` for unit directions ``wi``, ``wo`` (``[N, 3]``, the patch frame): the base
    BSDF in the texel's facet frame times the facet's cosine (a kink's column: the mean
    of its facet and the flat), for the answers where that is the whole BTF: the flat
    ones and facets without parallax or shadows. ``albedo`` 0: a plastic's specular
    term alone. Needs a Mitsuba variant set."""
    import drjit as dr
    import mitsuba as mi

    from ..data.geometry import ALBEDO_MARKER, base_bsdf
    if answer.shadows or (answer.relief != "flat" and answer.parallax):
        raise ValueError(f"{answer.name}: its BTF is not the base BSDF in each facet's "
                         "frame (it has shadows or parallax); only the 256-spp render "
                         "is exact (oracle.exact_btf)")
    wi, wo = np.asarray(wi, np.float64), np.asarray(wo, np.float64)
    column = np.asarray(column)
    record = {k: {"type": "rgb", "value": float(albedo)} if v == ALBEDO_MARKER else v
              for k, v in base_bsdf(answer.bsdf, answer.roughness).items()}
    bsdf = mi.load_dict(record)

    def in_facet_frame(tilt_deg):
        t = np.radians(tilt_deg)
        c, s = np.cos(t), np.sin(t)
        # the rotation about y taking the facet's normal (sin t, 0, cos t) to z
        rot = lambda v: np.stack([c * v[:, 0] - s * v[:, 2], v[:, 1],
                                  s * v[:, 0] + c * v[:, 2]], 1)
        fi, fo = rot(wi), rot(wo)
        si = dr.zeros(mi.SurfaceInteraction3f, len(wi))
        si.sh_frame = mi.Frame3f(mi.Vector3f(0, 0, 1))
        si.wi = mi.Vector3f(*fo.T)
        f = np.asarray(bsdf.eval(mi.BSDFContext(), si, mi.Vector3f(*fi.T)).numpy())[0]
        return f * ((fi[:, 2] > 0) & (fo[:, 2] > 0))      # eval includes the cosine

    flat = in_facet_frame(np.zeros(len(wi)))
    if answer.relief == "flat":
        return flat
    tilt, kink = facet_tilts(FACET_PERIOD)
    facet = in_facet_frame(tilt[column % FACET_PERIOD])
    return np.where(kink[column % FACET_PERIOD], 0.5 * (facet + flat), facet)


def generate_known_answer(answer: KnownAnswer, out, resolution: int = RESOLUTION,
                          spp: int = SPP, progress: bool = False, **changes) -> Path:
    """The dataset of ``answer`` under ``out`` (the generator's defaults, one level);
    ``changes``: other generator options (e.g. ``directions``)."""
    from ..data.generate import generate
    height, albedo, scale = answer.maps(resolution)
    relief = answer.relief != "flat"
    return generate(height, albedo, out, height_scale=scale, bsdf=answer.bsdf,
                    roughness=answer.roughness, resolution=resolution, lods=1, spp=spp,
                    seed=SEED, parallax=relief and answer.parallax, shadows=answer.shadows,
                    interreflections=0, progress=progress,
                    meta={"material": answer.name, "producer": {"known_answer": answer.name}},
                    **changes)


def fit_table(weights, data, images: int = 24, bands=BANDS) -> list[dict]:
    """The network of ``weights`` against the exact BTF of ``images`` of its training
    images (:func:`~neubtf_mi.evaluate.oracle.training_fit`), per band of light
    elevation: ``model`` (relative RMSE), ``target`` (the targets' own noise), ``ratio``."""
    from .oracle import training_fit
    return training_fit(weights, data, images=images, bands=bands, split="train",
                        by="light")
