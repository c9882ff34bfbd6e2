"""``neubtf_path``: Mitsuba's ``path`` estimator, plus ray cones, rendered in passes."""

import re
from pathlib import Path

import drjit as dr
import mitsuba as mi
import numpy as np
import pytest
from helpers import count_calls

from neubtf_mi.render.driver import render
from neubtf_mi.render.integrator import NeuBTFPath
from neubtf_mi.render.passes import pass_seed, pass_sizes

T = mi.ScalarTransform4f

ROOT = Path(__file__).resolve().parents[1]
PREVIEW = ROOT / "scenes" / "preview.xml"


def diffuse_preview(integrator: str, extra: str = "") -> str:
    """The preview scene with a diffuse sphere (stock materials only) and ``integrator``."""
    xml = re.sub(r'<bsdf type="neubtf"(.*?)</bsdf>',
                 lambda m: '<bsdf type="diffuse"' + (' id="btf"' if 'id="btf"' in m.group(1) else "")
                 + '><rgb name="reflectance" value="0.6, 0.4, 0.3"/></bsdf>',
                 PREVIEW.read_text(), flags=re.S)
    tag = '<integrator type="neubtf_path">'
    assert tag in xml, "the preview's integrator is not where this swaps it"
    return xml.replace(tag, f'<integrator type="{integrator}">{extra}')


def _img(xml, spp, seed=0, **kw):
    return np.array(render(mi.load_string(xml, res="16"), spp=spp, seed=seed, **kw)[0])


MIS = '<string name="uniform_env" value="mis"/>'


@pytest.mark.parametrize("extra", [pytest.param("", marks=pytest.mark.slow),
                                   '<boolean name="hide_emitters" value="true"/>'])
def test_same_paths_as_stock_path(extra):
    # Same seed, same sampler consumption, and (uniform_env="mis") the
    # constant environment emitter-sampled too: the very same paths as
    # Mitsuba's path.
    a = _img(diffuse_preview("path", extra), 16, seed=3)
    b = _img(diffuse_preview("neubtf_path", extra + MIS), 16, seed=3)
    assert a.mean() > 0.05
    np.testing.assert_allclose(b, a, atol=1e-5)


@pytest.mark.parametrize("extra", ["", '<boolean name="hide_emitters" value="true"/>'])
def test_agrees_with_stock_path_in_expectation(extra):
    # Independent seeds: the means agree within Monte Carlo noise. The preview
    # has a constant environment and a sun: by default neubtf_path leaves the
    # environment to BSDF sampling and sends every emitter sample to the sun.
    a = _img(diffuse_preview("path", extra), 64, seed=1)
    b = _img(diffuse_preview("neubtf_path", extra), 64, seed=2)
    for c in range(3):
        noise = 4 * np.sqrt(a[..., c].var() / a[..., c].size / 64 * 2)
        assert abs(a[..., c].mean() - b[..., c].mean()) < noise + 1e-3


DIFFUSE = {"type": "diffuse", "reflectance": {"type": "rgb", "value": 0.5}}


def plane_under(lights: dict, integrator: dict, res=16, spp=4, bsdf=DIFFUSE):
    """A plane filling the view (default: diffuse, albedo 0.5), under ``lights``."""
    return mi.load_dict({
        "type": "scene", "integrator": integrator,
        "sensor": {"type": "perspective", "fov": 30,
                   "to_world": T().look_at(origin=[0, -1, 2], target=[0, 0, 0], up=[0, 0, 1]),
                   "film": {"type": "hdrfilm", "width": res, "height": res,
                            "rfilter": {"type": "box"}},
                   "sampler": {"type": "independent", "sample_count": spp}},
        "plane": {"type": "rectangle", "to_world": T().scale(10), "bsdf": bsdf},
        **lights})


ENV = {"env": {"type": "constant", "radiance": {"type": "rgb", "value": 2.0}}}
LAMP = {"lamp": {"type": "sphere", "center": [1.2, 1.2, 0.8], "radius": 0.05,   # out of view
                 "emitter": {"type": "area", "radiance": {"type": "rgb", "value": 300.0}}}}


def test_a_uniform_environment_is_left_to_bsdf_sampling():
    # Cosine sampling of a diffuse plane under a constant environment has zero
    # variance: f cos L / pdf = albedo L for every sample. With the
    # environment's emitter samples mixed in by MIS (uniform_env="mis", what
    # Mitsuba's path does) it has not.
    bsdf_only = _img_scene(plane_under(ENV, {"type": "neubtf_path", "max_depth": 2}), 4)
    np.testing.assert_allclose(bsdf_only, 0.5 * 2.0, rtol=1e-5)
    mixed = _img_scene(plane_under(ENV, {"type": "neubtf_path", "max_depth": 2,
                                         "uniform_env": "mis"}), 4)
    assert mixed.std() > 0.01 and abs(mixed.mean() - 1.0) < 0.02
    # no emitter at all: black, not an error
    dark = _img_scene(plane_under({}, {"type": "neubtf_path", "max_depth": 3}), 4)
    assert np.all(dark == 0)


def test_emitter_samples_go_to_the_other_emitters():
    # Environment plus a small lamp: unbiased against path (independent seeds,
    # 256 spp), and with every emitter sample on the lamp the error of a
    # 4-spp render against that reference is lower than with half of them on
    # the environment.
    def scene(integrator):
        return plane_under({**ENV, **LAMP}, integrator, res=24)
    ref = _img_scene(scene({"type": "path", "max_depth": 2}), 256, seed=9)
    ours = _img_scene(scene({"type": "neubtf_path", "max_depth": 2}), 256, seed=8)
    for c in range(3):
        assert abs(ours[..., c].mean() - ref[..., c].mean()) < 0.01 * ref[..., c].mean()

    def error(uniform_env):
        integrator = {"type": "neubtf_path", "max_depth": 2, "uniform_env": uniform_env}
        return np.mean([((_img_scene(scene(integrator), 4, seed=s) - ref) ** 2).mean()
                        for s in range(3)]) / (ref ** 2).mean()
    assert error("bsdf") < 0.8 * error("mis")


@pytest.mark.slow
def test_neubtf_takes_its_own_eval_pdf_sample(monkeypatch, small_model):
    # Under emitter sampling neubtf_path reaches neubtf's one-call override
    # through dr.dispatch (Mitsuba's vectorised call never does), and the image
    # is the one of Mitsuba's path, which calls eval_pdf and sample: same seed,
    # no footprints.
    from neubtf_mi.render.bsdf import NeuBTF, in_memory
    import drjit as dr
    calls = []
    original = NeuBTF.eval_pdf_sample

    def recording(self, ctx, si, wo, sample1, sample2, active=True):
        calls.append(bool(dr.any(mi.Bool(active))))
        return original(self, ctx, si, wo, sample1, sample2, active)
    monkeypatch.setattr(NeuBTF, "eval_pdf_sample", recording)
    bsdf = {"type": "neubtf", "weights": in_memory(small_model)}

    def image(integrator):
        return _img_scene(plane_under({**ENV, **LAMP}, integrator, bsdf=bsdf), 8, seed=4)
    ours = image({"type": "neubtf_path", "max_depth": 3, "uniform_env": "mis",
                  "cone_scale": 0.0})
    assert calls and all(calls), calls
    stock = image({"type": "path", "max_depth": 3})
    assert stock.mean() > 0.05
    np.testing.assert_allclose(ours, stock, rtol=1e-4, atol=1e-5)


def test_the_last_bounce_under_delta_lights_is_not_sampled(monkeypatch, small_model):
    # No ray can reach a directional or point light: at the last bounce the BSDF
    # sample serves nothing, so only eval_pdf runs there. The image is that of the
    # same scene with an environment of zero radiance (which any ray can reach, so
    # there every bounce samples), sample for sample.
    from neubtf_mi.render import integrator
    calls = count_calls(monkeypatch, integrator, "_own_eval_pdf_sample")
    from neubtf_mi.render.bsdf import in_memory
    bsdf = {"type": "neubtf", "weights": in_memory(small_model)}
    sun = {"sun": {"type": "directional", "direction": [0.3, 0.2, -1.0],
                   "irradiance": {"type": "rgb", "value": 3.0}}}
    dark = {"dark": {"type": "constant", "radiance": {"type": "rgb", "value": 0.0}}}
    integ = {"type": "neubtf_path", "max_depth": 2}
    alone = _img_scene(plane_under(sun, integ, bsdf=bsdf), 8, seed=4)
    assert not calls
    with_dark = _img_scene(plane_under({**sun, **dark}, integ, bsdf=bsdf), 8, seed=4)
    assert calls
    assert alone.mean() > 0.05
    np.testing.assert_allclose(alone, with_dark, rtol=1e-6, atol=1e-7)


def test_no_dispatch_when_no_lane_is_active(monkeypatch):
    # Evaluated-mode dr.dispatch with every pointer null still calls its
    # function once, on every lane, on some registered instance (to learn the
    # output types). neubtf_path's eval_pdf_sample makes no such call: zeros.
    import drjit as dr
    from neubtf_mi.render import integrator
    from neubtf_mi.render.passes import execution_mode
    seen = []
    original = integrator._own_eval_pdf_sample

    def recording(bsdf, ctx, si, wo, s1, s2, active):
        seen.append((bsdf.class_name(), dr.width(active)))
        return original(bsdf, ctx, si, wo, s1, s2, active)
    monkeypatch.setattr(integrator, "_own_eval_pdf_sample", recording)
    scene = mi.load_dict({"type": "scene", "a": {"type": "rectangle", "bsdf": DIFFUSE},
                          "b": {"type": "sphere", "center": [0, 0, 3],
                                "bsdf": {"type": "roughconductor"}}})
    ptrs = dr.gather(mi.BSDFPtr, scene.shapes_dr().bsdf(), mi.UInt32([0, 1, 0, 1]))
    si = dr.zeros(mi.SurfaceInteraction3f, 4)
    si.wi = mi.Vector3f(0, 0, 1)
    wo = mi.Vector3f(0.6, 0, 0.8)
    args = (mi.BSDFContext(), si, wo, mi.Float(0.5), mi.Point2f(0.3, 0.4))
    with execution_mode("wavefront"):
        value, pdf, bs, weight = integrator.eval_pdf_sample(ptrs, *args, mi.Bool(False))
        assert seen == [] and dr.width(pdf) == 4
        assert np.all(np.asarray(pdf) == 0) and np.all(np.asarray(weight) == 0)
        value, pdf, bs, weight = integrator.eval_pdf_sample(
            ptrs, *args, mi.Bool([True, False, False, False]))
    assert len(seen) == 1 and seen[0][1] == 1, seen        # lane 0's instance, lane 0 only
    assert np.asarray(pdf)[0] > 0 and np.all(np.asarray(pdf)[1:] == 0)


def test_a_dr_jit_seed_renders_what_the_same_int_renders(one_thread):
    """``mi.render`` takes a ``UInt32`` seed (what a render under ``dr.freeze`` passes,
    docs/rendering.md); ``neubtf_path`` seeds its passes with it as with the int."""
    scene = plane_under({**ENV, **LAMP}, {"type": "neubtf_path", "max_depth": 3,
                                          "max_paths": 16 * 16 * 2}, spp=4)
    as_int = np.asarray(mi.render(scene, seed=7))
    as_uint = np.asarray(mi.render(scene, seed=dr.opaque(mi.UInt32, 7)))
    assert as_int.mean() > 0.1
    assert np.array_equal(as_uint, as_int)
    assert not np.array_equal(np.asarray(mi.render(scene, seed=8)), as_int)


def test_uniform_environment_is_the_constant_emitter():
    from neubtf_mi.render.emitter_choice import uniform_environment
    scene = mi.load_dict({"type": "scene", "env": {"type": "constant"},
                          "sun": {"type": "directional", "direction": [0, 0, -1]},
                          "lamp": {"type": "sphere", "emitter": {"type": "area"}}})
    kinds = {e.class_name(): bool(uniform_environment(e.flags())) for e in scene.emitters()}
    assert kinds == {"ConstantBackgroundEmitter": True, "DirectionalEmitter": False,
                     "AreaLight": False}
    bitmap = mi.Bitmap(np.ones((4, 8, 3), np.float32))
    envmap = mi.load_dict({"type": "scene", "env": {"type": "envmap", "bitmap": bitmap}})
    assert not uniform_environment(envmap.emitters()[0].flags())


def box_filtered(xml: str) -> str:
    # A box filter: each sample adds weight 1 to its own pixel, so a render in
    # passes is exactly the spp-weighted mean of its passes rendered alone.
    return xml.replace('<rfilter type="gaussian"/>', '<rfilter type="box"/>')


@pytest.mark.parametrize("integrator", ["path", "neubtf_path"])
def test_every_pass_is_rendered(integrator):
    # 10 spp in passes of 4 + 4 + 2 against the three passes rendered alone at
    # their own seeds: the same samples, so the same image to rounding. A pass
    # dropped, rendered twice, mis-seeded or mis-weighted changes it (the film
    # normalising by weight would hide that from a comparison of means).
    xml = box_filtered(diffuse_preview(integrator))
    pixels = 16 * 16
    assert pass_sizes(10, pixels, 4 * pixels) == [4, 4, 2]
    assert len({pass_seed(5, i) for i in range(3)}) == 3      # independent passes
    whole = _img(xml, 10, seed=5, max_paths=4 * pixels)
    alone = sum(n / 10 * _img(xml, n, seed=pass_seed(5, i), max_paths=1 << 30)
                for i, n in enumerate([4, 4, 2]))
    assert whole.mean() > 0.05
    np.testing.assert_allclose(whole, alone, rtol=1e-4, atol=1e-6)


def furnace(integrator, albedo, max_depth, rr_depth):
    """Camera inside a sphere that emits radiance 1 inward and reflects ``albedo`` diffusely."""
    return mi.load_dict({
        "type": "scene",
        "integrator": {"type": integrator, "max_depth": max_depth, "rr_depth": rr_depth},
        "sensor": {"type": "perspective", "fov": 90,
                   "film": {"type": "hdrfilm", "width": 16, "height": 16,
                            "rfilter": {"type": "box"}},
                   "sampler": {"type": "independent", "sample_count": 16}},
        "shell": {"type": "sphere", "radius": 2, "flip_normals": True,
                  "bsdf": {"type": "diffuse", "reflectance": {"type": "rgb", "value": albedo}},
                  "emitter": {"type": "area", "radiance": {"type": "rgb", "value": 1.0}}},
    })


@pytest.mark.parametrize("integrator", ["path", "neubtf_path"])
@pytest.mark.parametrize("max_depth", [8, -1])
def test_furnace_with_russian_roulette_known_answer(integrator, max_depth):
    # Every vertex sees radiance 1 and reflects a fraction a of what reaches
    # it: L = sum_{k < max_depth} a^k = (1 - a^max_depth) / (1 - a), or 1 / (1 - a)
    # unbounded. Roulette from depth 1 on (rr_depth=1) must leave that unbiased;
    # multiplying by its survival probability instead of dividing loses ~30 %.
    # Stock `path` is the control of the known answer.
    a = 0.8
    expected = (1 - a ** max_depth) / (1 - a) if max_depth > 0 else 1 / (1 - a)
    img = np.array(render(furnace(integrator, a, max_depth, rr_depth=1), spp=16, seed=1)[0])
    sigma = img.std() / np.sqrt(img.size)
    assert abs(img.mean() - expected) < 4 * sigma + 1e-3 * expected, (img.mean(), expected, sigma)


def delta_scene(integrator, hide_emitters=False):
    """A glass and a mirror sphere on a diffuse floor under a small area light."""
    return mi.load_dict({
        "type": "scene",
        "integrator": {"type": integrator, "max_depth": 6, "rr_depth": 2,
                       "hide_emitters": hide_emitters},
        "sensor": {"type": "perspective", "fov": 60,
                   "to_world": T().look_at(origin=[0, -3, 1.8], target=[0, 0, 0.6], up=[0, 0, 1]),
                   "film": {"type": "hdrfilm", "width": 16, "height": 16,
                            "rfilter": {"type": "box"}},
                   "sampler": {"type": "independent", "sample_count": 16}},
        "floor": {"type": "rectangle", "to_world": T().scale(3),
                  "bsdf": {"type": "diffuse",
                           "reflectance": {"type": "rgb", "value": [0.6, 0.5, 0.4]}}},
        "glass": {"type": "sphere", "center": [-0.5, 0, 0.45], "radius": 0.45,
                  "bsdf": {"type": "dielectric"}},
        "mirror": {"type": "sphere", "center": [0.55, 0.2, 0.4], "radius": 0.4,
                   "bsdf": {"type": "conductor"}},
        "lamp": {"type": "rectangle",
                 "to_world": T().translate([0.3, 0.8, 1.6]).rotate([1, 0, 0], 150).scale(0.5),
                 "emitter": {"type": "area", "radiance": {"type": "rgb", "value": 8.0}}},
    })


@pytest.mark.parametrize("hide_emitters", [False, True])
@pytest.mark.slow
def test_delta_bounces_and_area_lights_same_paths_as_prb(hide_emitters):
    # neubtf_path's loop is Mitsuba's prb (primal) line by line: with delta
    # bounces (glass: refraction, eta^2 in the roulette; mirror), an area light
    # (seen directly, hit by BSDF samples, MIS) and roulette from depth 2, the
    # same seed gives the same paths. (Mitsuba's C++ path consumes its sampler
    # differently at delta vertices: it agrees only in expectation.)
    a = _img_scene(delta_scene("prb", hide_emitters), 16, seed=3)
    b = _img_scene(delta_scene("neubtf_path", hide_emitters), 16, seed=3)
    assert a.mean() > 0.02 and a.max() > 1.0      # the lamp, or its reflection, is in view
    np.testing.assert_allclose(b, a, rtol=1e-4, atol=1e-5)


def _img_scene(scene, spp, seed=0, **kw):
    return np.array(render(scene, spp=spp, seed=seed, **kw)[0])


def test_registered_and_parameters_checked():
    integrator = mi.load_dict({"type": "neubtf_path", "max_depth": 3, "cone_scale": 0.5})
    assert isinstance(integrator, NeuBTFPath) and integrator.cone_scale == 0.5
    assert "cone_scale = 0.5" in integrator.to_string()
    for bad in ({"cone_scale": -1.0}, {"cone_scale": float("nan")}, {"max_paths": 0},
                {"uniform_env": "light"}):
        with pytest.raises(Exception, match=list(bad)[0]):
            mi.load_dict({"type": "neubtf_path", **bad})
