"""Configuration 5's analytic lobe (neubtf_mi/model/lobe.py): Mitsuba's GGX in a learned
frame, and the known answer it is for (a flat rough plastic: one BRDF at every texel)."""

from __future__ import annotations

import math
from pathlib import Path

import drjit as dr
import mitsuba as mi
import numpy as np
import pytest

from neubtf_mi.model import NeuralBTF, lobe, poster_config

ROOT = Path(__file__).resolve().parents[1]


def _dirs(n, seed, zmin=0.1):
    rng = np.random.default_rng(seed)
    z = rng.uniform(zmin, 1, n)
    phi = rng.uniform(0, 2 * np.pi, n)
    r = np.sqrt(1 - z * z)
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], 1).astype(np.float32)


def _logit(p):
    return math.log(p / (1 - p))


def _raw(n, tilt=(0.0, 0.0), alpha=0.25, tint_logit=30.0, coat=0.5, eta=1.5):
    """The lobe's raw outputs; at the default tint (1) the Fresnel term is 1."""
    values = [*tilt, _logit((alpha - lobe.ALPHA_MIN) / (1 - lobe.ALPHA_MIN))]
    values += [tint_logit] * 3 + [_logit(coat), _logit((eta - 1) / lobe.ETA_SPAN)]
    return [mi.Float(np.full(n, v, np.float32)) for v in values]


def _mitsuba_conductor(alpha, normal, wi, wo):
    """Mitsuba's roughconductor without Fresnel (F = 1), ``f cos`` in the frame of ``normal``."""
    bsdf = mi.load_dict({"type": "roughconductor", "material": "none", "alpha": alpha,
                         "distribution": "ggx", "sample_visible": False})
    n = len(wi)
    si = dr.zeros(mi.SurfaceInteraction3f, n)
    si.sh_frame = mi.Frame3f(mi.Vector3f(*np.broadcast_to(normal, (n, 3)).T))
    si.wi = si.sh_frame.to_local(mi.Vector3f(*wo.T))
    return np.asarray(bsdf.eval(mi.BSDFContext(), si, si.sh_frame.to_local(
        mi.Vector3f(*wi.T))).numpy())[0]


@pytest.mark.parametrize("alpha", [0.1, 0.25, 0.6])
def test_the_untilted_lobe_is_mitsubas_ggx(alpha):
    n = 4096
    wi, wo = _dirs(n, 1), _dirs(n, 2)
    rho = lobe.reflectance(_raw(n, alpha=alpha), mi.Vector3f(*wi.T), mi.Vector3f(*wo.T))
    ours = np.asarray(rho[0].numpy()) * wi[:, 2]                 # B = rho cos(theta_i)
    ref = _mitsuba_conductor(alpha, (0, 0, 1), wi, wo)
    assert np.sqrt(np.mean((ours - ref) ** 2)) < 1e-4 * ref.mean()


def test_a_tilted_lobe_is_the_lobe_in_its_frame_and_stays_bounded():
    """With the shading normal tilted, B is the facet's (f cos to the facet normal) where the
    patch's cosine is at least KAPPA times the facet's, and below it elsewhere (module doc)."""
    n = 8192
    tilt = (0.35, -0.2)
    normal = np.array([*tilt, 1.0]) / np.linalg.norm([*tilt, 1.0])
    wi, wo = _dirs(n, 3, zmin=0.02), _dirs(n, 4)
    rho = lobe.reflectance(_raw(n, tilt=tilt), mi.Vector3f(*wi.T), mi.Vector3f(*wo.T))
    ours = np.asarray(rho[0].numpy()) * wi[:, 2]
    ref = _mitsuba_conductor(0.25, normal, wi, wo)
    c_i, c_o = wi @ normal, wo @ normal
    exact = (wi[:, 2] >= lobe.KAPPA * c_i) & (c_i > 1e-3) & (c_o > 1e-3)
    assert exact.sum() > n // 4 and (~exact & (c_i > 0)).sum() > n // 100
    np.testing.assert_allclose(ours[exact], ref[exact], rtol=2e-4, atol=1e-6)
    assert np.all(ours[~exact] <= ref[~exact] + 1e-6)
    assert np.all(ours[(c_i <= 0) | (c_o <= 0)] == 0)
    # rho stays below 1 / KAPPA the in-frame BRDF however grazing the patch's light is
    brdf = ref / np.maximum(c_i, 1e-4)
    assert np.all(np.asarray(rho[0].numpy()) <= brdf / lobe.KAPPA + 1e-4)


def test_the_fresnel_term_is_a_plastics_at_no_tint_and_a_mirrors_at_full_tint():
    """t = 0, w = 1: Mitsuba's roughplastic's specular term (a dielectric's Fresnel, not
    Schlick's); t = 1: the untinted mirror (F = 1); in between F = t + (1 - t) w F_d."""
    n = 4096
    wi, wo = _dirs(n, 5, zmin=0.05), _dirs(n, 6, zmin=0.05)
    wi_, wo_ = mi.Vector3f(*wi.T), mi.Vector3f(*wo.T)
    plastic = mi.load_dict({"type": "roughplastic", "distribution": "ggx", "alpha": 0.25,
                            "int_ior": 1.49, "ext_ior": 1.0, "sample_visible": False,
                            "diffuse_reflectance": {"type": "rgb", "value": 0.0}})
    si = dr.zeros(mi.SurfaceInteraction3f, n)
    si.sh_frame = mi.Frame3f(mi.Vector3f(0, 0, 1))
    si.wi = wo_
    ref = np.asarray(plastic.eval(mi.BSDFContext(), si, wi_).numpy())[0]
    coat = lobe.reflectance(_raw(n, tint_logit=-30.0, coat=1 - 1e-7, eta=1.49), wi_, wo_)
    ours = np.asarray(coat[0].numpy()) * wi[:, 2]
    assert np.sqrt(np.mean((ours - ref) ** 2)) < 1e-4 * ref.mean()
    # Schlick's approximation of the same plastic is off by more than the check allows
    h = (wi + wo) / np.linalg.norm(wi + wo, axis=1, keepdims=True)
    f_d = lambda eta: np.asarray(lobe.fresnel_dielectric(mi.Float(np.sum(h * wi, 1)),
                                                         eta).numpy())
    f0 = (0.49 / 2.49) ** 2
    schlick = ours / f_d(1.49) * (f0 + (1 - f0) * (1 - np.sum(h * wi, 1)) ** 5)
    assert np.sqrt(np.mean((schlick - ref) ** 2)) > 1e-2 * ref.mean()
    mirror = np.asarray(lobe.reflectance(_raw(n), wi_, wo_)[0].numpy())
    half = np.asarray(lobe.reflectance(_raw(n, tint_logit=_logit(0.3), coat=0.6, eta=2.2),
                                       wi_, wo_)[0].numpy())
    np.testing.assert_allclose(half / mirror, 0.3 + 0.7 * 0.6 * f_d(2.2), rtol=1e-4)


def test_the_model_starts_at_a_plastics_lobe():
    model = NeuralBTF.create(poster_config(5, resolution=8, parallax=False, seed=1))
    bias = model.decoder.layers()[-1][1][3:]
    # the initial layer's own small biases, shifted to the lobe's starting parameters
    assert np.abs(bias - lobe.initial_biases()).max() < 0.5
    assert min(abs(b) for b in lobe.initial_biases()[2:]) > 0.8
    assert model.decoder.n_out == 3 + lobe.OUTPUTS and model.cfg.lobe


def test_the_lobe_gain_starts_the_same_lobe_and_scales_its_steps():
    """``ModelConfig.lobe_gain``: the same initial function, the last-layer rows of the
    lobe's logits divided by the gain (so a step on them moves the logits ``gain``
    times as far); the neural and tilt rows untouched; a gain <= 0 refused by name."""
    from neubtf_mi.timing import random_queries
    models = [NeuralBTF.create(poster_config(5, resolution=8, seed=2, lobe_gain=g))
              for g in (1.0, 8.0)]
    uv, wi, wo = random_queries(512, seed=4)[:3]
    one, eight = (np.asarray(m.eval(uv, wi, wo).numpy()) for m in models)
    assert one.max() > 0
    np.testing.assert_allclose(eight, one, rtol=1e-4, atol=1e-6)
    (w1, b1), (w8, b8) = (m.decoder.layers()[-1] for m in models)
    k = 3 + lobe.LOGITS            # the roughness and Fresnel logits' rows
    np.testing.assert_allclose(w8[k:] * 8, w1[k:], rtol=1e-6)
    np.testing.assert_allclose(b8[k:] * 8, b1[k:], rtol=1e-6)
    assert np.array_equal(w8[:k], w1[:k]) and np.array_equal(b8[:k], b1[:k])
    with pytest.raises(ValueError, match="lobe_gain"):
        poster_config(5, resolution=8, lobe_gain=0.0)


@pytest.mark.slow
def test_configuration_5_renders_alike_in_symbolic_and_wavefront_mode(tmp_path):
    from neubtf_mi.model import weights
    from neubtf_mi.render.driver import render
    bumps = weights.load(ROOT / "scenes" / "materials" / "bumps.npz")
    model = NeuralBTF.create(bumps.cfg.replace(lobe=True))
    model.lod_range = bumps.lod_range
    path = weights.save(model, tmp_path / "lobe.npz")
    scene = lambda: mi.load_dict({
        "type": "scene",
        "sensor": {"type": "perspective", "fov": 40,
                   "to_world": mi.ScalarTransform4f().look_at(origin=[0, -1.1, 1.1],
                                                              target=[0, 0, 0], up=[0, 0, 1]),
                   "film": {"type": "hdrfilm", "width": 24, "height": 24,
                            "rfilter": {"type": "box"}}},
        "lamp": {"type": "point", "position": [0.5, -0.5, 1.5],
                 "intensity": {"type": "rgb", "value": [3, 3, 3]}},
        "plane": {"type": "rectangle", "bsdf": {"type": "neubtf", "weights": str(path)}}})
    integ = mi.load_dict({"type": "path", "max_depth": 2})
    sym, _ = render(scene(), spp=32, mode="symbolic", seed=1, integrator=integ)
    wav, _ = render(scene(), spp=32, mode="wavefront", seed=1, integrator=integ)
    sym, wav = np.asarray(sym, np.float64), np.asarray(wav, np.float64)
    assert np.isfinite(sym).all() and sym.mean() > 0
    assert abs(sym.mean() / wav.mean() - 1) < 0.02


@pytest.mark.slow
def test_ptracer_agrees_with_path_on_configuration_5(tmp_path):
    from neubtf_mi.evaluate import transport
    from neubtf_mi.model import weights
    model = NeuralBTF.create(poster_config(5, resolution=16, parallax=False, seed=4))
    path = weights.save(model, tmp_path / "lobe.npz")
    control = transport.compare(*transport.render_pair(transport.DIFFUSE, 32, 128))
    result = transport.compare(*transport.render_pair(transport.neubtf_material(str(path)),
                                                      32, 128))
    assert transport.agrees(result, control), f"{result}; control {control}"


@pytest.mark.slow
def test_configuration_5_fits_the_flat_plastic_that_configuration_4_misses(tmp_path):
    """The known answer (neubtf_mi/evaluate/known_answers.py), scaled down: a flat rough
    plastic (GGX alpha 0.2), one BRDF at every texel, on its own training pairs."""
    from neubtf_mi.evaluate.known_answers import BY_NAME, fit_table, generate_known_answer
    from neubtf_mi.train.trainer import train
    data = generate_known_answer(BY_NAME["flat-plastic-0.2"], tmp_path / "flat", resolution=16)
    errors = {}
    for config in (4, 5):
        out = tmp_path / f"c{config}.npz"
        train(data, config, steps=400, batch_size=4096, output=out, eval_every=400)
        errors[config] = {r["band"]: r["model"] for r in fit_table(out, data, images=8)}
    for band in ((0, 30), (30, 45), (45, 60)):
        assert errors[5][band] < 0.06, errors
        assert errors[5][band] < 0.5 * errors[4][band], errors
