"""``neubtf`` under every stock Mitsuba integrator, and inside Mitsuba's adapters.

One small scene (:func:`neubtf_mi.evaluate.transport.lit_plane`, 16², the shipped
``bumps``: parallax and shadows on). Integrators that solve the same transport
(direct light here) agree with ``path`` in the mean; the AOV-style ones return
what they are for. Each adapter renders once, checked against the bare material.
"""

from pathlib import Path

import drjit as dr
import mitsuba as mi
import numpy as np
import pytest

from neubtf_mi.render.driver import render
from neubtf_mi.evaluate.transport import DIFFUSE, lit_plane, neubtf_material

ROOT = Path(__file__).resolve().parents[1]
BUMPS = neubtf_material(str(ROOT / "scenes" / "materials" / "bumps.npz"))
RES, SPP = 16, 32

#: Integrators solving the same transport as ``path`` (max depth 2: direct light).
SAME_TRANSPORT = {
    "volpath": {"max_depth": 2}, "volpathmis": {"max_depth": 2}, "direct": {},
    "prb": {"max_depth": 2}, "prb_projective": {"max_depth": 2}, "direct_projective": {},
    "ptracer": {"max_depth": 2}, "neubtf_path": {"max_depth": 2},
}


def _render(material, integrator, spp=SPP, seed=0, mode="wavefront"):
    if isinstance(integrator, str):
        integrator = {"type": integrator, "max_depth": 2}
    image, _ = render(lit_plane(material, integrator, res=RES), spp=spp, seed=seed, mode=mode)
    image = np.array(image)
    assert np.all(np.isfinite(image)), f"{integrator['type']}: non-finite pixels"
    return image


@pytest.fixture(scope="module")
def path_image():
    return _render(BUMPS, "path", spp=4 * SPP, seed=1)


@pytest.mark.parametrize("name", sorted(SAME_TRANSPORT))
@pytest.mark.slow
def test_same_transport_agrees_with_path_in_the_mean(name, path_image):
    image = _render(BUMPS, {"type": name, **SAME_TRANSPORT[name]})
    assert image.shape == path_image.shape
    ratio = image.mean(axis=(0, 1)) / path_image.mean(axis=(0, 1))
    assert np.all(np.abs(ratio - 1) < 0.03), f"{name}: mean / path's = {ratio}"


@pytest.fixture(scope="module")
def fitted(tmp_path_factory):
    """A material made by ``fit_images`` (a fresh one fitted to renders of a Lambertian
    plane, tests/lambert_targets.py), written to a file and loaded from it as any other,
    with its ``path`` render."""
    from lambert_targets import fresh, targets_for
    from neubtf_mi.render.fit_images import fit_images
    from neubtf_mi.train.options import FitOptions
    model = fresh()
    out = tmp_path_factory.mktemp("fitted") / "fitted.npz"
    fit_images(model, targets_for(model), FitOptions(steps=30, lr=1e-2, spp=2),
               output=out, eval_every=30, checkpoint_every=30)
    material = neubtf_material(str(out))
    return material, _render(material, "path", spp=4 * SPP, seed=1)


@pytest.mark.parametrize("name", sorted(SAME_TRANSPORT))
def test_a_fitted_material_agrees_with_path_under_every_integrator(name, fitted):
    material, path = fitted
    assert path.mean() > 0.01                      # the fit left a material that reflects
    image = _render(material, {"type": name, **SAME_TRANSPORT[name]})
    ratio = image.mean(axis=(0, 1)) / path.mean(axis=(0, 1))
    assert np.all(np.abs(ratio - 1) < 0.03), f"{name}: mean / path's = {ratio}"


@pytest.mark.slow
def test_aov_moment_and_depth(path_image):
    # Plain mi.render of Mitsuba's aov integrator with symbolic loops and calls
    # off aborts Dr.Jit ("jit_assemble(): dirty variable") even on a stock
    # diffuse plane (Mitsuba 3.9.1, Dr.Jit 1.5.0): render it symbolically.
    aov = _render(BUMPS, {"type": "aov", "aovs": "nn:sh_normal,dd:depth",
                          "integrator": {"type": "path", "max_depth": 2}}, mode="symbolic")
    depth = _render(BUMPS, {"type": "depth"})
    assert aov.shape[-1] == 3 + 3 + 1
    ratio = aov[..., :3].mean() / path_image.mean()
    assert abs(ratio - 1) < 0.03, f"aov's nested path: mean / path's = {ratio}"
    np.testing.assert_allclose(aov[..., 3:6].reshape(-1, 3).mean(0), [0, 0, 1], atol=1e-5)
    # the camera is 3 units from the plane's centre: depths around 3
    assert 2.5 < depth.mean() < 3.5
    np.testing.assert_allclose(aov[..., 6].mean(), depth[..., 0].mean(), rtol=1e-3)
    moment = _render(BUMPS, {"type": "moment", "nested": {"type": "path", "max_depth": 2}})
    mean, second = moment[..., :3], moment[..., 3:6]
    assert abs(mean.mean() / path_image.mean() - 1) < 0.03
    assert np.all(second >= mean ** 2 * (1 - 1e-3) - 1e-7)     # E[x²] >= E[x]²


def _bitmap(array):
    return {"type": "bitmap", "bitmap": mi.Bitmap(np.asarray(array, np.float32)), "raw": True}


@pytest.fixture(scope="module")
def bare():
    return {"neubtf": _render(BUMPS, "path"), "diffuse": _render(DIFFUSE, "path")}


@pytest.mark.slow
def test_twosided_and_blendbsdf_are_exact_on_the_front(bare):
    # Same seed, same sampler use: the front side of twosided is the material itself,
    # and blendbsdf under direct (point-light) lighting the blend of the two images.
    twosided = _render({"type": "twosided", "bsdf": BUMPS}, "path")
    np.testing.assert_allclose(twosided, bare["neubtf"], atol=1e-6)
    blend = _render({"type": "blendbsdf", "weight": 0.25, "a": BUMPS, "b": DIFFUSE}, "path")
    np.testing.assert_allclose(blend, 0.75 * bare["neubtf"] + 0.25 * bare["diffuse"], atol=1e-5)


@pytest.mark.slow
def test_mask_scales_like_the_diffuse_control(bare):
    # mask's own behaviour under path (a quarter of the light at opacity 0.5,
    # measured) is the same for neubtf as for diffuse.
    ratios = [_render({"type": "mask", "opacity": 0.5, "bsdf": m}, "path", spp=4 * SPP).mean()
              / bare[k].mean() for k, m in (("neubtf", BUMPS), ("diffuse", DIFFUSE))]
    assert 0.1 < ratios[1] < 0.9
    assert ratios[0] == pytest.approx(ratios[1], abs=0.03)


@pytest.mark.slow
def test_normalmap_and_bumpmap_reach_the_material(bare):
    flat = np.full((8, 8, 3), [0.5, 0.5, 1.0], np.float32)     # the unperturbed normal
    same = _render({"type": "normalmap", "normalmap": _bitmap(flat), "bsdf": BUMPS}, "path")
    np.testing.assert_allclose(same, bare["neubtf"], rtol=1e-3, atol=1e-5)
    x = np.linspace(0, 1, 16, dtype=np.float32)
    height = np.tile((0.5 + 0.5 * np.sin(6 * np.pi * x))[None, :, None], (16, 1, 1))
    bumped = _render({"type": "bumpmap", "h": _bitmap(height), "scale": 0.05, "bsdf": BUMPS},
                     "path")
    change = np.abs(bumped - bare["neubtf"]).mean() / bare["neubtf"].mean()
    assert change > 0.05, f"bumpmap changed the image by only {change:.3f}"


@pytest.mark.parametrize("mode", ["wavefront", "symbolic"])
@pytest.mark.slow
def test_path_reuses_eval_pdfs_lookup_in_sample(monkeypatch, small_model, mode, one_thread):
    """Under Mitsuba's ``path``, in either of Dr.Jit's modes, ``sample`` takes the
    features ``eval_pdf`` computed for the same query (render/last_query.py): every
    ``sample`` after an emitter sample hits, and the image is the one without the
    reuse, to the bit (at one thread: with two, the film's atomic sums vary)."""
    from neubtf_mi.render import last_query
    from neubtf_mi.render.bsdf import in_memory
    from neubtf_mi.render.driver import render
    T = mi.ScalarTransform4f
    scene = mi.load_dict({
        "type": "scene", "integrator": {"type": "path", "max_depth": 3},
        "sensor": {"type": "perspective", "fov": 30,
                   "to_world": T().look_at(origin=[0, -1, 2], target=[0, 0, 0], up=[0, 0, 1]),
                   "film": {"type": "hdrfilm", "width": 16, "height": 16},
                   "sampler": {"type": "independent", "sample_count": 4}},
        "plane": {"type": "rectangle", "to_world": T().scale(10),
                  "bsdf": {"type": "neubtf", "weights": in_memory(small_model)}},
        "env": {"type": "constant"},
        "lamp": {"type": "sphere", "center": [0.3, 0.2, 0.8], "radius": 0.1,
                 "emitter": {"type": "area", "radiance": {"type": "rgb", "value": 30.0}}}})
    real = last_query.LastQuery.take
    hits = []

    def counting(self, ctx, si, active, state):
        value = real(self, ctx, si, active, state)
        hits.append(value is not None)
        return value
    monkeypatch.setattr(last_query.LastQuery, "take", counting)
    shared = np.asarray(render(scene, spp=4, seed=2, mode=mode)[0])
    assert hits and all(hits), hits
    monkeypatch.setattr(last_query.LastQuery, "take", lambda self, *a: self.clear())
    alone = np.asarray(render(scene, spp=4, seed=2, mode=mode)[0])
    assert shared.mean() > 0.05
    np.testing.assert_array_equal(shared, alone)


def test_last_query_hits_only_the_same_variables():
    from neubtf_mi.render.last_query import LastQuery
    from neubtf_mi.render.passes import execution_mode
    ctx = mi.BSDFContext()
    si = dr.zeros(mi.SurfaceInteraction3f, 3)
    si.wi = mi.Vector3f(0, 0, 1)
    other = mi.SurfaceInteraction3f(si)
    other.wi = mi.Vector3f(0, 0.6, 0.8)            # a new variable: another query
    last = LastQuery()
    weights = [mi.Float(1.0, 2.0)]
    with execution_mode("wavefront"):
        last.store(ctx, si, mi.Bool(True), weights, "features")
        assert last.take(ctx, other, mi.Bool(True), weights) is None     # another si
        last.store(ctx, si, True, weights, "features")
        assert last.take(mi.BSDFContext(mi.TransportMode.Importance), si, True,
                         weights) is None
        last.store(ctx, si, True, weights, "features")
        weights[0][1] = 3.0                 # the weights updated in place in between
        assert last.take(ctx, si, True, weights) is None
        last.store(ctx, si, True, weights, "features")
        assert last.take(ctx, si, True, weights) == "features"
        assert last.take(ctx, si, True, weights) is None              # read once
    with execution_mode("symbolic"):
        last.store(ctx, si, True, weights, "features")
        assert last.take(ctx, si, True, weights) == "features"   # back to back: one scope

        def body(i):                    # stored inside a symbolic loop, taken after it
            last.store(ctx, si, True, weights, "inside")
            return (i + 1,)
        dr.while_loop((mi.UInt32(0, 0, 0),), lambda i: i < 1, body)
        assert last.take(ctx, si, True, weights) is None
