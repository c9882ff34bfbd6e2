"""The neural BTF model: configurations, pyramid sampling, memory, gradients."""

import math

import drjit as dr
import mitsuba as mi
import numpy as np
import pytest

from neubtf_mi.model import ModelConfig, NeuralBTF, config_name, poster_config
from neubtf_mi.model.pyramid import NeuralPyramid

from helpers import pt2, random_dirs, to_np, vec3


@pytest.mark.parametrize("which,act,mode,ch", [
    (1, "relu", "interp", 7), ("neumip", "relu", "interp", 7), (2, "sine", "interp", 7),
    ("sin", "sine", "interp", 7), ("3", "relu", "cat", 4), ("cat", "relu", "cat", 4),
    (4, "sine", "cat", 4), ("SinCat", "sine", "cat", 4), (5, "sine", "cat", 4),
    ("lobe", "sine", "cat", 4)])
def test_poster_configurations_by_number_and_name(which, act, mode, ch):
    cfg = poster_config(which)
    assert (cfg.activation, cfg.pyramid_mode, cfg.channels) == (act, mode, ch)
    assert cfg.lobe == (which in (5, "lobe")) and config_name(cfg) == (
        "lobe" if cfg.lobe else config_name(cfg.replace(lobe=False)))
    assert cfg.hidden == 32 and cfg.depth == 2


def test_unknown_configuration_and_bad_sizes_are_named():
    with pytest.raises(ValueError, match="'7'"):
        poster_config("7")
    with pytest.raises(ValueError, match="levels"):
        ModelConfig(resolution=16, levels=9)
    with pytest.raises(ValueError, match="activation"):
        ModelConfig(activation="tanh")


def test_memory_matches_the_poster_at_512():
    # The poster's 19.6 MB / 11.2 MB are two 7- (4-) channel pyramids of 512²
    # texels with all levels, in float32, plus the (tiny) MLPs.
    mb = {c: NeuralBTF(poster_config(c, resolution=512)).megabytes for c in (1, 2, 3, 4)}
    assert round(mb[1], 1) == 19.6 and round(mb[2], 1) == 19.6
    assert round(mb[3], 1) == 11.2 and round(mb[4], 1) == 11.2
    assert mb[3] / mb[1] == pytest.approx(0.57, abs=0.005)


def test_memory_counts_every_float_and_nothing_else():
    cfg = poster_config(4, resolution=16, hidden=8, parallax=False)
    model = NeuralBTF.create(cfg)
    texels = sum(s * s for s in (16, 8, 4, 2, 1))
    n_in = 4 * 5 + 4
    mlp = n_in * 8 + 8 + 8 * 8 + 8 + 8 * 3 + 3
    assert model.float_count == texels * 4 + mlp
    assert model.float_count == sum(dr.width(v) for v in model.params().values())
    with_offset = NeuralBTF.create(cfg.replace(parallax=True))
    assert with_offset.float_count == model.float_count + texels * 4 + (
        (4 * 5 + 2) * 8 + 8 + 8 * 8 + 8 + 8 * 1 + 1)


def _numpy_bilinear(level, u, v):
    """Reference periodic bilinear lookup, texel centres at (i + 0.5) / size."""
    s = level.shape[0]
    x = (u % 1.0) * s - 0.5
    y = (v % 1.0) * s - 0.5
    x0, y0 = np.floor(x).astype(int), np.floor(y).astype(int)
    fx, fy = (x - x0)[:, None], (y - y0)[:, None]
    g = lambda iy, ix: level[iy % s, ix % s]
    return ((1 - fx) * (1 - fy) * g(y0, x0) + fx * (1 - fy) * g(y0, x0 + 1)
            + (1 - fx) * fy * g(y0 + 1, x0) + fx * fy * g(y0 + 1, x0 + 1))


@pytest.mark.parametrize("mode", ["interp", "cat"])
def test_pyramid_sampling_matches_a_numpy_reference(mode):
    rng = np.random.default_rng(1)
    p = NeuralPyramid([8, 4, 2, 1], 3, mode).alloc(rng, scale=1.0)
    levels = p.to_numpy()
    n = 500
    uv = rng.uniform(-3, 3, (n, 2))
    lod = rng.uniform(0, 3, n)
    got = np.array([to_np(c) for c in p.sample(pt2(uv), mi.Float(lod.astype(np.float32)))]).T
    per_level = [_numpy_bilinear(l, uv[:, 0], uv[:, 1]) for l in levels]
    if mode == "cat":
        w = np.clip(np.arange(4)[None, :] + 1 - lod[:, None], 0, 1)
        ref = np.concatenate([per_level[k] * w[:, k:k + 1] for k in range(4)], 1)
    else:
        k0 = np.floor(lod).astype(int)
        k1 = np.minimum(k0 + 1, 3)
        t = (lod - k0)[:, None]
        stack = np.stack(per_level, 0)
        ref = (1 - t) * stack[k0, np.arange(n)] + t * stack[k1, np.arange(n)]
    assert got.shape == ref.shape
    np.testing.assert_allclose(got, ref, atol=2e-5)


@pytest.mark.parametrize("mode", ["interp", "cat"])
def test_static_lod_equals_per_query_lod(mode):
    rng = np.random.default_rng(2)
    p = NeuralPyramid([8, 4, 2, 1], 2, mode).alloc(rng, scale=1.0)
    uv = pt2(rng.random((64, 2)))
    for lod in (0.0, 0.3, 1.0, 2.7, 3.0):
        a = np.array([np.broadcast_to(to_np(c), (64,)) for c in p.sample(uv, lod)])
        b = np.array([to_np(c) for c in p.sample(uv, mi.Float(np.full(64, lod, np.float32)))])
        np.testing.assert_allclose(a, b, atol=1e-6)


def test_cat_features_are_continuous_in_lod():
    rng = np.random.default_rng(4)
    p = NeuralPyramid([16, 8, 4, 2, 1], 4, "cat").alloc(rng, scale=1.0)
    uv = pt2(np.tile([[0.37, 0.71]], (2000, 1)))
    lods = np.linspace(0, 4, 2000, dtype=np.float32)
    f = np.array([to_np(c) for c in p.sample(uv, mi.Float(lods))])
    jumps = np.abs(np.diff(f, axis=1)).max()
    assert jumps < 0.01, "features pop when the level of detail changes"


@pytest.mark.slow
def test_the_model_is_differentiable_end_to_end(any_model):
    model = any_model
    params = model.params()
    for v in params.values():
        dr.enable_grad(v)
    n = 256
    out = model.query(pt2(np.random.default_rng(0).random((n, 2))), vec3(random_dirs(n, 1)),
                      vec3(random_dirs(n, 2)), mi.Float(np.linspace(0, 3, n, dtype=np.float32)))
    dr.backward(dr.sum(dr.sum(out)))
    for name, v in params.items():
        g = dr.grad(v).numpy()
        assert np.all(np.isfinite(g)), name
        assert np.any(g != 0), f"no gradient reaches {name}"


def test_the_visibility_module_scales_rho_by_a_factor_of_the_light_alone():
    """ModelConfig.visibility: rho = decoder(features, wi, wo) * sigmoid(MLP(own features, wi.xy)).
    The factor is the same for two views (no parallax: the same lookup point), lies in
    (0, 1), varies over the surface and the light, and its output bias saturates it to
    the decoder alone (1) or to black (0)."""
    model = NeuralBTF.create(poster_config(4, resolution=16, hidden=16, seed=7,
                                           parallax=False, visibility=True))
    assert set(model.params()) == {"decoder.pyramid", "decoder.mlp", "visibility.pyramid",
                                   "visibility.mlp"}
    n = 512
    uv, wi = pt2(np.random.default_rng(1).random((n, 2))), vec3(random_dirs(n, 2))
    views = vec3(random_dirs(n, 3)), vec3(random_dirs(n, 4))
    *rest, (w, b) = model.visibility.layers()

    def rho(wo, bias=0.0):
        model.visibility.set_layers([*rest, (w, b + bias)])
        return to_np(model.query(uv, wi, wo))
    lit = [rho(wo, bias=60.0) for wo in views]              # the decoder alone
    ok = (np.abs(lit[0]) > 1e-3) & (np.abs(lit[1]) > 1e-3)  # (raw outputs: either sign)
    factor = [(rho(wo) / np.where(ok, l, 1))[ok] for wo, l in zip(views, lit)]
    np.testing.assert_allclose(factor[0], factor[1], rtol=1e-3)
    assert ok.mean() > 0.9
    assert 0 < factor[0].min() and factor[0].max() < 1 and factor[0].std() > 1e-3
    assert np.abs(lit[0] - lit[1]).max() > 1e-3             # the decoder does see the view
    assert np.abs(rho(views[0], bias=-60.0)).max() < 1e-12


def test_no_parallax_means_no_offset_network():
    model = NeuralBTF.create(poster_config(4, resolution=8, parallax=False))
    assert model.offset is None
    assert set(model.params()) == {"decoder.pyramid", "decoder.mlp"}


def test_parallax_shifts_the_lookup_along_the_view_direction():
    """With a constant depth d, the decoder is read at uv + s d wo.xy / max(wo.z, z_min)."""
    cfg = poster_config(3, resolution=8, levels=1, parallax=True, z_min=0.6)
    model = NeuralBTF.create(cfg)
    # offset MLP -> constant d = 1 (zero weights, last bias 1)
    layers = [(np.zeros_like(w), np.zeros_like(b)) for w, b in model.offset.layers()]
    layers[-1][1][:] = 1.0
    model.offset.set_layers(layers)
    flat = NeuralBTF.create(cfg.replace(parallax=False))
    flat.decoder = model.decoder
    uv = np.array([[0.3, 0.6]] * 2, np.float32)
    wo = np.array([[0.6, 0.0, 0.8], [0.0, 0.99498744, 0.1]], np.float32)
    wi = np.array([[0, 0, 1.0]] * 2, np.float32)
    shift = cfg.offset_scale * wo[:, :2] / np.maximum(wo[:, 2:], 0.6)
    a = to_np(model.query(pt2(uv), vec3(wi), vec3(wo)))
    b = to_np(flat.query(pt2(uv + shift), vec3(wi), vec3(wo)))
    np.testing.assert_allclose(a, b, atol=1e-6)


def test_config_names():
    assert config_name(poster_config(1)) == "neumip"
    assert config_name(poster_config(4, channels=8)) == "sincat"
