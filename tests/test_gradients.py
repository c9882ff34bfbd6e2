"""The training step's fast backward gives Dr.Jit's own gradients.

``fit.backpropagate(fast=True)`` (GEMM weight gradients, non-atomic pyramid
scatters, packet texel reads) against ``fast=False`` (Dr.Jit's plain autodiff
of the same ``model.query``), for every parameter buffer of every poster
configuration, with parallax and a per-query level of detail.
"""

from __future__ import annotations

import drjit as dr
import mitsuba as mi
import numpy as np
import pytest

from neubtf_mi.model import NeuralBTF, gemm_backward, poster_config
from neubtf_mi.model import pyramid as pyramid_mod
from helpers import (GEMM_BACKWARD, HALF_MLP_TOLERANCE, TOLERANCE, above_tolerance, gradients,
                     half_mlp, make_batch, relative_errors)


@pytest.mark.parametrize("config",
                         [1, 5, *(pytest.param(c, marks=pytest.mark.slow) for c in (2, 3, 4))])
def test_fast_backward_matches_autodiff(config):
    model = NeuralBTF.create(poster_config(config, resolution=32, parallax=True, seed=1))
    errs = relative_errors(model, make_batch())
    assert set(errs) == {"decoder.pyramid", "decoder.mlp", "offset.pyramid", "offset.mlp", "loss"}
    bad = above_tolerance(errs)
    assert not bad, f"config {config}: relative gradient errors above their bound: {bad}"


@pytest.mark.parametrize("config,lod", [(4, 1.5), (3, 0.0), (2, 2.25)])
@pytest.mark.slow
def test_fast_backward_constant_lod_no_parallax(config, lod):
    # A constant lod feeds literal zeros (cat) or a fixed level pair (interp)
    # to the MLP; no parallax means no offset module.
    model = NeuralBTF.create(poster_config(config, resolution=16, parallax=False, seed=4,
                                           hidden=16, depth=3))
    errs = relative_errors(model, make_batch(n=2048, lod=lod))
    assert set(errs) == {"decoder.pyramid", "decoder.mlp", "loss"}
    assert not above_tolerance(errs), errs


@GEMM_BACKWARD
@pytest.mark.slow
def test_fast_backward_is_really_used_and_is_deterministic(one_thread, monkeypatch):
    # The custom op is in the graph (not silently the plain path), and two
    # identical backward passes agree bit for bit on one thread.
    model = NeuralBTF.create(poster_config(4, resolution=16, parallax=True, seed=2))
    batch = make_batch(n=1024)
    calls = []
    original = gemm_backward._GemmBackwardMLP.backward

    def spy(self):
        calls.append(len(self.layers))
        original(self)

    monkeypatch.setattr(gemm_backward._GemmBackwardMLP, "backward", spy)
    a = gradients(model, batch, fast=True)
    b = gradients(model, batch, fast=True)
    assert sorted(calls) == [3, 3, 3, 3]          # decoder + offset, twice
    for key in a:
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)


@pytest.mark.slow
def test_packet_texel_reads_match_scalar_reads(monkeypatch):
    # 4-channel texels are read as one packet; its values and its backward
    # (a packet scatter-add) must equal the per-channel path's.
    model = NeuralBTF.create(poster_config(4, resolution=16, parallax=True, seed=6))
    batch = make_batch(n=2048)
    packet = gradients(model, batch, fast=False)
    monkeypatch.setattr(pyramid_mod, "PACKET_TEXELS", False)
    scalar = gradients(model, batch, fast=False)
    for key in packet:
        # float16 MLP gradients (CUDA) are float16 sums (up to 5e-3 of the largest
        # entry apart, measured with mlp.FORCE_HALF)
        atol = (HALF_MLP_TOLERANCE if half_mlp(key) else 1e-6) * np.abs(scalar[key]).max()
        np.testing.assert_allclose(packet[key], scalar[key], rtol=1e-5, atol=atol, err_msg=key)


@GEMM_BACKWARD
def test_rendering_keeps_the_coop_vector_backward():
    # Outside the training step (e.g. in a BSDF under prb) the op is not used.
    assert not gemm_backward.applies()
    with gemm_backward.enabled():
        assert gemm_backward.applies()
        with dr.scoped_set_flag(dr.JitFlag.SymbolicScope, True):
            assert not gemm_backward.applies()
    assert not gemm_backward.applies()


@GEMM_BACKWARD
@pytest.mark.slow
def test_blocked_weight_gradients_on_several_threads(monkeypatch):
    # Batches larger than a block are cut into blocks (the last one ragged)
    # that run on Dr.Jit's thread count: same gradients, and the same bits on
    # every run (the blocks are summed in order, whatever the scheduling).
    monkeypatch.setattr(gemm_backward, "BLOCK", 1000)
    model = NeuralBTF.create(poster_config(1, resolution=16, parallax=True, seed=8))
    batch = make_batch(n=4500)
    threads = dr.thread_count()
    try:
        dr.set_thread_count(2)
        errs = relative_errors(model, batch)
        a = gradients(model, batch, fast=True)["decoder.mlp"]
        b = gradients(model, batch, fast=True)["decoder.mlp"]
    finally:
        dr.set_thread_count(threads)
    assert not above_tolerance(errs), errs
    np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("config", [4, 1])      # packet (4-channel) and scalar texel reads
@pytest.mark.slow
def test_fast_backward_at_real_size(config):
    # Pyramids above Dr.Jit's expand threshold (2^20 floats), as every real
    # material's are: only there does the fast step's scatter (Expand, one
    # copy per thread) compile differently from the reference's (atomics).
    # At the small sizes above both are expanded alike.
    model = NeuralBTF.create(poster_config(config, resolution=512, parallax=True, seed=1,
                                           hidden=16))
    sizes = [m.pyramid.float_count for m in model.modules().values()]
    assert min(sizes) > dr.expand_threshold(), (sizes, dr.expand_threshold())
    threads = dr.thread_count()
    try:
        dr.set_thread_count(2)          # several per-thread copies to reduce
        errs = relative_errors(model, make_batch(n=4096))
    finally:
        dr.set_thread_count(threads)
    bad = {k: e for k, e in errs.items() if not e <= TOLERANCE}
    assert not bad, f"config {config} at 512^2: relative gradient errors above {TOLERANCE}: {bad}"


def test_each_activation_brings_its_own_derivative():
    # ReLU and the sine have theirs; an activation without one is refused by
    # name instead of being differentiated as if it were some other one.
    from drjit import nn
    from neubtf_mi.model.mlp import Sine
    z = [mi.Float([-0.5, 0.25, 2.0])]
    assert np.array(gemm_backward.derivative(nn.ReLU(), z)[0]).tolist() == [0.0, 1.0, 1.0]
    sine = Sine(30.0)
    np.testing.assert_allclose(np.array(gemm_backward.derivative(sine, z)[0]),
                               30.0 * np.cos(30.0 * np.array([-0.5, 0.25, 2.0])), rtol=1e-4,
                               atol=1e-4)
    with pytest.raises(TypeError, match="Tanh"):
        gemm_backward.derivative(nn.Tanh(), z)
