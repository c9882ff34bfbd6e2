"""Helpers to call a BSDF directly on arrays of directions."""

import drjit as dr
import mitsuba as mi
import numpy as np

from neubtf_mi.render.bsdf import in_memory

from conftest import pt2, vec3


def make_bsdf(model, **params):
    return mi.load_dict({"type": "neubtf", "weights": in_memory(model), **params})


def interaction(uv, view):
    """A SurfaceInteraction with ``si.wi = view`` (the camera side), local frame = world."""
    uv = np.asarray(uv, np.float32)
    si = dr.zeros(mi.SurfaceInteraction3f, len(uv))
    si.uv = pt2(uv)
    si.wi = vec3(view)
    si.sh_frame = mi.Frame3f(mi.Normal3f(0, 0, 1))
    si.n = mi.Normal3f(0, 0, 1)
    return si
