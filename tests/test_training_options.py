"""Model and training options beyond the poster: angular inputs and blur annealing."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import neubtf_mi

neubtf_mi.set_variant()   # $NEUBTF_VARIANT (conftest)

import drjit as dr  # noqa: E402
import mitsuba as mi  # noqa: E402

from neubtf_mi.model import NeuralBTF, poster_config, weights  # noqa: E402
from neubtf_mi.model.config import ModelConfig  # noqa: E402
from neubtf_mi.train import anneal  # noqa: E402
from neubtf_mi.train.trainer import train  # noqa: E402

from helpers import (BIT_EXACT, OPTS, Killed, above_tolerance, arrays,  # noqa: E402
                     make_batch, make_dataset, relative_errors, stop_at)


# -- angular inputs -----------------------------------------------------------
@pytest.mark.parametrize("angular,dec,off", [("xy", 4, 2), ("xyz", 6, 3), ("half", 6, 2)])
def test_angular_inputs_size_the_mlps(angular, dec, off):
    cfg = poster_config(4, resolution=16, angular=angular)
    model = NeuralBTF(cfg)
    assert model.decoder.n_in == cfg.features + dec == cfg.decoder_inputs
    assert model.offset.n_in == cfg.features + off == cfg.offset_inputs


def test_unknown_angular_input_is_named():
    with pytest.raises(ValueError, match="angular"):
        ModelConfig(angular="polar")


def test_half_vector_inputs_are_the_half_vector():
    # The decoder's extra inputs for 'half' end in h.xy of normalize(wi + wo).
    model = NeuralBTF(poster_config(4, resolution=16, angular="half"))
    wi = mi.Vector3f(0.6, 0.0, 0.8)
    wo = mi.Vector3f(0.0, -0.6, 0.8)
    extra = model._pair_inputs(wi, wo)
    h = np.array([0.6, -0.6, 1.6]) / np.linalg.norm([0.6, -0.6, 1.6])
    got = [float(x[0]) for x in extra]
    np.testing.assert_allclose(got, [0.6, 0.0, 0.0, -0.6, h[0], h[1]], atol=1e-6)


@pytest.mark.parametrize("angular", ["xyz", "half"])
@pytest.mark.slow
def test_angular_inputs_keep_the_fast_gradient_exact(angular):
    model = NeuralBTF.create(poster_config(4, resolution=16, parallax=True, seed=1,
                                           angular=angular))
    errs = relative_errors(model, make_batch(n=2048))
    assert not above_tolerance(errs), errs


@pytest.mark.slow
def test_the_visibility_module_keeps_the_fast_gradient_exact():
    model = NeuralBTF.create(poster_config(4, resolution=16, parallax=True, seed=1,
                                           visibility=True))
    errs = relative_errors(model, make_batch(n=2048))
    assert not above_tolerance(errs), errs


@pytest.mark.slow
def test_the_visibility_module_set_on_the_command_line_is_trained(tmp_path):
    """``--set model.visibility=true``: the file holds the module, and training moved it."""
    from neubtf_mi.cli import main
    data = make_dataset(tmp_path / "ds")
    out = tmp_path / "m.npz"
    assert main(["train", str(data), "--steps", "30", "--set", "train.batch_size=1024",
                 "--set", "model.visibility=true",
                 "--no-progress", "-o", str(out)]) == 0
    trained = weights.load(out)
    assert trained.cfg.visibility and trained.visibility is not None
    start = NeuralBTF.create(trained.cfg)          # the same seed: the initial weights
    moved = [np.abs(a - b).max() for (a, _), (b, _) in zip(trained.visibility.layers(),
                                                           start.visibility.layers())]
    assert min(moved) > 1e-4, moved
    assert main(["train", str(data), "--steps", "2", "--set", "train.batch_size=256", "--no-progress",
                 "-o", str(tmp_path / "plain.npz")]) == 0
    assert not weights.load(tmp_path / "plain.npz").cfg.visibility


def test_angular_round_trips_and_old_files_default_to_xy(tmp_path):
    model = NeuralBTF.create(poster_config(4, resolution=16, hidden=16, angular="half"))
    path = weights.save(model, tmp_path / "m.npz")
    again = weights.load(path)
    assert again.cfg.angular == "half"
    uv, wi, wo = mi.Point2f(0.3, 0.7), mi.Vector3f(0.3, 0.1, 0.95), mi.Vector3f(-0.2, 0.4, 0.89)
    a, b = model.eval(uv, wi, wo, 0.0), again.eval(uv, wi, wo, 0.0)
    assert float(a.x[0]) == float(b.x[0]) and float(a.x[0]) != 0.0
    # A weights file written before the option existed has no 'angular' key.
    old = weights.load(Path(__file__).parents[1] / "scenes" / "materials" / "bumps.npz")
    assert old.cfg.angular == "xy"


# -- blur annealing -----------------------------------------------------------
def test_blur_schedule_is_the_first_half_with_decaying_sigma():
    s = anneal.schedule(5000)
    steps, sigmas = list(s), list(s.values())
    assert len(s) == anneal.APPLICATIONS and max(steps) <= 2500 and min(steps) > 0
    assert sigmas[0] == anneal.SIGMA0 and sigmas[-1] == pytest.approx(2.0)   # 8 * 2^(-6/3)
    assert all(a > b for a, b in zip(sigmas, sigmas[1:]))
    assert anneal.schedule(10) == {}          # too short to anneal


def test_periodic_gaussian_matches_an_fft_reference():
    rng = np.random.default_rng(0)
    a = rng.standard_normal((32, 32, 3)).astype(np.float32)
    sigma = 2.0
    got = anneal.gaussian_wrap(a, sigma)
    # Reference: circular convolution with the sampled, normalised, truncated kernel.
    r = int(np.ceil(3 * sigma))
    taps = np.exp(-0.5 * (np.arange(-r, r + 1) / sigma) ** 2)
    taps /= taps.sum()
    k1 = np.zeros(32)
    for i, w in enumerate(taps):
        k1[(i - r) % 32] += w
    K = np.fft.fft(k1)
    ref = np.real(np.fft.ifft2(np.fft.fft2(a, axes=(0, 1)) * (K[:, None] * K[None, :])[..., None],
                               axes=(0, 1)))
    np.testing.assert_allclose(got, ref, atol=1e-5)
    np.testing.assert_allclose(got.mean(axis=(0, 1)), a.mean(axis=(0, 1)), atol=1e-5)
    assert got.std() < 0.5 * a.std()          # it does smooth


@BIT_EXACT
@pytest.mark.slow
def test_trainer_applies_the_blur_and_resume_stays_exact(data, tmp_path, monkeypatch,
                                                         one_thread):
    monkeypatch.setattr(anneal, "APPLICATIONS", 2)        # blurs after steps 4 and 8 of 16
    calls = []
    real = anneal.apply
    monkeypatch.setattr(anneal, "apply",
                        lambda m, o, s: (calls.append(s), real(m, o, s))[1])
    plain, blurred = tmp_path / "plain.npz", tmp_path / "blur.npz"
    train(data, 4, steps=16, output=plain, **OPTS)
    assert calls == []
    train(data, 4, steps=16, output=blurred, blur_anneal=True, **OPTS)
    assert calls == [anneal.SIGMA0, anneal.SIGMA0 * 2 ** (-1 / 3)]
    wp, wb = arrays(plain), arrays(blurred)
    assert any(not np.array_equal(wp[k], wb[k]) for k in wp if "pyramid" in k)
    assert weights.info(blurred)["info"]["training"]["blur_anneal"] is True

    resumed = tmp_path / "resumed.npz"
    with pytest.raises(Killed):
        train(data, 4, steps=16, output=resumed, checkpoint_every=6, callback=stop_at(11),
              blur_anneal=True, **OPTS)
    train(data, 4, steps=16, output=resumed, checkpoint_every=6, blur_anneal=True, **OPTS)
    wr = arrays(resumed)
    for k in wb:
        np.testing.assert_array_equal(wb[k], wr[k], err_msg=k)


# -- losses -------------------------------------------------------------------
def test_log_loss_is_the_poster_loss_of_the_log_encoded_values():
    from neubtf_mi.train.loss import LOSSES, poster_loss
    pred = mi.Color3f([0.1, -0.2], [1.2, 0.0], [0.03, 3.0])
    ref = mi.Color3f([0.0, 0.1], [0.5, 0.2], [0.05, 1.0])
    T = lambda x: np.sign(x) * np.log1p(np.abs(x))
    p, r = np.array(pred.numpy()), np.array(ref.numpy())
    d = T(p) - T(r)
    want = np.mean(np.sum(np.abs(d) + 10 * d * d, axis=0) / 3)
    assert float(LOSSES["log"](pred, ref)[0]) == pytest.approx(want, rel=1e-5)
    assert float(LOSSES["poster"](pred, ref)[0]) == float(poster_loss(pred, ref)[0])
    dd = p - r
    assert float(poster_loss(pred, ref)[0]) == pytest.approx(
        np.mean(np.sum(np.abs(dd) + 10 * dd * dd, axis=0) / 3), rel=1e-5)


def _fitted_constant(loss_fn, target, steps=600, lr=0.02):
    """The constant c minimising ``loss_fn(c, target, wi)`` by Adam (Dr.Jit's own), from
    the target's median: what a network fits to one query's noisy samples (its light
    70° from the normal, where the ``cosine`` loss's weight is not 1)."""
    from drjit.opt import Adam
    t = mi.Vector3f(*[mi.Float(target)] * 3)
    wi = mi.Vector3f(float(np.sin(np.radians(70))), 0, float(np.cos(np.radians(70))))
    opt = Adam(lr=lr)
    opt["c"] = mi.Float(float(np.median(target)))
    for _ in range(steps):
        c = dr.gather(mi.Float, opt["c"], dr.zeros(mi.UInt32, len(target)))
        loss = loss_fn(mi.Vector3f(c, c, c), t, wi)
        dr.backward(loss)
        opt.step()
    return float(opt["c"][0])


def _heavy_tailed_target(n=20000, seed=3):
    """Glossy Monte Carlo noise: most samples miss the highlight (0.02), one in ten
    hits it (0.02 + an exponential of mean 1.5); mean ~0.17, median ~0.02."""
    rng = np.random.default_rng(seed)
    return (0.02 + (rng.random(n) < 0.1) * rng.exponential(1.5, n)).astype(np.float32)


@pytest.mark.slow
def test_the_default_loss_fits_the_mean_of_a_noisy_target_not_its_median():
    from neubtf_mi.train.loss import LOSSES
    from neubtf_mi.train.trainer import TrainOptions
    target = _heavy_tailed_target()
    mean, median = float(target.mean()), float(np.median(target))
    assert mean > 5 * median                            # the case the test is about
    default = LOSSES[TrainOptions().loss]
    assert _fitted_constant(default, target) == pytest.approx(mean, rel=0.01)
    for name in ("mse", "relative", "cosine"):          # the unbiased ones
        assert _fitted_constant(LOSSES[name], target) == pytest.approx(mean, rel=0.01), name
    # The poster's MAE term drags it to the dark side (why it is not the default).
    assert _fitted_constant(LOSSES["poster"], target) < 0.9 * mean


def test_the_cosine_loss_is_the_mse_of_the_reflectance_factor():
    """``cosine`` weighs a residual by ``1 / cos² θ_l`` (``B = ρ cos θ_l``): the MSE
    loss of ``B / cos θ_l``; lights beyond the floor's angle weigh as at the floor."""
    from neubtf_mi.train.loss import COSINE_FLOOR, LOSSES
    cos = np.array([1.0, 0.5, 0.25, 0.01], np.float32)
    wi = mi.Vector3f(np.sqrt(1 - cos ** 2), 0, cos)
    pred = mi.Color3f([0.3, 0.2, 0.1, 0.05], [0.3, 0.2, 0.1, 0.05], [0.1, 0.1, 0.1, 0.1])
    ref = mi.Color3f([0.2, 0.25, 0.0, 0.0], [0.3, 0.1, 0.05, 0.1], [0.1, 0.0, 0.2, 0.1])
    p, r = np.array(pred), np.array(ref)
    c = np.maximum(cos, COSINE_FLOOR)
    expected = LOSSES["mse"](mi.Color3f(p / c), mi.Color3f(r / c))
    assert float(LOSSES["cosine"](pred, ref, wi)[0]) == pytest.approx(float(expected[0]),
                                                                       rel=1e-5)


def test_the_relative_loss_weighs_by_the_prediction_plus_its_constant():
    """``relative``: ``10 d² / 3 / (|mean rgb of pred| + eps)²``, eps ``train.relative_eps``
    (``loss_function``); other losses ignore it; a constant <= 0 is refused by name."""
    from neubtf_mi.train.loss import LOSSES, RELATIVE_EPS, loss_function
    from neubtf_mi.train.trainer import TrainOptions
    pred = mi.Color3f([0.3, 2.0, 0.0], [0.3, 1.0, 0.02], [0.0, 3.0, 0.01])
    ref = mi.Color3f([0.2, 1.0, 0.05], [0.1, 1.5, 0.0], [0.1, 2.0, 0.0])
    p, r = np.array(pred), np.array(ref)
    for eps in (0.05, 0.2, RELATIVE_EPS):     # lobe-relative's, the experiment's, the default
        want = np.mean(np.sum(10 * (p - r) ** 2, axis=0) / 3 / (np.abs(p.mean(0)) + eps) ** 2)
        got = float(loss_function("relative", eps)(pred, ref, None)[0])
        assert got == pytest.approx(want, rel=1e-5), eps
    assert loss_function("relative")(pred, ref)[0] == LOSSES["relative"](pred, ref)[0]
    assert loss_function("mse", 1.0) is LOSSES["mse"]
    assert TrainOptions().relative_eps == RELATIVE_EPS
    for bad in (0.0, -0.1, float("nan")):
        with pytest.raises(ValueError, match="relative_eps"):
            TrainOptions(relative_eps=bad)


def test_unknown_loss_is_named():
    from neubtf_mi.train.trainer import TrainOptions
    with pytest.raises(ValueError, match="loss"):
        TrainOptions(loss="l2")


@pytest.mark.slow
def test_training_with_the_log_loss_learns(data):
    r = train(data, 3, steps=40, eval_every=40, loss="log", **{**OPTS, "lr": 1e-2})
    loss = [v for _, v in r.history["loss"]]
    assert loss[-1] < 0.5 * loss[0] and r.info["training"]["loss"] == "log"


# -- default learning rate ----------------------------------------------------
@pytest.mark.slow
def test_default_learning_rate_follows_the_activation(data, tmp_path):
    from neubtf_mi.train.options import DEFAULT_LR, TrainOptions
    assert TrainOptions().lr is None
    assert TrainOptions().for_config(poster_config(4)).lr == DEFAULT_LR["sine"] == 1e-3
    assert TrainOptions().for_config(poster_config(3)).lr == DEFAULT_LR["relu"] == 3e-3
    assert TrainOptions(lr=0.02).for_config(poster_config(4)).lr == 0.02    # explicit wins
    with pytest.raises(ValueError, match="for_config"):
        TrainOptions().learning_rate(0)
    out = tmp_path / "m.npz"
    train(data, 2, steps=2, output=out, batch_size=512)
    assert weights.info(out)["info"]["training"]["lr"] == 1e-3
