"""Both transport directions on one scene: ``ptracer`` against ``path``.

A material is right under light tracing when Mitsuba's light tracer
(``ptracer``, which calls the BSDF with ``TransportMode.Importance``) and its
path tracer (``path``, ``TransportMode.Radiance``) render the same image. This
module holds the scene and the comparison that ``tests/test_transport.py``
uses:

* :func:`lit_plane`: a textured plane seen obliquely, lit by a point light from
  another side (so parallax, masking and cast shadows differ between the two
  directions: a non-reciprocal BTF and the wrong mode give a different image),
  direct light only (``max_depth`` 2), box pixel filter (the light tracer
  splats through the filter: a box keeps the two estimators' pixels alike).
* :func:`block_means` and :func:`compare`: the images are compared on the
  means of ``block`` × ``block``-pixel blocks, which averages away most of the
  light tracer's per-pixel noise but keeps texture-scale structure.

``material`` is a BSDF dict for ``mi.load_dict`` (:data:`DIFFUSE` as the
control, or :func:`neubtf_material`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mitsuba as mi
import numpy as np

#: The integrator of each transport mode: the light tracer calls the BSDF with
#: ``TransportMode.Importance``, the path tracer with ``Radiance``.
IMPORTANCE, RADIANCE = "ptracer", "path"

#: The emitters :func:`lit_plane` can use.
LIGHTS = ("spot", "point")

#: A stock Lambertian material: the control, for which both modes are right.
DIFFUSE = {"type": "diffuse", "reflectance": {"type": "rgb", "value": [0.5, 0.5, 0.5]}}


def neubtf_material(weights: str, tiles: float = 1.0, **params) -> dict:
    """A ``neubtf`` BSDF dict, the material tiled ``tiles`` × ``tiles`` on the plane.

    One tile by default: at 64² a tile spans the image, so the 8-pixel blocks
    of :func:`compare` resolve the texture (with 4 tiles they average the
    bumps' shadows away and hide a mode mix-up: 0.10 instead of 0.36).
    """
    return {"type": "neubtf", "weights": weights,
            "to_uv": mi.ScalarTransform4f().scale([tiles, tiles, 1.0]), **params}


def lit_plane(material: dict, integrator, res: int = 64, max_depth: int = 2,
              view_deg: float = 20.0, light_deg: float = 65.0, light_dist: float = 1.6,
              cutoff_deg: float = 50.0, intensity: float = 2.5,
              light: str = "spot") -> "mi.Scene":
    """The unit plane ``[-1, 1]²`` (normal +z) in ``material``, filling a ``res``² view.

    ``integrator``: a plugin name (given ``max_depth``) or a full dict.

    The camera is 3 units away, ``view_deg`` off the normal (toward -y); a spot
    light ``light_dist`` away, ``light_deg`` off the normal toward +x (a quarter
    turn away in azimuth), aims at the centre. Near-normal view and grazing
    light: long cast shadows and little parallax one way round, no shadows and
    strong parallax the other, so a mode mix-up changes the image a lot
    (docs/rendering.md, "Light tracing"). A spot rather than an isotropic point
    light: the light tracer's paths then mostly land in view (many more than from
    a point light), which is what keeps its noise low; ``light="point"``
    is the isotropic point light at the same place.
    """
    if res < 8:
        raise ValueError(f"lit_plane: res must be >= 8, got {res}")
    if light not in LIGHTS:
        raise ValueError(f"lit_plane: light must be one of {LIGHTS}, got {light!r}")
    if not 0 <= view_deg < 90 or not 0 <= light_deg < 90:
        raise ValueError(f"lit_plane: view_deg and light_deg must be in [0, 90), "
                         f"got {view_deg} and {light_deg}")
    v, l = math.radians(view_deg), math.radians(light_deg)
    cam = [0.0, -3.0 * math.sin(v), 3.0 * math.cos(v)]
    where = [light_dist * math.sin(l), 0.0, light_dist * math.cos(l)]
    emitter = {"type": light, "intensity": {"type": "rgb", "value": [intensity] * 3}}
    if light == "spot":
        emitter.update(cutoff_angle=cutoff_deg, beam_width=0.75 * cutoff_deg,
                       to_world=mi.ScalarTransform4f().look_at(origin=where, target=[0, 0, 0],
                                                               up=[0, 0, 1]))
    else:
        emitter["position"] = where
    return mi.load_dict({
        "type": "scene",
        "integrator": (integrator if isinstance(integrator, dict)
                       else {"type": integrator, "max_depth": max_depth}),
        "sensor": {
            "type": "perspective", "fov": 30.0,
            "to_world": mi.ScalarTransform4f().look_at(origin=cam, target=[0, 0, 0],
                                                       up=[0, 0, 1]),
            "sampler": {"type": "independent"},
            "film": {"type": "hdrfilm", "width": res, "height": res,
                     "rfilter": {"type": "box"}, "pixel_format": "rgb"},
        },
        "plane": {"type": "rectangle", "bsdf": material},
        "light": emitter,
    })


def block_means(image, block: int = 8) -> np.ndarray:
    """``image`` [h, w, c] -> the means of its ``block`` × ``block`` blocks [h/b, w/b, c]."""
    a = np.asarray(image, np.float64)
    h, w = a.shape[:2]
    if h % block or w % block:
        raise ValueError(f"block_means: image {h}×{w} is not a multiple of block {block}")
    return a.reshape(h // block, block, w // block, block, -1).mean(axis=(1, 3))


@dataclass(frozen=True)
class Comparison:
    """``test`` against ``reference``: ratio of means and relative block difference."""
    mean_ratio: float          # mean(test) / mean(reference)
    block_diff: float          # mean |test_b - ref_b| / mean(ref_b) over blocks and channels

    def __str__(self):
        return f"mean ratio {self.mean_ratio:.3f}, block difference {self.block_diff:.3f}"


def compare(test, reference, block: int = 8) -> Comparison:
    t, r = block_means(test, block), block_means(reference, block)
    scale = r.mean()
    if not scale > 0:
        raise ValueError("compare: the reference image is black")
    return Comparison(float(t.mean() / scale), float(np.abs(t - r).mean() / scale))


#: The acceptance bounds: means within 3 %, block difference within
#: 2× the diffuse control's in the same scene or 0.02, whichever is larger.
MEAN_TOLERANCE, CONTROL_FACTOR, BLOCK_FLOOR = 0.03, 2.0, 0.02


def block_bound(control: Comparison) -> float:
    """The largest block difference that counts as agreement, given the control's."""
    return max(CONTROL_FACTOR * control.block_diff, BLOCK_FLOOR)


def agrees(result: Comparison, control: Comparison) -> bool:
    """Whether ``result`` meets the bounds above (``control``: the diffuse run)."""
    return (abs(result.mean_ratio - 1.0) <= MEAN_TOLERANCE
            and result.block_diff <= block_bound(control))


def render_pair(material: dict, spp_ptracer: int, spp_path: int, res: int = 64,
                seed: int = 0, **scene):
    """``(ptracer image, path image)`` of :func:`lit_plane` in ``material`` (numpy)."""
    from ..render.driver import render
    out = []
    for integrator, spp, s in ((IMPORTANCE, spp_ptracer, seed), (RADIANCE, spp_path, seed + 1)):
        image, _ = render(lit_plane(material, integrator, res, **scene), spp=spp, seed=s)
        out.append(np.array(image))
    return tuple(out)
