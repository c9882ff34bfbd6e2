"""The MLPs in half precision: the CUDA path of model/mlp.py, run here on the CPU.

On CUDA ``drjit.nn``'s matvec takes float16 only, so there the MLP weights are a
float16 buffer (Adam keeps a float32 master copy). ``mlp.FORCE_HALF`` runs the
same arithmetic on the CPU, where it can be tested.
"""

from __future__ import annotations

import drjit as dr
import mitsuba as mi
import numpy as np
import pytest

from neubtf_mi.model import NeuralBTF, mlp, poster_config
from neubtf_mi.timing import random_queries
from neubtf_mi.train.trainer import train

from helpers import BIT_EXACT, OPTS, Killed, arrays, assert_same, make_dataset, stop_at


@pytest.mark.parametrize("config", [1, 4, 5])
def test_half_precision_model_matches_float32(config, monkeypatch):
    cfg = poster_config(config, resolution=16, parallax=True, seed=2)
    uv, wi, wo, rng = random_queries(2048, seed=1)
    lod = rng.next_float32() * 3
    full = NeuralBTF.create(cfg)
    ref = np.asarray(full.query(uv, wi, wo, lod).numpy())
    monkeypatch.setattr(mlp, "FORCE_HALF", True)
    half = NeuralBTF.create(cfg)
    assert type(half.decoder.net["weights"]) is mi.Float16
    got = np.asarray(half.query(uv, wi, wo, lod).numpy())
    err = np.abs(got - ref).max()
    # float16 rounding of weights and activations (2^-11 relative): close, not equal
    assert 0 < err <= 1e-2 * np.abs(ref).max(), err
    for (w0, b0), (w1, b1) in zip(full.decoder.layers(), half.decoder.layers()):
        assert w1.dtype == np.float32 and w1.shape == w0.shape
        np.testing.assert_allclose(w1, w0, rtol=1e-3, atol=1e-4)
        np.testing.assert_allclose(b1, b0, rtol=1e-3, atol=1e-4)


@BIT_EXACT
@pytest.mark.slow
def test_half_precision_trains_and_resumes_exactly(tmp_path, monkeypatch, one_thread):
    data = make_dataset(tmp_path / "ds")
    monkeypatch.setattr(mlp, "FORCE_HALF", True)
    straight, resumed = tmp_path / "straight.npz", tmp_path / "resumed.npz"
    r = train(data, 4, steps=8, output=straight, eval_every=4, **OPTS)
    loss = [v for _, v in r.history["loss"]]
    assert loss[-1] < loss[0], loss
    assert all(a.dtype == np.float32 for a in arrays(straight).values())
    with pytest.raises(Killed):
        train(data, 4, steps=8, output=resumed, checkpoint_every=4, callback=stop_at(6), **OPTS)
    r = train(data, 4, steps=8, output=resumed, checkpoint_every=4, **OPTS)
    assert r.info["resumed_from"] == 4
    # exact only if the checkpoint kept Adam's float32 master of the float16 weights
    assert_same(straight, resumed, 0.0)
