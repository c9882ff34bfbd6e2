"""Renders of a flat Lambertian plane to fit a fresh material to: the known answer of
``fit_images`` (tests/test_fit_images.py; tests/test_integrators.py renders the fit).

A fresh material fitted to these images of a plane of albedo ``ALBEDO`` renders
them again, with ``rho = ALBEDO / pi`` where they see it.
"""

from __future__ import annotations

import math

import mitsuba as mi
import numpy as np

from neubtf_mi.model import NeuralBTF, poster_config
from neubtf_mi.render.bsdf import in_memory
from neubtf_mi.render.fit_images import Target

ALBEDO = (0.5, 0.3, 0.2)
RES = 16
#: (camera position, light's polar angle): two views, two lights
VIEWS = (((0.4, -0.6, 2.2), 0.6), ((-0.8, 0.3, 2.0), 0.3))
LAMBERT = {"type": "diffuse", "reflectance": {"type": "rgb", "value": list(ALBEDO)}}


def light_direction(theta):
    return [-math.sin(theta), 0.0, -math.cos(theta)]


def scene_dict(bsdf, origin, theta, res=RES):
    return {"type": "scene", "integrator": {"type": "prb", "max_depth": 2},
            "sensor": {"type": "perspective", "fov": 30,
                       "to_world": mi.ScalarTransform4f().look_at(origin=list(origin),
                                                                  target=[0, 0, 0],
                                                                  up=[0, 1, 0]),
                       "film": {"type": "hdrfilm", "width": res, "height": res,
                                "rfilter": {"type": "box"}, "pixel_format": "rgb"}},
            "plane": {"type": "rectangle", "bsdf": bsdf},
            "sun": {"type": "directional", "irradiance": {"type": "rgb", "value": 2.0},
                    "direction": light_direction(theta)}}


def fresh(seed=1):
    return NeuralBTF.create(poster_config(3, resolution=8, hidden=16, parallax=False,
                                          seed=seed))


def lambert_image(origin, theta, spp=256, seed=0):
    return np.array(mi.render(mi.load_dict(scene_dict(LAMBERT, origin, theta)), spp=spp,
                              seed=seed))


def targets_for(model):
    return [Target(mi.load_dict(scene_dict({"type": "neubtf", "weights": in_memory(model)},
                                           o, t)),
                   lambert_image(o, t), name=f"view{i}")
            for i, (o, t) in enumerate(VIEWS)]
