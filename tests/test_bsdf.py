"""The ``neubtf`` BSDF: loading, direction convention, sampling, parameters."""

import math

import drjit as dr
import mitsuba as mi
import numpy as np
import pytest

from neubtf_mi.model import mlp, weights

from helpers import interaction, make_bsdf, pt2, random_dirs, to_np, vec3

CTX = mi.BSDFContext()


#: Configuration 4 and 5 (its analytic lobe) for the BSDF's contract tests.
CONFIGS_4_5 = pytest.mark.parametrize("small_model", [4, 5], indirect=True,
                                      ids=["sincat", "lobe"])


@CONFIGS_4_5
def test_eval_swaps_mitsuba_directions_into_the_model(small_model):
    n = 512
    rng = np.random.default_rng(0)
    uv, light, view = rng.random((n, 2)), random_dirs(n, 1), random_dirs(n, 2)
    bsdf = make_bsdf(small_model)
    got = to_np(bsdf.eval(CTX, interaction(uv, view), vec3(light)))
    right = to_np(small_model.eval(pt2(uv), vec3(light), vec3(view)))
    wrong = to_np(small_model.eval(pt2(uv), vec3(view), vec3(light)))
    np.testing.assert_allclose(got, right, atol=1e-7)
    assert np.abs(got - wrong).max() > 1e-3 * np.abs(got).max()


def test_pdf_and_sample_are_cosine_hemisphere(small_model):
    n = 4096
    bsdf = make_bsdf(small_model)
    rng = np.random.default_rng(1)
    si = interaction(rng.random((n, 2)), random_dirs(n, 3))
    bs, weight = bsdf.sample(CTX, si, mi.Float(rng.random(n).astype(np.float32)),
                             pt2(rng.random((n, 2))))
    wo = to_np(bs.wo)
    assert np.all(wo[:, 2] >= 0)
    np.testing.assert_allclose(to_np(bs.pdf), wo[:, 2] / math.pi, rtol=1e-5, atol=1e-7)
    np.testing.assert_allclose(to_np(bsdf.pdf(CTX, si, bs.wo)), to_np(bs.pdf), rtol=1e-6)
    value, pdf = bsdf.eval_pdf(CTX, si, bs.wo)
    value, pdf, weight = to_np(value), to_np(pdf), to_np(weight)
    ok = pdf > 0
    np.testing.assert_allclose(weight[ok], value[ok] / pdf[ok, None], rtol=2e-4, atol=1e-6)


def test_sampling_matches_pdf_and_pdf_integrates_to_one(small_model):
    """Monte Carlo: ∫ pdf dω = 1, and a θ-φ histogram of samples matches ∫ pdf per bin."""
    bsdf = make_bsdf(small_model)
    view = [[0.3, -0.2, 0.9327379]]
    # (1) integrate the pdf over the sphere with uniform sphere samples
    n = 200_000
    rng = np.random.default_rng(2)
    d = rng.normal(size=(n, 3)).astype(np.float32)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    si = interaction(np.full((n, 2), 0.5), np.repeat(view, n, 0))
    pdf = to_np(bsdf.pdf(CTX, si, vec3(d)))
    assert np.mean(pdf) * 4 * math.pi == pytest.approx(1.0, abs=0.01)
    # (2) histogram of sampled directions vs. the pdf integrated per bin
    nt, nphi = 8, 8
    bs, _ = bsdf.sample(CTX, si, mi.Float(0.5), pt2(rng.random((n, 2))))
    wo = to_np(bs.wo)
    theta = np.arccos(np.clip(wo[:, 2], -1, 1))
    phi = np.mod(np.arctan2(wo[:, 1], wo[:, 0]), 2 * math.pi)
    hist, _, _ = np.histogram2d(theta, phi, bins=[nt, nphi],
                                range=[[0, math.pi / 2], [0, 2 * math.pi]])
    # expected: midpoint rule on a fine grid, pdf * sin(theta) dtheta dphi
    k = 32
    t = (np.arange(nt * k) + 0.5) * (math.pi / 2) / (nt * k)
    p = (np.arange(nphi * k) + 0.5) * 2 * math.pi / (nphi * k)
    T, P = np.meshgrid(t, p, indexing="ij")
    dirs = np.stack([np.sin(T) * np.cos(P), np.sin(T) * np.sin(P), np.cos(T)], -1).reshape(-1, 3)
    si2 = interaction(np.full((len(dirs), 2), 0.5), np.repeat(view, len(dirs), 0))
    dens = to_np(bsdf.pdf(CTX, si2, vec3(dirs))).reshape(T.shape) * np.sin(T)
    dens *= (math.pi / 2 / (nt * k)) * (2 * math.pi / (nphi * k))
    expected = dens.reshape(nt, k, nphi, k).sum(axis=(1, 3)) * n
    chi2 = np.sum((hist - expected) ** 2 / expected)
    dof = nt * nphi - 1
    assert chi2 < dof + 5 * math.sqrt(2 * dof), f"chi² = {chi2:.1f} for {dof} dof"


def test_zero_below_the_horizon_on_either_side(small_model):
    bsdf = make_bsdf(small_model)
    up, down = [[0.2, 0.1, 0.97467943]], [[0.2, 0.1, -0.97467943]]
    for view, light in ((up, down), (down, up), (down, down)):
        si = interaction([[0.3, 0.3]], view)
        assert np.all(to_np(bsdf.eval(CTX, si, vec3(light))) == 0)
        assert np.all(to_np(bsdf.pdf(CTX, si, vec3(light))) == 0)


def test_to_uv_tiles_the_material(small_model):
    tile = mi.ScalarTransform4f().scale([2, 3, 1]).translate([0.1, 0.0, 0])
    bsdf = make_bsdf(small_model, to_uv=tile)
    uv = np.array([[0.1, 0.2], [0.7, 0.05]], np.float32)
    light, view = random_dirs(2, 4), random_dirs(2, 5)
    got = to_np(bsdf.eval(CTX, interaction(uv, view), vec3(light)))
    mapped = np.stack([2 * (uv[:, 0] + 0.1), 3 * uv[:, 1]], 1)
    ref = to_np(small_model.eval(pt2(mapped), vec3(light), vec3(view)))
    np.testing.assert_allclose(got, ref, atol=1e-6)


def test_traverse_exposes_differentiable_parameters(small_model, tmp_path):
    path = weights.save(small_model, tmp_path / "m.npz")
    bsdf = mi.load_dict({"type": "neubtf", "weights": str(path)})
    params = mi.traverse(bsdf)
    assert {"decoder.pyramid", "decoder.mlp", "offset.pyramid", "offset.mlp"} <= set(params.keys())
    si = interaction([[0.4, 0.4]], [[0, 0, 1.0]])
    light = vec3([[0.0, 0.6, 0.8]])
    raw = to_np(small_model.query(pt2([[0.4, 0.4]]), light, vec3([[0, 0, 1.0]])))
    # a gradient w.r.t. the decoder's MLP flows through eval
    dr.enable_grad(params["decoder.mlp"])
    dr.backward(dr.sum(bsdf.eval(CTX, si, light)))
    assert np.any(dr.grad(params["decoder.mlp"]).numpy() != 0)
    # a parameter change through mi.traverse reaches eval (here: all output biases)
    w = params["decoder.mlp"].numpy()
    w[-3:] += 1.0
    params["decoder.mlp"] = mi.Float(w)
    params.update()
    after = to_np(bsdf.eval(CTX, si, light))
    # eval = max(rho, 0) cos(theta_i) with rho = raw / cos(theta_i) shifted by 1;
    # float16 weights (model/mlp.py on CUDA) hold a bias near 1 to 2^-10
    atol = 2e-3 if mlp.half_precision() else 1e-5
    np.testing.assert_allclose(after, np.maximum(raw / 0.8 + 1.0, 0) * 0.8, atol=atol)


def test_xml_weights_resolve_relative_to_the_scene(small_model, tmp_path):
    (tmp_path / "mat").mkdir()
    weights.save(small_model, tmp_path / "mat" / "m.npz")
    xml = tmp_path / "scene.xml"
    xml.write_text('<scene version="3.0.0"><shape type="rectangle">'
                   '<bsdf type="neubtf"><string name="weights" value="mat/m.npz"/>'
                   '<float name="lod" value="1.5"/></bsdf></shape></scene>')
    scene = mi.load_file(str(xml))
    bsdf = scene.shapes()[0].bsdf()
    assert "m.npz" in str(bsdf) and "lod = 1.5" in str(bsdf)


def test_bad_parameters_are_named(tmp_path):
    with pytest.raises(Exception, match="nope.npz"):
        mi.load_dict({"type": "neubtf", "weights": str(tmp_path / "nope.npz")})
    with pytest.raises(Exception, match="'weights' parameter"):
        mi.load_dict({"type": "neubtf"})


# -- both transport modes ------------------------------------------------------
MODES = {"radiance": mi.TransportMode.Radiance, "importance": mi.TransportMode.Importance}


def _queries(n, seed):
    """Random (uv, si.wi, wo), a tenth of them grazing, a tenth below the horizon."""
    rng = np.random.default_rng(seed)
    a, b = random_dirs(n, seed + 1), random_dirs(n, seed + 2)
    a[: n // 10, 2] = 1e-6                          # grazing si.wi
    b[n // 10: n // 5, 2] = 1e-7                    # grazing wo
    b[n // 5: n // 5 + n // 10, 2] *= -1            # wo below the horizon
    for d in (a, b):
        d /= np.linalg.norm(d, axis=1, keepdims=True)
    return rng.random((n, 2)), a, b


@CONFIGS_4_5
@pytest.mark.slow
def test_importance_eval_is_the_adjoint(small_model):
    """f*(a, b) = f(b, a): Importance eval(si.wi=a, wo=b) / cos b == Radiance eval(b, a) / cos a."""
    n = 512
    rng = np.random.default_rng(7)
    uv, a, b = rng.random((n, 2)), random_dirs(n, 8), random_dirs(n, 9)
    bsdf = make_bsdf(small_model)
    imp = to_np(bsdf.eval(mi.BSDFContext(mi.TransportMode.Importance), interaction(uv, a),
                          vec3(b)))
    rad = to_np(bsdf.eval(CTX, interaction(uv, b), vec3(a)))
    np.testing.assert_allclose(imp / b[:, 2:], rad / a[:, 2:], rtol=1e-4, atol=1e-6)
    # in the BTF's own terms: B(light = si.wi, view = wo) cos(theta_wo) / cos(theta_si.wi)
    btf = to_np(small_model.eval(pt2(uv), vec3(a), vec3(b)))
    np.testing.assert_allclose(imp, btf * b[:, 2:] / a[:, 2:], rtol=1e-4, atol=1e-6)
    # and not the Radiance-mode value with the arguments as given
    wrong = to_np(bsdf.eval(CTX, interaction(uv, a), vec3(b)))
    assert np.abs(imp - wrong).max() > 1e-2 * np.abs(imp).max()


@pytest.mark.parametrize("mode", sorted(MODES))
@CONFIGS_4_5
@pytest.mark.slow
def test_mitsuba_per_bsdf_checks(small_model, mode):
    """Mitsuba's BSDF consistency checks on random queries, grazing ones included."""
    n = 2048
    ctx = mi.BSDFContext(MODES[mode])
    bsdf = make_bsdf(small_model)
    uv, wi, wo = _queries(n, 11)
    si = interaction(uv, wi)
    value, pdf = bsdf.eval_pdf(ctx, si, vec3(wo))
    np.testing.assert_array_equal(to_np(value), to_np(bsdf.eval(ctx, si, vec3(wo))))
    np.testing.assert_array_equal(to_np(pdf), to_np(bsdf.pdf(ctx, si, vec3(wo))))
    assert np.all(np.isfinite(to_np(value))) and np.all(to_np(value) >= 0)
    below = wo[:, 2] < 0
    assert np.all(to_np(value)[below] == 0) and np.all(to_np(pdf)[below] == 0)
    # sample: weight * pdf == eval, bs.pdf == pdf(bs.wo), weight bounded and finite
    rng = np.random.default_rng(12)
    s2 = rng.random((n, 2))
    s2[: n // 20] = [[1 - 1e-7, 0.3]]                # grazing samples
    bs, weight = bsdf.sample(ctx, si, mi.Float(rng.random(n).astype(np.float32)), pt2(s2))
    weight, bs_pdf = to_np(weight), to_np(bs.pdf)
    value, pdf = (to_np(x) for x in bsdf.eval_pdf(ctx, si, bs.wo))
    np.testing.assert_allclose(bs_pdf, pdf, rtol=1e-6)
    np.testing.assert_allclose(weight * bs_pdf[:, None], value, rtol=1e-4, atol=1e-7)
    assert np.all(np.isfinite(weight)) and np.all(weight >= 0)
    # bounded at grazing: no division by a cosine near 0 (that would be ~1e6x larger)
    grazing = to_np(bs.wo)[:, 2] < 1e-3
    assert grazing.sum() >= n // 20
    assert weight[grazing].max() <= 10 * np.percentile(weight[~grazing], 99)
    assert np.all(weight[wi[:, 2] <= 0] == 0)


def _chi2_functors(bsdf, ctx, wi, uv=(0.3, 0.6)):
    """mitsuba.chi2's BSDFAdapter, keeping zero-weight samples (a shadowed
    texel legitimately gives some; the stock adapter would drop them and the
    histogram would then not follow the pdf)."""
    def context(n):
        si = dr.zeros(mi.SurfaceInteraction3f, n)
        si.wi, si.uv = mi.Vector3f(wi), mi.Point2f(uv)
        si.sh_frame = mi.Frame3f(mi.Normal3f(0, 0, 1))
        return si

    def sample(s, *args):
        bs, _ = bsdf.sample(ctx, context(dr.width(s)), s[0], mi.Vector2f(s[1], s[2]))
        return bs.wo

    def pdf(wo, *args):
        return bsdf.pdf(ctx, context(dr.width(wo)), wo)
    return sample, pdf


@pytest.mark.parametrize("mode", sorted(MODES))
@CONFIGS_4_5
def test_mitsuba_chi2(small_model, mode, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)          # a failing run writes chi2_data.py to the cwd
    from mitsuba.chi2 import ChiSquareTest, SphericalDomain
    bsdf = make_bsdf(small_model)
    sample, pdf = _chi2_functors(bsdf, mi.BSDFContext(MODES[mode]), [0.48, -0.3, 0.8238])
    test = ChiSquareTest(domain=SphericalDomain(), sample_func=sample, pdf_func=pdf,
                         sample_dim=3, sample_count=200_000, res=32, ires=8)
    assert test.run(), test.messages
