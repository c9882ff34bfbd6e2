"""The learned importance sampler: Mitsuba's chi^2 test, the BSDF's sampling contract,
hostile inputs, the weights file, and its training (exact resumption, the loss drops)."""

import math

import drjit as dr
import mitsuba as mi
import numpy as np
import pytest
from mitsuba.chi2 import ChiSquareTest, SphericalDomain

from neubtf_mi.model import NeuralBTF, importance_sampler, poster_config, weights
from neubtf_mi.model.importance_sampler import ImportanceSampler, SamplerConfig
from neubtf_mi.train.options import SamplerOptions
from neubtf_mi.train.sampler_fit import (fit_sampler, relative_variance,
                                         sampler_checkpoint_path)

from helpers import interaction, make_bsdf, pt2, random_dirs, stop_at, to_np, vec3

CTX = mi.BSDFContext()
GRAZING = [0.999, 0.0, 0.0447]


def histogram(model, seed=0, bins=8, **cfg):
    """A sampler whose bin masses vary over the texture and the view, with peaks ~e^4
    times the flattest bins, so the chi^2 test sees a far-from-cosine density."""
    s = ImportanceSampler.create(SamplerConfig(seed=seed, bins=bins, **cfg),
                                 model.cfg.lookup_features)
    layers = s.layers()
    w, b = layers[-1]
    rng = np.random.default_rng(seed)
    layers[-1] = ((w * 20).astype(np.float32), rng.normal(0, 1.5, b.shape).astype(np.float32))
    s.set_layers(layers)
    model.sampler = s
    return model


def fresh_model(visibility=False, which=4):
    return NeuralBTF.create(poster_config(which, resolution=16, hidden=16, seed=5,
                                          visibility=visibility))


@pytest.fixture(params=["one band", pytest.param("two bands", marks=pytest.mark.slow),
                        pytest.param("visibility module", marks=pytest.mark.slow),
                        pytest.param("configuration 5", marks=pytest.mark.slow)])
def sampled_model(request):
    """A small material with a sampler of one band of rows, or of two; or of one band
    on a material with the visibility module (the sampler reads both pyramids' features),
    or on configuration 5 (its analytic lobe in the values the sampler is checked on)."""
    return histogram(fresh_model(visibility=request.param == "visibility module",
                                 which=5 if request.param == "configuration 5" else 4),
                     bands=2 if request.param == "two bands" else 1)


def _chi2(bsdf, view, uv=(0.3, 0.6), sample_count=400_000, ires=32):
    """Mitsuba's chi^2 test of ``bsdf.sample`` against ``bsdf.pdf`` at one query.

    ``ires``: quadrature points per cell side integrating the pdf; the density
    jumps at bin edges inside the test's cells, which 4 points miss by several
    percent (the test then rejects a correct sampler). At 16, a sampler with
    the 5 % cosine share integrated to 1.0028 and was rejected at p = 0.006; at
    32 it integrates to 1.0013 and passes (the error halves with the points:
    quadrature, not the sampler).

    The stock BSDFAdapter drops samples of zero weight; a shadowed texel has
    zero BTF where the sampler does put density, so here a sample counts
    whenever it is valid (pdf > 0), whatever its weight.
    """
    def query(n):
        return interaction(np.full((n, 2), uv), np.repeat([view], n, 0))

    def sample_functor(sample, *args):
        n = dr.width(sample)
        bs, _ = bsdf.sample(CTX, query(n), sample[0], mi.Point2f(sample[1], sample[2]))
        return bs.wo, dr.select(bs.pdf > 0, mi.Float(1.0), 0.0)

    def pdf_functor(wo, *args):
        return bsdf.pdf(CTX, query(dr.width(wo)), wo)

    test = ChiSquareTest(domain=SphericalDomain(), sample_func=sample_functor,
                         pdf_func=pdf_functor, sample_dim=3, sample_count=sample_count,
                         res=71, ires=ires)
    return test.run(significance_level=0.01, quiet=True), test


@pytest.mark.parametrize("view", [[0, 0, 1.0],
                                  pytest.param([0.6, -0.3, 0.7416198], marks=pytest.mark.slow),
                                  pytest.param(GRAZING, marks=pytest.mark.slow)],
                         ids=["normal", "oblique", "grazing"])
def test_chi2_passes_on_the_learned_density(sampled_model, view):
    ok, test = _chi2(make_bsdf(sampled_model), np.float32(view))
    assert ok, test.messages
    # every bin is on the hemisphere: the density integrates to 1
    assert 0.97 < test.pdf_sum[0] <= 1.01


@pytest.mark.parametrize("bins,bands", [(1, 1), (3, 1), (4, 4)])
@pytest.mark.slow
def test_chi2_passes_on_other_bin_counts(bins, bands):
    """One bin is the cosine itself; an odd count puts bin edges off the square's centre;
    as many bands as rows is the full histogram."""
    ok, test = _chi2(make_bsdf(histogram(fresh_model(), seed=2, bins=bins, bands=bands)),
                     np.float32([0.6, -0.3, 0.7416198]), sample_count=200_000)
    assert ok, test.messages


@pytest.mark.parametrize("bands", [1, 2], ids=["one band", "two bands"])
@pytest.mark.slow
def test_chi2_rejects_bin_masses_off_by_20_percent(monkeypatch, bands):
    """The test has power: the bins' density scaled by 1.2 in ``pdf`` (sampling
    unchanged; both the row and the column factor scaled) is rejected."""
    bsdf = make_bsdf(histogram(fresh_model(), bands=bands))
    real = importance_sampler.select_bin
    monkeypatch.setattr(importance_sampler, "select_bin", lambda *a: 1.2 * real(*a))
    ok, test = _chi2(bsdf, np.float32([0.6, -0.3, 0.7416198]))
    assert not ok


@pytest.mark.parametrize("bands", [1, 2], ids=["one band", "two bands"])
@pytest.mark.slow
def test_pdf_is_the_bin_mass_relative_to_the_cosine(bands):
    """At a bin's centre the density is cos/pi (c + (1 - c) N^2 P_b), P_b a row's softmax
    of the logits times the column softmax of the row's band, recomputed here with numpy."""
    model = histogram(fresh_model(), bins=4, bands=bands)
    s = model.sampler
    n = 4
    centres = np.float32([[(i + 0.5) / n, (j + 0.5) / n] for j in range(n) for i in range(n)])
    light = mi.warp.square_to_cosine_hemisphere(pt2(centres))
    view = vec3(np.repeat([[0.2, 0.1, 0.9747]], n * n, 0))
    feats = model.lookup(pt2(np.full((n * n, 2), 0.4)), view)
    logits = np.stack([to_np(x) for x in s.logits(feats, view)], 1)[0]

    def softmax(x):
        e = np.exp(x - x.max())
        return e / e.sum()
    # bin b = iy n + ix, the order of `centres`
    rows = softmax(logits[:n])
    cols = [softmax(logits[k:k + n]) for k in range(n, len(logits), n)]
    assert len(cols) == bands
    p = np.concatenate([rows[iy] * cols[iy // (n // bands)] for iy in range(n)])
    np.testing.assert_allclose(np.exp([to_np(x)[0] for x in s.log_probs(feats, view)]), p,
                               rtol=1e-5)
    got = to_np(s.pdf(s(feats, view), view, light))
    z = to_np(light)[:, 2]
    c = s.cfg.cosine_share
    assert c == 0.05                                      # the default share
    np.testing.assert_allclose(got, z / math.pi * (c + (1 - c) * n * n * p), rtol=1e-5)


def test_walk_picks_by_mass_and_reuses_the_sample():
    """walk(): the first bin whose cumulative mass exceeds u S, zero-mass bins never
    picked, and u's position inside the chosen bin's share, uniform in [0, 1)."""
    masses = [mi.Float(0.0), mi.Float(1.0), mi.Float(0.0), mi.Float(3.0)]
    hist = importance_sampler.Histogram(masses, mi.Float(4.0))
    u = mi.Float([0.0, 0.1, 0.2499, 0.25, 0.625, 0.9999999, 1.0])
    chosen, rest = importance_sampler.walk(hist, u)
    assert list(to_np(chosen)) == [1, 1, 1, 3, 3, 3, 3]
    np.testing.assert_allclose(to_np(rest)[:6], [0.0, 0.4, 0.9996, 0.0, 0.5, 1.0],
                               atol=1e-5)
    assert np.all(to_np(rest) < 1.0) and np.all(to_np(rest) >= 0.0)
    # many uniform u: bins by mass, the reused sample uniform inside each
    n = 1 << 16
    u = mi.Float((np.arange(n) + 0.5) / n)
    chosen, rest = (to_np(x) for x in importance_sampler.walk(hist, u))
    np.testing.assert_allclose(np.bincount(chosen, minlength=4) / n, [0, 0.25, 0, 0.75],
                               atol=1e-4)
    for b in (1, 3):
        hist_b, _ = np.histogram(rest[chosen == b], bins=8, range=(0, 1))
        np.testing.assert_allclose(hist_b / hist_b.sum(), 1 / 8, atol=2e-3)


def _queries(n, seed):
    rng = np.random.default_rng(seed)
    views = random_dirs(n, seed)
    views[: n // 8] = np.float32(GRAZING)            # grazing views included
    return (interaction(rng.random((n, 2)) * 5 - 2, views),
            mi.Float(rng.random(n).astype(np.float32)), pt2(rng.random((n, 2))))


@pytest.mark.slow
def test_weight_times_pdf_is_eval_and_pdf_is_consistent(sampled_model):
    bsdf = make_bsdf(sampled_model)
    si, s1, s2 = _queries(8192, 7)
    bs, weight = bsdf.sample(CTX, si, s1, s2)
    value, pdf = bsdf.eval_pdf(CTX, si, bs.wo)
    value, pdf, weight, bs_pdf = to_np(value), to_np(pdf), to_np(weight), to_np(bs.pdf)
    np.testing.assert_allclose(bs_pdf, to_np(bsdf.pdf(CTX, si, bs.wo)), rtol=1e-5, atol=1e-7)
    np.testing.assert_allclose(pdf, bs_pdf, rtol=1e-5, atol=1e-7)
    ok = bs_pdf > 0
    assert 0.5 < ok.mean() and np.any(np.abs(value[ok]) > 0)
    np.testing.assert_allclose(weight[ok] * bs_pdf[ok, None], value[ok], rtol=1e-3, atol=1e-6)
    assert np.all(weight[~ok] == 0)
    # the sampling is the bins', not the cosine's
    wo = to_np(bs.wo)
    assert np.abs(bs_pdf[ok] - wo[ok, 2] / math.pi).max() > 0.1


@pytest.mark.parametrize("sampling", ["learned", "cosine"])
@pytest.mark.slow
def test_eval_pdf_sample_is_eval_pdf_then_sample(sampled_model, sampling):
    """The one-call override ``neubtf_path`` dispatches to (one lookup, one sampler
    evaluation) gives what the two calls give, emitter directions below the horizon
    included."""
    bsdf = make_bsdf(sampled_model, importance=sampling)
    si, s1, s2 = _queries(4096, 11)
    wo = random_dirs(4096, 12)
    wo[::5, 2] *= -1
    wo = vec3(wo)
    value, pdf, bs, weight = bsdf.eval_pdf_sample(CTX, si, wo, s1, s2)
    value2, pdf2 = bsdf.eval_pdf(CTX, si, wo)
    bs2, weight2 = bsdf.sample(CTX, si, s1, s2)
    for a, b in ((value, value2), (pdf, pdf2), (bs.wo, bs2.wo), (bs.pdf, bs2.pdf),
                 (weight, weight2)):
        np.testing.assert_allclose(to_np(a), to_np(b), rtol=1e-6, atol=1e-7)
    assert np.any(to_np(pdf) > 0) and np.any(to_np(value) > 0)


def test_learned_is_the_default_and_cosine_a_choice(sampled_model):
    si, s1, s2 = _queries(512, 3)
    learned = make_bsdf(sampled_model)
    cosine = make_bsdf(sampled_model, importance="cosine")
    assert "importance = learned" in str(learned) and "importance = cosine" in str(cosine)
    bs, _ = cosine.sample(CTX, si, s1, s2)
    wo = to_np(bs.wo)
    np.testing.assert_allclose(to_np(bs.pdf), wo[:, 2] / math.pi, rtol=1e-5, atol=1e-7)


def test_importance_mode_samples_the_cosine_consistently(sampled_model):
    """In Importance mode the sampled side is the view, which the sampler cannot sample:
    sample and pdf both fall back to the cosine, and agree."""
    bsdf = make_bsdf(sampled_model)
    ctx = mi.BSDFContext(mi.TransportMode.Importance)
    si, s1, s2 = _queries(1024, 4)
    bs, _ = bsdf.sample(ctx, si, s1, s2)
    wo = to_np(bs.wo)
    np.testing.assert_allclose(to_np(bs.pdf), wo[:, 2] / math.pi, rtol=1e-5, atol=1e-7)
    np.testing.assert_allclose(to_np(bsdf.pdf(ctx, si, bs.wo)), to_np(bs.pdf), rtol=1e-6)


@pytest.mark.slow
def test_hostile_inputs_give_no_nan_and_bounded_weights(sampled_model):
    bsdf = make_bsdf(sampled_model)
    views = np.float32([[0, 0, 1], [1, 0, 1e-7], [1, 0, 0], [0.3, 0.2, -0.9], [np.nan, 0, 1],
                        [0, 0, 0], [1e30, 0, 1], [0.999, 0, 0.0447]])
    s2 = np.float32([[0, 0], [1 - 2**-24, 0.5], [0.5, 1 - 2**-24], [0.999999, 0.999999]])
    n = len(views) * len(s2) * 2
    v = np.repeat(views, len(s2) * 2, 0)
    u2 = np.tile(np.repeat(s2, 2, 0), (len(views), 1))
    u1 = np.tile(np.float32([0.01, 0.99]), len(views) * len(s2))   # cosine / the bins
    uv = np.tile(np.float32([[0.3, 0.3], [1e6, -3.5]]), (n // 2, 1))
    si = interaction(uv, v)
    bs, weight = bsdf.sample(CTX, si, mi.Float(u1), pt2(u2))
    value, pdf = bsdf.eval_pdf(CTX, si, bs.wo)
    for name, a in (("weight", weight), ("pdf", bs.pdf), ("eval", value), ("eval_pdf", pdf),
                    ("wo", bs.wo)):
        assert np.all(np.isfinite(to_np(a))), name
    rho_bound = math.pi / sampled_model.sampler.cfg.cosine_share
    w, p = to_np(weight), to_np(bs.pdf)
    rho, _ = sampled_model.reflectance(si.uv, bs.wo, si.wi)
    assert np.all(w <= rho_bound * to_np(rho) + 1e-6)
    assert np.all(p[v[:, 2] <= 0] == 0)         # views below or at the horizon


def test_weights_file_round_trip_and_no_sampler(sampled_model, small_model, tmp_path):
    path = weights.save(sampled_model, tmp_path / "s.npz")
    loaded = weights.load(path)
    assert loaded.sampler is not None and loaded.sampler.cfg == sampled_model.sampler.cfg
    for (a, b), (c, d) in zip(loaded.sampler.layers(), sampled_model.sampler.layers()):
        assert np.array_equal(a, c) and np.array_equal(b, d)
    assert loaded.float_count == (NeuralBTF(sampled_model.cfg).float_count
                                  + sampled_model.sampler.float_count)
    si, s1, s2 = _queries(256, 9)
    a, _ = make_bsdf(sampled_model).sample(CTX, si, s1, s2)
    b, _ = make_bsdf(loaded).sample(CTX, si, s1, s2)
    assert np.array_equal(to_np(a.wo), to_np(b.wo))
    # a file without a sampler samples the cosine, refuses 'learned'
    import json
    old = tmp_path / "none.npz"
    weights.save(small_model, old)
    with np.load(old) as npz:
        arrays = dict(npz)
    header = json.loads(arrays["header"].tobytes())
    plain = weights.load(old)
    assert header["sampler"] is None and plain.sampler is None
    assert "importance = cosine" in str(make_bsdf(plain))
    with pytest.raises(Exception, match="'importance' is 'learned'.*no sampler"):
        make_bsdf(plain, importance="learned")
    with pytest.raises(Exception, match="'importance' must be one of"):
        make_bsdf(sampled_model, importance="ggx")
    # a sampler header without its arrays is named
    header["sampler"] = SamplerConfig().to_dict()
    arrays["header"] = np.frombuffer(json.dumps(header).encode(), np.uint8)
    np.savez(old, **arrays)
    with pytest.raises(weights.WeightsError, match="missing arrays.*sampler.mlp"):
        weights.load(old)


def test_a_sampler_of_another_kind_is_named(tmp_path):
    """A weights file whose sampler record names a kind this package does not have."""
    import json
    path = weights.save(histogram(fresh_model()), tmp_path / "lobes.npz")
    with np.load(path) as npz:
        arrays = dict(npz)
    header = json.loads(arrays["header"].tobytes())
    header["sampler"] = {"kind": "lobes", "hidden": 16, "depth": 2, "cosine_share": 0.1}
    arrays["header"] = np.frombuffer(json.dumps(header).encode(), np.uint8)
    np.savez(path, **arrays)
    with pytest.raises(weights.WeightsError) as err:
        weights.load(path)
    message = str(err.value)
    assert str(path) in message and "kind 'lobes' is not supported" in message
    assert "\n" not in message


def test_bad_sampler_settings_are_named():
    with pytest.raises(ValueError, match="cosine_share"):
        SamplerConfig(cosine_share=0.0)
    with pytest.raises(ValueError, match="bands=3 must divide bins=8"):
        SamplerConfig(bands=3)
    with pytest.raises(ValueError, match="bins"):
        SamplerConfig(bins=0)
    with pytest.raises(ValueError, match="lr_final"):
        SamplerOptions(lr_final=0.0)


def directional_model():
    """A random BTF with a strong light dependence (a decoder whose output layer is
    scaled up)."""
    model = fresh_model()
    layers = model.decoder.layers()
    w, b = layers[-1]
    layers[-1] = (w * 6, b)
    model.decoder.set_layers(layers)
    return model


@pytest.mark.slow
def test_training_beats_the_cosine_on_a_directional_btf(capsys):
    """The trained sampler needs fewer samples than the cosine, and more steps need
    fewer still; the progress bar shows the variance gain, which the loop measures on
    its fixed queries and which agrees with the gain measured by sampling."""
    model = directional_model()
    cfg = SamplerConfig(bins=4, seed=1)
    fit_sampler(model, SamplerOptions(steps=5, batch_size=2048, seed=1), cfg)
    short = relative_variance(model, 64, 128)
    result = fit_sampler(model, SamplerOptions(steps=100, batch_size=2048, seed=1), cfg,
                         eval_every=50, progress=True)
    long = relative_variance(model, 64, 128)
    assert long["cosine"] == pytest.approx(short["cosine"])       # the BTF is frozen
    assert long["learned"] < 0.7 * long["cosine"], long
    assert long["learned"] < 0.8 * short["learned"], (short, long)
    gains = result.history["variance_gain"]
    assert [s for s, _ in gains] == [50, 100]
    assert "f/pdf variance gain=" in capsys.readouterr().err
    sampled = relative_variance(model, 256, 256)
    assert gains[-1][1] == pytest.approx(sampled["cosine"] / sampled["learned"], rel=0.15)
    assert result.info["sampler"]["variance_gain"] == gains[-1][1]


@pytest.mark.slow
def test_interrupted_training_resumes_exactly(small_model, tmp_path):
    """Interrupted after its checkpoint at step 3 and resumed: the weights of a straight run."""
    opts = SamplerOptions(steps=6, batch_size=1024, seed=2)
    out_a, out_b = tmp_path / "a.npz", tmp_path / "b.npz"
    fit_sampler(small_model, opts, output=out_a)
    ref = weights.load(out_a).sampler.layers()
    stop = stop_at(3, KeyboardInterrupt)
    with pytest.raises(KeyboardInterrupt):
        fit_sampler(small_model, opts, output=out_b, checkpoint_every=3, callback=stop)
    assert sampler_checkpoint_path(out_b).exists() and not out_b.exists()
    result = fit_sampler(small_model, opts, output=out_b, checkpoint_every=3)
    assert result.info["sampler"]["resumed_from"] == 3
    assert not sampler_checkpoint_path(out_b).exists()
    for (a, b), (c, d) in zip(weights.load(out_b).sampler.layers(), ref):
        assert np.array_equal(a, c) and np.array_equal(b, d)
    # another run's checkpoint is refused, not silently continued
    with pytest.raises(KeyboardInterrupt):
        fit_sampler(small_model, opts, output=out_b, checkpoint_every=3, callback=stop)
    with pytest.raises(ValueError, match="different run"):
        fit_sampler(small_model, SamplerOptions(steps=6, batch_size=1024, seed=3), output=out_b)


@pytest.mark.slow
def test_cli_adds_a_sampler_without_data_and_never_clobbers(small_model, tmp_path, capsys,
                                                            tiny_gate):
    """(--force: whether a sampler pays is tests/test_sampler_gain.py's.)"""
    from neubtf_mi.cli import main
    src = weights.save(small_model, tmp_path / "m.npz")
    before = src.read_bytes()
    out = tmp_path / "m_s.npz"
    args = ["train-sampler", str(src), "-o", str(out), "--steps", "3", "--set", "sampler.batch_size=512",
            "--no-progress", "--set", "sampler.force=true"]
    assert main(args) == 0
    assert src.read_bytes() == before                       # the input is left alone
    assert weights.load(out).sampler.cfg.cosine_share == 0.05   # the default
    assert "relative variance" in capsys.readouterr().out
    assert main(args) == 1                                  # an existing output is refused
    assert "already exists" in capsys.readouterr().err
    assert main(["info", str(out)]) == 0
    assert "sampler: learned (8 × 8 bins, row × column)" in capsys.readouterr().out
    # a material with a sampler: another output gets a new one, the input is untouched
    sampled = out.read_bytes()
    again = tmp_path / "m_again.npz"
    assert main(["train-sampler", str(out), "-o", str(again)] + args[4:]) == 0
    err = capsys.readouterr().err
    assert f"{out} has a sampler; {again} gets a new one ({out} is left as it is)" in err
    assert "replacing" not in err and out.read_bytes() == sampled
    assert main(["train-sampler", str(again), "-o", str(again)] + args[4:]) == 0
    assert f"{again}: replacing its sampler" in capsys.readouterr().err
    assert weights.load(again).info["sampler"]["image_gain"]["scenes"].keys() == {
        "sky", "sky+lamp"}
    custom = tmp_path / "m_c.npz"
    assert main(args[:3] + [str(custom)] + args[4:] + ["--set", "sampler.cosine_share=0.25",
                                                       "--set", "sampler.bins=6",
                                                       "--set", "sampler.hidden=8"]) == 0
    cfg = weights.load(custom).sampler.cfg
    assert (cfg.cosine_share, cfg.bins, cfg.hidden, cfg.n_out) == (0.25, 6, 8, 12)
    banded = tmp_path / "m_b.npz"
    assert main(args[:3] + [str(banded)] + args[4:] + ["--set", "sampler.bands=2"]) == 0
    assert weights.load(banded).sampler.cfg.n_out == 24
    assert main(["info", str(banded)]) == 0
    assert "(8 × 8 bins, row × column, 2 bands of rows)" in capsys.readouterr().out
    assert main(args[:3] + [str(tmp_path / "z.npz")] + args[4:] + ["--set", "sampler.bands=3"]) == 1
    assert "bands=3 must divide bins=8" in capsys.readouterr().err
    assert not (tmp_path / "z.npz").exists()


@pytest.mark.slow
def test_renders_with_the_learned_sampler(sampled_model):
    """path, prb and neubtf_path render it, unbiased w.r.t. the cosine."""
    from neubtf_mi.render.bsdf import in_memory
    from neubtf_mi.render.driver import render
    means = {}
    for integ, sampling in (("path", "learned"), ("prb", "learned"), ("neubtf_path", "learned"),
                            ("neubtf_path", "cosine")):
        scene = mi.load_dict({
            "type": "scene", "integrator": {"type": integ, "max_depth": 2},
            "sensor": {"type": "perspective", "fov": 30,
                       "to_world": mi.ScalarTransform4f().look_at(origin=[0, -1, 2],
                                                                   target=[0, 0, 0], up=[0, 0, 1]),
                       "film": {"type": "hdrfilm", "width": 16, "height": 16},
                       "sampler": {"type": "independent", "sample_count": 32}},
            "env": {"type": "constant"},
            "plane": {"type": "rectangle", "bsdf": {"type": "neubtf", "importance": sampling,
                                                    "weights": in_memory(sampled_model)}}})
        image, _ = render(scene)
        a = np.asarray(image)
        assert np.all(np.isfinite(a)) and a.mean() > 0
        means[integ, sampling] = a.mean()
    ref = means["neubtf_path", "cosine"]
    for key, m in means.items():
        assert m == pytest.approx(ref, rel=0.03), means


def test_shipped_glossy_materials_carry_a_sampler_and_preview_uses_it():
    """After retraining a shipped material, rerun
    ``python scripts/shipped_materials.py --sampler --presets bumps,grooves,bricks``.
    Every shipped sampler was measured to pay in image space (``--gate-samplers``)."""
    from pathlib import Path
    root = Path(__file__).resolve().parents[1]
    for name in ("bumps", "bricks", "grooves"):
        header = weights.read(root / "scenes/materials" / f"{name}.npz")[0]
        assert header["sampler"] is not None
    for path in sorted((root / "scenes/materials").glob("*.npz")):
        header = weights.read(path)[0]
        if header["sampler"] is not None:
            gain = header["info"]["sampler"]["image_gain"]
            assert gain["pays"] and all(m["gain"] >= 1 for m in gain["scenes"].values()), path
    scene = mi.load_file(str(root / "scenes/preview.xml"), res=8, spp=1)
    assert any("importance = learned" in str(s.bsdf()) for s in scene.shapes())


@pytest.mark.slow
def test_train_with_sampler_writes_both_phases(tmp_path, tiny_gate, capsys):
    from neubtf_mi.cli import main
    from helpers import make_dataset
    data = make_dataset(tmp_path / "ds", n_pairs=4)
    out = tmp_path / "m.npz"
    argv = ["train", str(data), "-o", str(out), "--steps", "3", "--set", "train.batch_size=256",
            "--every", "3", "--sampler", "--set", "sampler.steps=3",
            "--set", "sampler.batch_size=256", "--no-progress"]
    assert main(argv + ["--set", "sampler.force=true"]) == 0
    model = weights.load(out)
    assert model.sampler is not None
    assert model.info["trained_by"] == "neubtf train"           # the BTF phase's record kept
    assert model.info["sampler"]["options"]["steps"] == 3
    assert "image_gain" in model.info["sampler"]
    # without --sampler-force the phase gates it as train-sampler does
    assert main(argv + ["--overwrite"]) == 0
    model = weights.load(out)
    text = capsys.readouterr().out
    kept = model.sampler is not None
    assert ("sampler attached" if kept else "WITHOUT the sampler") in text
    assert model.info["trained_by"] == "neubtf train"
    assert ("sampler" in model.info) == kept and ("sampler_refused" in model.info) != kept
