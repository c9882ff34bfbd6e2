"""Known answer through the whole path: data -> fit -> weights -> BSDF -> mi.render.

A textured Lambertian BTF, ``albedo(uv) cos(theta_i) / pi``, is fitted by the
model; a plane lit by a directional light of unit irradiance at 40° and seen
from straight above must then have radiance ``albedo(uv) cos(40°) / pi``, and
match the same scene rendered with Mitsuba's ``diffuse`` BSDF and the same
texture. A swapped light/view convention would give ``albedo / pi`` (23 % too
bright); a missing or doubled cosine would be off by the same factor.
"""

import math

import drjit as dr
import mitsuba as mi
import numpy as np
import pytest

from neubtf_mi.model import NeuralBTF, poster_config, weights
from neubtf_mi.train.fit import make_optimizer
from neubtf_mi.train.batches import ArrayBatches
from neubtf_mi.train.trainer import BTFFit, TrainOptions, run_steps

from helpers import random_dirs

#: Every test reads the ``fitted`` fixture, a fit of many steps.
pytestmark = pytest.mark.slow

THETA_LIGHT = math.radians(40.0)


def albedo(u, v):
    tau = 2 * math.pi
    return np.stack([0.5 + 0.3 * np.sin(tau * u), 0.4 + 0.25 * np.cos(tau * v),
                     0.3 + 0.2 * np.sin(tau * (u + v))], -1).astype(np.float32)


@pytest.fixture(scope="module")
def fitted(tmp_path_factory):
    rng = np.random.default_rng(0)
    n = 150_000
    uv = rng.random((n, 2)).astype(np.float32)
    wi, wo = random_dirs(n, 1), random_dirs(n, 2)
    rgb = albedo(uv[:, 0], uv[:, 1]) * wi[:, 2:3] / math.pi
    model = NeuralBTF.create(poster_config(4, resolution=16, parallax=False, seed=1))
    opt = make_optimizer(model, lr=3e-3)
    sampler = ArrayBatches(uv, wi, wo, 0.0, rgb, batch_size=8192, seed=0)
    history = {"loss": [], "psnr": []}
    # 300 steps at 3e-3, then 400 at 5e-4: the one training loop, on arrays.
    run_steps(BTFFit(model, sampler, TrainOptions(steps=300, lr=3e-3, schedule="constant"),
                     opt=opt), history=history)
    run_steps(BTFFit(model, sampler, TrainOptions(steps=700, lr=5e-4, schedule="constant"),
                     opt=opt), start=300, history=history)
    path = weights.save(model, tmp_path_factory.mktemp("ka") / "lambert.npz")
    return path, history["loss"]


def _scene(bsdf, integrator):
    return mi.load_dict({
        "type": "scene",
        "integrator": integrator,
        "sensor": {
            "type": "orthographic",
            "to_world": mi.ScalarTransform4f().look_at(origin=[0, 0, 5], target=[0, 0, 0],
                                                       up=[0, 1, 0]),
            "film": {"type": "hdrfilm", "width": 24, "height": 24,
                     "rfilter": {"type": "box"}, "pixel_format": "rgb"},
            "sampler": {"type": "independent", "sample_count": 16},
        },
        "plane": {"type": "rectangle", "bsdf": bsdf},
        "sun": {"type": "directional", "irradiance": {"type": "rgb", "value": 1.0},
                "direction": [-math.sin(THETA_LIGHT), 0.0, -math.cos(THETA_LIGHT)]},
    })


def _render(bsdf):
    return np.array(mi.render(_scene(bsdf, {"type": "path", "max_depth": 2})))


def test_fit_converges(fitted):
    _, history = fitted
    losses = [l for _, l in history]
    # MAE + 10 MSE of values ~0.1: 1e-3 is an error of ~1 %
    assert losses[-1] < 1e-3 and losses[-1] < losses[0] / 2


def test_rendered_plane_matches_the_analytic_radiance(fitted):
    path, _ = fitted
    img = _render({"type": "neubtf", "weights": str(path)})
    uv = np.array(mi.render(_scene({"type": "diffuse"},
                                   {"type": "aov", "aovs": "uv:uv"})))[..., :2]
    expected = albedo(uv[..., 0], uv[..., 1]) * math.cos(THETA_LIGHT) / math.pi
    rel = np.abs(img - expected) / expected
    assert np.median(rel) < 0.02 and np.mean(rel) < 0.03, (np.median(rel), np.mean(rel))
    # the mean brightness pins the convention: no extra/missing cos, no swap
    assert img.mean() / expected.mean() == pytest.approx(1.0, abs=0.02)


def test_rendered_plane_matches_mitsubas_diffuse_bsdf(fitted):
    path, _ = fitted
    res = 256
    t = (np.arange(res) + 0.5) / res
    U, V = np.meshgrid(t, t, indexing="xy")           # row index = v (bitmap rows)
    texture = mi.Bitmap(albedo(U, V))
    ref = _render({"type": "diffuse",
                   "reflectance": {"type": "bitmap", "bitmap": texture, "raw": True}})
    img = _render({"type": "neubtf", "weights": str(path)})
    rel = np.abs(img - ref) / ref
    assert np.median(rel) < 0.02 and np.mean(rel) < 0.03, (np.median(rel), np.mean(rel))
