"""Mitsuba's default (symbolic) mode renders what wavefront renders, through literal weights.

Under plain ``mi.render`` with a stock integrator, Dr.Jit records the BSDF
dispatch as a symbolic call; there the networks' weights are traced as
literals (``neubtf_mi.model.mlp``, "literal weights"). These tests hold that
path to the same image as the weights-in-a-buffer path and as wavefront, and
check that it is the path taken (a silent fallback would be slow, a silent
change of function would be wrong).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import mitsuba as mi

from neubtf_mi.variant import ensure_variant, is_llvm

ensure_variant()
#: Literal weights are the LLVM backend's remedy (CUDA keeps the matvec: model/mlp.py).
LLVM = is_llvm()

import drjit as dr  # noqa: E402
from helpers import count_calls  # noqa: E402

import neubtf_mi  # noqa: E402
from neubtf_mi.model import mlp  # noqa: E402
from neubtf_mi.model.neural_btf import NeuralBTF  # noqa: E402
from neubtf_mi.render import active_packets  # noqa: E402
from neubtf_mi.render.driver import render  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
BUMPS = ROOT / "scenes" / "materials" / "bumps.npz"


def plane(weights=BUMPS, **bsdf):
    return mi.load_dict({
        "type": "scene",
        "sensor": {"type": "perspective", "fov": 40,
                   "to_world": mi.ScalarTransform4f().look_at(origin=[0, -1.1, 1.1],
                                                              target=[0, 0, 0], up=[0, 0, 1]),
                   "sampler": {"type": "independent", "sample_count": 4},
                   "film": {"type": "hdrfilm", "width": 24, "height": 24,
                            "rfilter": {"type": "box"}}},
        "env": {"type": "constant", "radiance": {"type": "rgb", "value": [1, 1, 1]}},
        "lamp": {"type": "point", "position": [0.5, -0.5, 1.5],
                 "intensity": {"type": "rgb", "value": [3, 3, 3]}},
        "plane": {"type": "rectangle",
                  "bsdf": {"type": "neubtf", "weights": str(weights), **bsdf}}})


@pytest.fixture
def count_literal(monkeypatch):
    """How often the networks were traced with literal weights."""
    return count_calls(monkeypatch, mlp, "_literal_forward")


@pytest.mark.parametrize("integrator", ["path", pytest.param("prb", marks=pytest.mark.slow)])
def test_symbolic_takes_literal_weights_and_renders_the_buffer_image(integrator, count_literal,
                                                                     monkeypatch):
    scene = plane()
    integ = mi.load_dict({"type": integrator, "max_depth": 3})
    literal, _ = render(scene, mode="symbolic", seed=5, integrator=integ)
    assert bool(count_literal) == LLVM, "literal weights: LLVM's symbolic calls only"
    monkeypatch.setattr(mlp, "LITERALS_IN_CALLS", False)
    buffer, _ = render(scene, mode="symbolic", seed=5, integrator=integ)
    literal, buffer = np.asarray(literal), np.asarray(buffer)
    assert buffer.mean() > 0.05
    assert np.abs(literal - buffer).max() <= 1e-5 * buffer.mean()


@pytest.mark.parametrize("integrator", ["path", "prb"])
@pytest.mark.slow
def test_symbolic_runs_the_bsdf_in_active_packets_only_and_renders_the_same(integrator,
                                                                            monkeypatch):
    """In a symbolic call on LLVM the BSDF's work is the body of a loop of at most one
    iteration (render/active_packets.py), which skips packets without an active lane.
    The image is the one without the loop, to the bit; wavefront never takes it."""
    wrapped = count_calls(monkeypatch, active_packets, "where_active")
    scene = plane()
    integ = mi.load_dict({"type": integrator, "max_depth": 3})
    render(scene, mode="wavefront", seed=5, integrator=integ)
    assert not wrapped
    skipping, _ = render(scene, mode="symbolic", seed=5, integrator=integ)
    assert bool(wrapped) == LLVM
    monkeypatch.setattr(active_packets, "applies", lambda *inputs: False)
    plain, _ = render(scene, mode="symbolic", seed=5, integrator=integ)
    skipping, plain = np.asarray(skipping), np.asarray(plain)
    assert plain.mean() > 0.05
    assert np.array_equal(skipping, plain)


@pytest.mark.slow
def test_wavefront_never_takes_literal_weights(count_literal):
    render(plane(), mode="wavefront", seed=5,
           integrator=mi.load_dict({"type": "path", "max_depth": 3}))
    assert not count_literal


@pytest.mark.slow
def test_symbolic_and_wavefront_agree_in_the_mean():
    """Same estimator, other seeds' noise: the means agree (a symbolic path that fell
    back to another function, a constant lod or no parallax, would not)."""
    scene = plane(lod="1.5")
    integ = mi.load_dict({"type": "path", "max_depth": 3})
    sym, _ = render(scene, spp=128, mode="symbolic", seed=1, integrator=integ)
    wav, _ = render(scene, spp=128, mode="wavefront", seed=2, integrator=integ)
    flat, _ = render(plane(lod="1.5", parallax=False), spp=128, mode="symbolic", seed=1,
                     integrator=integ)
    sym, wav, flat = (blocks(np.asarray(a, np.float64)) for a in (sym, wav, flat))
    assert abs(sym.mean() / wav.mean() - 1) < 0.01
    same, other = rel_rmse(sym, wav), rel_rmse(flat, wav)
    # Seeds' noise only, against what losing one effect (parallax) does to the image.
    print(same, other)
    assert same < 0.5 * other, (same, other)


@pytest.mark.slow
def test_the_visibility_module_renders_the_same_in_either_mode(tmp_path):
    """A material with ModelConfig.visibility (one lookup of two pyramids, a third MLP):
    symbolic with active packets renders what it renders without them, to the bit, and
    what wavefront renders in the mean; the factor darkens the decoder's image."""
    from neubtf_mi.model import weights
    bumps = weights.load(BUMPS)
    model = NeuralBTF.create(bumps.cfg.replace(visibility=True))
    model.set_params(bumps.params())          # bumps' decoder and offset, a new factor
    model.lod_range = bumps.lod_range
    path = weights.save(model, tmp_path / "shadowed.npz")
    integ = mi.load_dict({"type": "path", "max_depth": 3})
    sym, _ = render(plane(path), spp=64, mode="symbolic", seed=1, integrator=integ)
    with pytest.MonkeyPatch.context() as m:
        m.setattr(active_packets, "applies", lambda *inputs: False)
        plain, _ = render(plane(path), spp=64, mode="symbolic", seed=1, integrator=integ)
    wav, _ = render(plane(path), spp=64, mode="wavefront", seed=2, integrator=integ)
    alone, _ = render(plane(), spp=64, mode="wavefront", seed=2, integrator=integ)
    sym, plain, wav, alone = (np.asarray(a, np.float64) for a in (sym, plain, wav, alone))
    assert np.array_equal(sym, plain)
    assert abs(sym.mean() / wav.mean() - 1) < 0.02
    assert 0.3 < wav.mean() / alone.mean() < 0.97      # sigmoid(2 + ...) ~ 0.88 at the start


def blocks(img, k=6):
    h, w, c = img.shape
    return img[:h // k * k, :w // k * k].reshape(h // k, k, w // k, k, c).mean(axis=(1, 3))


def rel_rmse(a, ref):
    return float(np.sqrt(np.mean((a - ref) ** 2)) / ref.mean())


def halve_decoder_weights(scene) -> None:
    """Scale the decoder MLP's weights by 0.5 through ``SceneParameters`` (traverse + update)."""
    params = mi.traverse(scene)
    key = next(k for k in params.keys() if k.endswith("decoder.mlp"))
    params[key] = params[key] * 0.5
    params.update()


@pytest.mark.slow
def test_a_changed_weight_is_seen_by_the_next_symbolic_render():
    """The literal copy follows parameter updates (mi.traverse + update)."""
    scene = plane()
    integ = mi.load_dict({"type": "path", "max_depth": 2})
    before = np.asarray(render(scene, mode="symbolic", seed=3, integrator=integ)[0])
    halve_decoder_weights(scene)
    after = np.asarray(render(scene, mode="symbolic", seed=3, integrator=integ)[0])
    wavefront = np.asarray(render(scene, mode="wavefront", seed=3, integrator=integ)[0])
    assert np.abs(after - before).mean() > 1e-3 * before.mean()
    assert np.abs(after - wavefront).mean() < 0.05 * wavefront.mean()


@pytest.mark.parametrize("integrator", ["path", "prb"])
@pytest.mark.slow
def test_a_frozen_render_replays_the_plain_image_and_follows_a_weight_change(
        integrator, one_thread, monkeypatch):
    """``mi.render`` under ``dr.freeze`` (docs/rendering.md, "Rendering a scene again"):
    the second call replays the recording without tracing the material, with the plain
    render's image, and a weight update through ``SceneParameters`` records again, so
    the literal weights in the kernel (model/mlp.py) do not go stale."""
    traces = count_calls(monkeypatch, NeuralBTF, "lookup")
    scene = plane()
    integ = mi.load_dict({"type": integrator, "max_depth": 2})
    frozen = dr.freeze(lambda scene, integ, seed: mi.render(scene, integrator=integ, seed=seed))

    plain = np.asarray(mi.render(scene, integrator=integ, seed=3))
    first = np.asarray(frozen(scene, integ, dr.opaque(mi.UInt32, 3)))
    traces.clear()
    again = np.asarray(frozen(scene, integ, dr.opaque(mi.UInt32, 3)))
    assert plain.mean() > 0.05
    assert not traces, "the second frozen call traced the material: it did not replay"
    assert np.array_equal(first, plain) and np.array_equal(again, plain)
    halve_decoder_weights(scene)
    changed = np.asarray(frozen(scene, integ, dr.opaque(mi.UInt32, 3)))
    assert np.abs(changed - plain).mean() > 1e-3 * plain.mean()
    assert np.array_equal(changed, np.asarray(mi.render(scene, integrator=integ, seed=3)))
    assert frozen.n_recordings == 2


@pytest.mark.slow
def test_weights_with_gradients_take_the_buffer(monkeypatch):
    """Differentiable rendering in the weights keeps the matvec (literals have no
    gradient), in prb's primal pass too, where gradients are suspended: literals there
    would compile a new kernel at every step of an optimisation."""
    literal_nets, buffer_nets = set(), set()
    real = mlp._literal_layers

    def recorded(packed):
        out = real(packed)
        if dr.flag(dr.JitFlag.SymbolicScope):
            (literal_nets if out is not None else buffer_nets).add(id(packed))
        return out
    monkeypatch.setattr(mlp, "_literal_layers", recorded)
    scene = plane()
    model = scene.shapes()[0].bsdf().model
    params = mi.traverse(scene)
    key = next(k for k in params.keys() if k.endswith("decoder.mlp"))
    dr.enable_grad(params[key])
    params.update()
    img = mi.render(scene, params, integrator=mi.load_dict({"type": "prb", "max_depth": 2}),
                    spp=1, seed=0)
    dr.backward(dr.mean(img, axis=None))
    assert id(model.decoder.net) in buffer_nets and id(model.decoder.net) not in literal_nets
    if LLVM:
        assert id(model.offset.net) in literal_nets and id(model.offset.net) not in buffer_nets
    assert dr.any(params[key].grad != 0, axis=None)
