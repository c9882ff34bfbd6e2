"""The ``neubtf`` BSDF's render-time ``parallax`` switch, and its error."""

import mitsuba as mi
import numpy as np
import pytest

from neubtf_mi.model import NeuralBTF, poster_config

from helpers import interaction, make_bsdf, pt2, random_dirs, to_np, vec3

CTX = mi.BSDFContext()


@pytest.fixture(scope="module")
def parallax_model():
    # offset_scale 0.5: a shift large enough that looking up the decoder with
    # or without it gives clearly different values.
    return NeuralBTF.create(poster_config(4, resolution=16, hidden=16, parallax=True, seed=7,
                                          offset_scale=0.5))


def _queries(n=512):
    rng = np.random.default_rng(3)
    return rng.random((n, 2)), random_dirs(n, 1), random_dirs(n, 2)


def test_default_runs_the_offset_network(parallax_model):
    uv, light, view = _queries()
    got = to_np(make_bsdf(parallax_model).eval(CTX, interaction(uv, view), vec3(light)))
    want = to_np(parallax_model.eval(pt2(uv), vec3(light), vec3(view)))
    np.testing.assert_allclose(got, want, atol=1e-7)


def test_parallax_false_looks_the_decoder_up_at_the_surface_uv(parallax_model):
    uv, light, view = _queries()
    si = interaction(uv, view)
    off = to_np(make_bsdf(parallax_model, parallax=False).eval(CTX, si, vec3(light)))
    rho, cos = parallax_model.reflectance(pt2(uv), vec3(light), vec3(view), 0.0, parallax=False)
    np.testing.assert_allclose(off, to_np(rho * cos), atol=1e-7)
    on = to_np(make_bsdf(parallax_model, parallax=True).eval(CTX, si, vec3(light)))
    assert np.abs(on - off).max() > 1e-2 * np.abs(on).max()     # the switch does something
    # sample() follows the same switch: its weight is eval / pdf of the switched query
    bsdf = make_bsdf(parallax_model, parallax=False)
    u2 = pt2(np.random.default_rng(4).random((len(uv), 2)))
    bs, weight = bsdf.sample(CTX, si, mi.Float(0.5), u2)
    ok = to_np(bs.pdf) > 0
    assert ok.mean() > 0.9
    ratio = to_np(bsdf.eval(CTX, si, bs.wo))[ok] / to_np(bs.pdf)[ok, None]
    np.testing.assert_allclose(to_np(weight)[ok], ratio, rtol=1e-4, atol=1e-6)


def test_parallax_true_without_an_offset_network_is_an_error():
    flat = NeuralBTF.create(poster_config(4, resolution=16, hidden=16, parallax=False, seed=7))
    make_bsdf(flat, parallax=False)                       # fine: nothing to switch off
    with pytest.raises(Exception, match="'parallax' is true but the material was trained "
                                        "without parallax"):
        make_bsdf(flat, parallax=True)
    assert make_bsdf(flat).parallax is False              # the default follows the material
