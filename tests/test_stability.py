"""Hard cases stay numerically stable (an explicit user requirement).

Nothing may return NaN or Inf; eval is never negative; the sample weight equals
eval / pdf where the pdf is positive and stays bounded near grazing; gradients
stay finite at grazing angles.
"""

import math

import drjit as dr
import mitsuba as mi
import numpy as np
import pytest

from neubtf_mi.model.mlp import Sine, sin_two_pi

from helpers import interaction, make_bsdf, pt2, random_dirs, to_np, vec3

CTX = mi.BSDFContext()
INF, NAN = float("inf"), float("nan")
GRAZING = [1.0, 1e-2, 1e-4, 1e-6, 1e-7, 0.0]


def tilt(cos_theta, phi=0.7):
    s = math.sqrt(max(0.0, 1 - cos_theta ** 2))
    return [s * math.cos(phi), s * math.sin(phi), cos_theta]


def finite_nonneg(x):
    x = to_np(x)
    return bool(np.all(np.isfinite(x)) and np.all(x >= 0))


@pytest.mark.parametrize("side", ["light", "view"])
def test_grazing_directions(any_model, side):
    bsdf = make_bsdf(any_model)
    n = len(GRAZING)
    other = np.repeat([tilt(0.8, 2.0)], n, 0)
    graze = np.array([tilt(c) for c in GRAZING], np.float32)
    light, view = (graze, other) if side == "light" else (other, graze)
    si = interaction(np.full((n, 2), 0.3), view)
    value, pdf = bsdf.eval_pdf(CTX, si, vec3(light))
    assert finite_nonneg(value) and finite_nonneg(pdf)
    value = to_np(value)
    assert np.all(value[-1] == 0), "exactly grazing (cos = 0) must give 0"
    if side == "light":
        # eval carries cos(theta_i): it vanishes as the light grazes
        assert np.all(value[-2] <= 1e-6 * (value[0].max() + 1))


@pytest.mark.slow
def test_sample_weight_is_eval_over_pdf_and_bounded_near_grazing(any_model):
    bsdf = make_bsdf(any_model)
    # sample2 with x -> 1 pushes the cosine-hemisphere sample to the horizon
    xs = np.array([0.5, 0.9, 1 - 1e-4, 1 - 1e-6, 1 - 1e-7, 1.0], np.float32)
    n = len(xs)
    s2 = np.stack([xs, np.full(n, 0.3, np.float32)], 1)
    si = interaction(np.full((n, 2), 0.6), np.repeat([tilt(0.7)], n, 0))
    bs, weight = bsdf.sample(CTX, si, mi.Float(0.5), pt2(s2))
    weight = to_np(weight)
    assert finite_nonneg(weight)
    value, pdf = to_np(bsdf.eval(CTX, si, bs.wo)), to_np(bs.pdf)
    ok = pdf > 1e-6
    np.testing.assert_allclose(weight[ok], value[ok] / pdf[ok, None], rtol=1e-3, atol=1e-6)
    # bounded: weight = pi * rho, rho being the network's (bounded) output
    rho_scale = np.abs(weight[0]).max() + 1.0
    assert np.all(weight <= 100 * rho_scale)


@pytest.mark.slow
def test_below_horizon_is_zero_not_nan(any_model):
    bsdf = make_bsdf(any_model)
    below = np.array([[0.1, 0.2, -0.97], [0.0, 0.0, -1.0], [1.0, 0.0, -1e-7]], np.float32)
    above = np.repeat([tilt(0.9)], 3, 0)
    for light, view in ((below, above), (above, below), (below, below)):
        si = interaction(np.full((3, 2), 0.5), view)
        v, p = bsdf.eval_pdf(CTX, si, vec3(light))
        assert np.all(to_np(v) == 0) and np.all(to_np(p) == 0)


@pytest.mark.slow
def test_unnormalised_directions_are_normalised(any_model):
    n = 64
    uv = pt2(np.random.default_rng(0).random((n, 2)))
    wi, wo = random_dirs(n, 1), random_dirs(n, 2)
    ref = to_np(any_model.eval(uv, vec3(wi), vec3(wo)))
    for scale in (1e-3, 7.0, 1e6):
        got = to_np(any_model.eval(uv, vec3(wi * scale), vec3(wo / scale)))
        np.testing.assert_allclose(got, ref, rtol=1e-4, atol=1e-6)


@pytest.mark.slow
def test_nan_and_inf_inputs(any_model):
    good = tilt(0.8)
    cases_dir = [[NAN, 0, 1], [0, 0, NAN], [INF, 0, 1], [0, 0, INF], [0, 0, 0], [-INF, INF, 1]]
    n = len(cases_dir)
    uv = pt2(np.full((n, 2), 0.4))
    for light, view in ((cases_dir, [good] * n), ([good] * n, cases_dir)):
        out = any_model.eval(uv, vec3(light), vec3(view))
        assert finite_nonneg(out)
        assert np.all(to_np(out) == 0), "an undefined direction gives 0"
    uvs = pt2([[NAN, 0.2], [0.2, INF], [-INF, NAN], [1e38, -1e38]])
    out = any_model.eval(uvs, vec3([good] * 4), vec3([good] * 4))
    assert finite_nonneg(out)
    for lod in (NAN, INF, -INF, -5.0, 1e30):
        assert finite_nonneg(any_model.eval(uv, vec3([good] * n), vec3([good] * n), lod))
        assert finite_nonneg(any_model.eval(uv, vec3([good] * n), vec3([good] * n),
                                            mi.Float([lod] * n)))


@pytest.mark.slow
def test_uv_far_outside_the_tile_and_negative(any_model):
    base = np.array([[0.25, 0.625], [0.5, 0.125]], np.float32)
    light, view = vec3(random_dirs(2, 3)), vec3(random_dirs(2, 4))
    ref = to_np(any_model.eval(pt2(base), light, view))
    # offsets whose sum with base is exactly representable in float32
    for k in (1.0, -1.0, 17.0, -3.0, 4096.0, -65536.0, 1048576.0):
        got = to_np(any_model.eval(pt2(base + k), light, view))
        np.testing.assert_allclose(got, ref, atol=2e-5, err_msg=f"uv + {k}")


@pytest.mark.slow
def test_lod_below_zero_and_beyond_the_last_level(any_model):
    uv = pt2(np.random.default_rng(5).random((16, 2)))
    wi, wo = vec3(random_dirs(16, 6)), vec3(random_dirs(16, 7))
    last = any_model.cfg.levels - 1
    at = lambda lod: to_np(any_model.eval(uv, wi, wo, lod))
    np.testing.assert_allclose(at(-3.0), at(0.0), atol=1e-7)
    np.testing.assert_allclose(at(last + 10.0), at(float(last)), atol=1e-7)
    np.testing.assert_allclose(at(mi.Float([-3.0] * 16)), at(0.0), atol=1e-6)
    np.testing.assert_allclose(at(mi.Float([last + 10.0] * 16)), at(float(last)), atol=1e-6)


def test_sine_activation_with_extreme_inputs():
    import drjit.nn as nn
    act = Sine(30.0)
    x = mi.Float([0.0, 0.01, -1.0, 1e4, 1e10, -1e20, 3e38, INF, -INF, NAN])
    y = act(nn.CoopVec(x))
    y = to_np(list(y)[0])
    assert np.all(np.isfinite(y)) and np.all(np.abs(y) <= 1.0)
    np.testing.assert_allclose(y[:3], np.sin(30 * np.array([0.0, 0.01, -1.0])), atol=1e-5)
    assert np.all(y[-3:] == 0)


def test_sine_of_a_phase_is_within_float_resolution_of_the_exact_value():
    """The sine network's polynomial (mlp.sin_two_pi) over its whole domain [0, 1)."""
    t = np.concatenate([np.linspace(0, 1, 400_001, endpoint=False),
                        [np.nextafter(np.float32(1), np.float32(0)), 0.25, 0.5, 0.75]])
    t = t.astype(np.float32)
    y = to_np(sin_two_pi(mi.Float(t)))
    exact = np.sin(2 * np.pi * t.astype(np.float64))
    assert np.abs(y - exact).max() <= 2e-7
    assert np.abs(y).max() <= 1.0


def test_extreme_network_weights_stay_finite(small_model):
    """A sine MLP with huge weights (pre-activations ~1e30) still gives finite output."""
    layers = [(w * 1e28, b * 1e28) for w, b in small_model.decoder.layers()]
    small_model.decoder.set_layers(layers)
    out = small_model.eval(pt2([[0.3, 0.3]] * 4), vec3(random_dirs(4, 1)), vec3(random_dirs(4, 2)))
    assert finite_nonneg(out)


@pytest.mark.slow
def test_gradients_are_finite_at_grazing_angles(any_model):
    params = any_model.params()
    for v in params.values():
        dr.enable_grad(v)
    graze = np.array([tilt(c) for c in GRAZING], np.float32)
    n = len(graze)
    other = np.repeat([tilt(0.5)], n, 0)
    uv = pt2(np.full((n, 2), 0.7))
    loss = dr.sum(dr.sum(any_model.eval(uv, vec3(graze), vec3(other))))
    loss += dr.sum(dr.sum(any_model.eval(uv, vec3(other), vec3(graze))))
    dr.backward(loss)
    for name, v in params.items():
        assert np.all(np.isfinite(dr.grad(v).numpy())), name
