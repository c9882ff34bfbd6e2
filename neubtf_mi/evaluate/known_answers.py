"""Known answers that isolate the decoder: patches whose exact BTF is one BSDF per facet.

* ``flat-*``: a flat patch of one constant albedo (no relief, so no parallax, shadows or
  interreflections): every texel holds the same BRDF, the base BSDF itself, and its
  data carry almost no Monte Carlo noise;
* ``facets-*``: a triangle wave along x (planar facets tilted by +-:data:`FACET_DEGREES`,
  :data:`FACET_PERIOD` texels a period), without shadows or interreflections: each
  texel's BTF is the base BSDF in its facet's frame;
* ``facets-*-shadows``: the same facets with their cast shadows.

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
    """A known-answer patch: its relief (``flat`` or ``facets``), base BSDF, roughness
    and whether the facets cast shadows."""
    name: str
    relief: str
    bsdf: str
    roughness: float = 0.3
    shadows: bool = False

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
)
BY_NAME = {k.name: k for k in KNOWN_ANSWERS}


def generate_known_answer(answer: KnownAnswer, out, resolution: int = RESOLUTION,
                          spp: int = SPP, progress: bool = False, **changes) -> Path:
    """The dataset of ``answer`` under ``out`` (the generator's defaults, one level);
    ``changes``: other generator options (e.g. ``directions``)."""
    from ..data.generate import generate
    height, albedo, scale = answer.maps(resolution)
    relief = answer.relief != "flat"
    return generate(height, albedo, out, height_scale=scale, bsdf=answer.bsdf,
                    roughness=answer.roughness, resolution=resolution, lods=1, spp=spp,
                    seed=SEED, parallax=relief, shadows=answer.shadows,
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
