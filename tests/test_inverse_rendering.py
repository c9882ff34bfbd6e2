"""Differentiable rendering into the material: Mitsuba's ``prb`` and ``neubtf_path``.

``prb`` differentiates the BSDF inside its symbolic loop, where the training
step's GEMM backward cannot run; Dr.Jit's own backward serves there.
``neubtf_path`` re-traces its wavefront passes with AD recording, the GEMM
backward included. This checks both against central finite differences of the
same renders; ``neubtf_path`` also split into passes under a filter wider than
a pixel, where each pass's gradient must be normalised by every pass's weights.
"""

from __future__ import annotations

import math

import drjit as dr
import mitsuba as mi
import numpy as np
import pytest

from neubtf_mi.model import NeuralBTF, mlp, poster_config
from neubtf_mi.render.bsdf import in_memory
from neubtf_mi.render.passes import passes

THETA = math.radians(35.0)


#: (integrator, reconstruction filter): prb; neubtf_path in one pass; in passes of
#: 64 paths (the 8 x 8 film: 1 spp a pass, 4 passes; the gaussian reaches past a
#: pixel). neubtf_path under a light that BSDF samples reach too (the environment).
SETUPS = {"prb": ({"type": "prb", "max_depth": 2}, "box"),
          "neubtf_path": ({"type": "neubtf_path", "max_depth": 3}, "box"),
          "neubtf_path-passes": ({"type": "neubtf_path", "max_depth": 3, "max_paths": 64},
                                 "gaussian")}


def scene(model, setup="prb"):
    integrator, rfilter = SETUPS[setup]
    return mi.load_dict({
        "type": "scene",
        "integrator": integrator,
        "sensor": {
            "type": "perspective", "fov": 40,
            "to_world": mi.ScalarTransform4f().look_at(origin=[0.4, -0.6, 2.2],
                                                       target=[0, 0, 0], up=[0, 1, 0]),
            "film": {"type": "hdrfilm", "width": 8, "height": 8,
                     "rfilter": {"type": rfilter}, "pixel_format": "rgb"},
            "sampler": {"type": "independent", "sample_count": 4},
        },
        "plane": {"type": "rectangle",
                  "bsdf": {"type": "neubtf", "weights": in_memory(model)}},
        "sun": {"type": "directional", "irradiance": {"type": "rgb", "value": 2.0},
                "direction": [-math.sin(THETA), 0.0, -math.cos(THETA)]},
        **({} if setup == "prb" else
           {"sky": {"type": "constant", "radiance": {"type": "rgb", "value": 0.3}}}),
    })


#: mi.render differentiates with a seed of its own, de-correlated from the
#: primal one: ``sample_tea_32(seed, 1)`` (mitsuba/python/util.py). Finite
#: differences must render at that seed to difference the samples the
#: gradient was computed on; at the primal seed they differ by Monte Carlo
#: noise (measured: 1 % on the strongest entries, 15 % on weaker ones).
SEED = 3
GRAD_SEED = int(mi.sample_tea_32(SEED, 1)[0])


@pytest.mark.parametrize("setup,buffer,config", [
    *(pytest.param(*case, marks=pytest.mark.slow) for case in (
        *(("prb", b, 4) for b in ("decoder.mlp", "decoder.pyramid", "offset.mlp",
                                  "offset.pyramid")),
        ("neubtf_path", "decoder.mlp", 4), ("neubtf_path", "offset.pyramid", 4),
        ("neubtf_path-passes", "decoder.mlp", 4), ("neubtf_path", "decoder.mlp", 5))),
    ("neubtf_path-passes", "decoder.pyramid", 4), ("prb", "decoder.mlp", 5)])
def test_gradient_matches_central_differences(setup, buffer, config, monkeypatch):
    # Every differentiable buffer the BSDF exposes. The offset (parallax)
    # network reaches the image only through the uv it shifts the decoder's
    # lookup to; offset_scale 0.5 (10x the default) makes that shift large
    # enough to measure. Configuration 5: its lobe (with a gain) in the gradient too.
    extra = {"lobe_gain": 4.0} if config == 5 else {}
    model = NeuralBTF.create(poster_config(config, resolution=8, hidden=16, parallax=True,
                                           seed=9, offset_scale=0.5, **extra))
    # The differences render perturbed weights without gradients: with literal
    # weights (model/mlp.py) each would compile its own kernel. Same values either
    # way (tests/test_symbolic.py); the buffer is the quick path for a sweep.
    monkeypatch.setattr(mlp, "LITERALS_IN_CALLS", False)
    sc = scene(model, setup)
    if setup == "neubtf_path-passes":
        assert len(passes(4, sc.sensors()[0], 64, "wavefront")) == 4
    params = mi.traverse(sc)
    key = next(k for k in params.keys() if k.endswith(buffer))
    w0 = np.array(params[key].numpy())

    def image(w, seed=GRAD_SEED, grad=False):
        params[key] = mi.Float(w)
        params.update()
        if grad:
            dr.enable_grad(params[key])
        return mi.render(sc, params, seed=seed, spp=4)

    def central_difference(direction, eps):
        # the step the model really takes: float16 weights (model/mlp.py on CUDA)
        # round w0 +- eps * direction to their own precision
        wp = (w0 + eps * direction).astype(w0.dtype)
        wm = (w0 - eps * direction).astype(w0.dtype)
        step = float(np.dot(wp.astype(np.float64) - wm, direction)) / (2 * np.dot(direction,
                                                                                 direction))
        with dr.suspend_grad():
            fp = float(np.sum(image(wp).numpy(), dtype=np.float64))
            fm = float(np.sum(image(wm).numpy(), dtype=np.float64))
        return (fp - fm) / (2 * step)

    img = image(w0, seed=SEED, grad=True)
    dr.backward(dr.sum(img, axis=None))
    g = np.array(dr.grad(params[key]).numpy(), np.float64)
    assert np.all(np.isfinite(g)) and np.any(g != 0)

    # Along the gradient itself the derivative is |g|: a gradient of the wrong
    # sign, size or direction (entries swapped) falls short of it or overshoots.
    norm = np.linalg.norm(g)
    step = (1e-2 if mlp.half_precision() else 1e-3) * np.linalg.norm(w0)
    along = central_difference(g / norm, step)
    assert abs(along - norm) <= 0.05 * norm, (along, norm)
    if buffer.startswith("offset"):
        return        # entry by entry, the bilinear lookup's kinks in uv dominate
    # The strongest few entries (and, of the MLP, the first layer's strongest).
    picks = list(np.argsort(-np.abs(g))[:4]) + [int(np.argsort(-np.abs(g[:200]))[0])]
    # float16 weights (model/mlp.py on CUDA): a 1 % step is lost in their rounding
    # (the differences were 10 % off with mlp.FORCE_HALF; 3 % at a 5 % step)
    rel_step, rtol = (5e-2, 0.05) if mlp.half_precision() else (1e-2, 0.01)
    for i in picks:
        unit = np.zeros_like(w0)
        unit[i] = 1.0
        fd = central_difference(unit, rel_step * max(abs(w0[i]), 0.05))
        assert abs(g[i] - fd) <= rtol * abs(fd) + 1e-4 * np.abs(g).max(), (i, g[i], fd)
