"""Footprint level of detail: known answers, anisotropy, hostile geometry, trained range."""

import math

import drjit as dr
import mitsuba as mi
import numpy as np
import pytest

from neubtf_mi.model import NeuralBTF, poster_config
from neubtf_mi.render.bsdf import NeuBTF, in_memory
from neubtf_mi.render.lod import LOD_AXES, footprint_lod
from neubtf_mi.render.ray_cone import project_cone

RES, TILES = 64, 4                 # finest level 64², tiled 4x on a 2 x 2 rectangle
TEXELS_PER_UNIT = RES * TILES / 2  # 128 finest texels per world unit


@pytest.fixture(scope="module")
def model():
    m = NeuralBTF.create(poster_config(4, resolution=RES, hidden=8, seed=2))
    assert m.lod_range == (0.0, 6.0)
    return m


def scene_dict(model, origin, target, fov, shape="rectangle", axis="mean", up=(0, 1, 0)):
    return {
        "type": "scene",
        "integrator": {"type": "neubtf_path", "max_depth": 2},
        "sensor": {"type": "perspective", "fov": fov,
                   "to_world": mi.ScalarTransform4f().look_at(origin=origin, target=target,
                                                              up=up),
                   "film": {"type": "hdrfilm", "width": 1, "height": 1,
                            "rfilter": {"type": "box"}},
                   "sampler": {"type": "independent", "sample_count": 1}},
        "shape": {"type": shape,
                  "bsdf": {"type": "neubtf", "weights": in_memory(model), "lod_axis": axis,
                           "to_uv": mi.ScalarTransform4f().scale([TILES, TILES, 1])}},
        "light": {"type": "constant"},
    }


def primary_lods(monkeypatch, scene, spp=1):
    """The lod of every BSDF query of a 1-pixel render; the first is the primary hits'."""
    seen = []
    original = NeuBTF._lod

    def recording(self, si):
        lod = original(self, si)
        seen.append(lod)
        return lod
    monkeypatch.setattr(NeuBTF, "_lod", recording)
    image = mi.render(scene, spp=spp)
    assert np.all(np.isfinite(np.array(image)))
    return [np.array(l) for l in seen]


def pixel_angle(fov_deg):
    return 2 * math.tan(math.radians(fov_deg) / 2)      # one pixel of a 1-pixel film


@pytest.mark.parametrize("axis", LOD_AXES)
@pytest.mark.parametrize("spp", [1, 16])
def test_camera_above_plane_known_lod(monkeypatch, model, axis, spp):
    # Straight down from distance 8: footprint = 8 * pixel angle, isotropic;
    # each of spp samples covers 1/sqrt(spp) of the pixel's width.
    fov = 0.45
    scene = mi.load_dict(scene_dict(model, [0, 0, 8], [0, 0, 0], fov, axis=axis))
    expected = math.log2(8 * pixel_angle(fov) * TEXELS_PER_UNIT / math.sqrt(spp))  # 3, 1
    lod = primary_lods(monkeypatch, scene, spp)[0]
    assert np.all(np.abs(lod - expected) < 0.1), (lod, expected)


@pytest.mark.parametrize("axis,stretch", [("minor", 0.0), ("mean", 0.5), ("major", 1.0)])
def test_grazing_view_anisotropic_known_lod(monkeypatch, model, axis, stretch):
    # 80 deg from the normal at distance 2: minor diameter 2 * angle, major
    # diameter that / cos(80 deg) (5.8x); the axis choice picks between them.
    fov, theta = 0.45, math.radians(80)
    origin = [0, -2 * math.sin(theta), 2 * math.cos(theta)]
    scene = mi.load_dict(scene_dict(model, origin, [0, 0, 0], fov, axis=axis, up=(0, 0, 1)))
    minor = math.log2(2 * pixel_angle(fov) * TEXELS_PER_UNIT)
    expected = minor + stretch * math.log2(1 / math.cos(theta))
    lod = primary_lods(monkeypatch, scene)[0]
    assert abs(lod[0] - expected) < 0.1, (lod, expected)


def test_cone_matches_mitsuba_ray_differentials(model):
    # An independent reference: Mitsuba's own ray-differential uv partials of the
    # same pixel span the same ellipse (same singular values) as the projected cone.
    fov, theta = 0.45, math.radians(70)
    origin = [0.3, -2 * math.sin(theta), 2 * math.cos(theta)]
    scene = mi.load_dict(scene_dict(model, origin, [0.3, 0, 0], fov, up=(0, 0, 1)))
    sensor = scene.sensors()[0]
    ray, _ = sensor.sample_ray_differential(0.0, 0.5, mi.Point2f(0.5, 0.5), mi.Point2f(0.5))
    si = scene.ray_intersect(mi.Ray3f(ray))
    a, b = project_cone(si, ray.d, si.t * dr.norm(ray.d_x - ray.d))
    si.compute_uv_partials(ray)

    def axes(u, v):
        m = np.array([[u.x[0], v.x[0]], [u.y[0], v.y[0]]])
        return np.linalg.svd(m, compute_uv=False)
    np.testing.assert_allclose(axes(a, b), axes(si.duv_dx, si.duv_dy), rtol=0.03)


def hostile_scenes(model):
    d = math.radians(89.9)
    return {
        "camera on the surface": ([0, 0, 1e-7], [0, 0, 0], 0.45, "rectangle"),
        "camera in the plane": ([0, -0.5, 0], [0, 0.5, -1e-3], 10.0, "rectangle"),
        "view at 89.9 deg": ([0, -2 * math.sin(d), 2 * math.cos(d)], [0, 0, 0], 1e-3,
                             "rectangle"),
        "sphere pole": ([0, 0, 3], [0, 0, 0], 0.01, "sphere"),
        "sphere pole, grazing": ([0, -3, 1], [0, 0, 1], 0.01, "sphere"),
    }


@pytest.mark.parametrize("case", list(hostile_scenes(None)))
def test_hostile_views_give_finite_lods(monkeypatch, model, case):
    origin, target, fov, shape = hostile_scenes(model)[case]
    scene = mi.load_dict(scene_dict(model, origin, target, fov, shape=shape, up=(0, 1, 1)))
    for lod in primary_lods(monkeypatch, scene):
        assert np.all(np.isfinite(lod)) and np.all((lod >= 0) & (lod <= 6)), (case, lod)


def test_degenerate_uv_parameterisation():
    si = dr.zeros(mi.SurfaceInteraction3f, 3)
    si.n = mi.Normal3f(0, 0, 1)
    si.dp_du = mi.Vector3f([0, 0, 1e-30], 0, 0)            # dp/du = 0 (or vanishing)
    si.dp_dv = mi.Vector3f(0, 1, 0)
    si.duv_dx, si.duv_dy = project_cone(si, mi.Vector3f(0.6, 0, -0.8), mi.Float(0.01))
    for v in (si.duv_dx, si.duv_dy):
        assert np.all(np.isfinite(np.array(v)))
    for axis in LOD_AXES:
        lod = np.array(footprint_lod(si, None, 64, axis, 0.5, (0.0, 2.0)))
        assert np.all(np.isfinite(lod)) and np.all((lod >= 0) & (lod <= 2))


def _si_with(duv_a, duv_b, n=4):
    si = dr.zeros(mi.SurfaceInteraction3f, n)
    si.uv = mi.Point2f(np.linspace(0.1, 0.9, n), np.linspace(0.3, 0.7, n))
    si.wi = mi.Vector3f(0.3, 0.2, 0.93)
    si.n = si.sh_frame.n = mi.Normal3f(0, 0, 1)
    si.duv_dx, si.duv_dy = mi.Vector2f(*duv_a), mi.Vector2f(*duv_b)
    return si


def _eval(bsdf, si):
    return np.array(bsdf.eval(mi.BSDFContext(), si, mi.Vector3f(-0.2, 0.4, 0.89)))


def _computed_zeros(si):
    """``si`` with partials that are 0 but computed (an integrator's own arrays), not
    the literal zeros a SurfaceInteraction starts with."""
    n = dr.width(si.uv)
    zero = dr.opaque(mi.Float, 0.0, n)
    si.duv_dx, si.duv_dy = mi.Vector2f(zero, zero), mi.Vector2f(zero, zero)
    return si


@pytest.mark.slow
def test_zero_partials_give_the_fixed_lod(model):
    for si in (_si_with((0, 0), (0, 0)), _computed_zeros(_si_with((0, 0), (0, 0)))):
        for lod in (0.0, 1.3):
            foot = mi.load_dict({"type": "neubtf", "weights": in_memory(model), "lod": lod})
            fixed = mi.load_dict({"type": "neubtf", "weights": in_memory(model), "lod": lod,
                                  "lod_mode": "fixed"})
            np.testing.assert_allclose(_eval(foot, si), _eval(fixed, si), rtol=1e-5, atol=1e-7)


def test_literal_zero_partials_resolve_the_level_while_tracing():
    """Stock path and prb hand over literal zeros: the level is then a Python float,
    which the pyramid resolves while tracing (no per-query level code); computed
    zeros give the same level per query."""
    literal = _si_with((0, 0), (0, 0))
    computed = _computed_zeros(_si_with((0, 0), (0, 0)))
    args = (None, RES, "mean", 1.3, (0.0, 3.0))
    known = footprint_lod(literal, *args)
    per_query = footprint_lod(computed, *args)
    assert isinstance(known, float) and known == pytest.approx(1.3)
    assert isinstance(per_query, mi.Float) and dr.width(per_query) == dr.width(computed.uv)
    np.testing.assert_allclose(np.asarray(per_query), known, rtol=1e-7)
    assert footprint_lod(literal, None, RES, "mean", 7.0, (0.0, 3.0)) == 3.0   # clamped
    # a literal that is not 0 is a footprint like any other
    one = _si_with((1 / RES, 0), (0, 1 / RES))
    assert not isinstance(footprint_lod(one, *args), float)


def test_footprint_changes_the_lookup_and_bias_adds(model):
    # 1/16 uv = 4 finest texels: lod 2; with bias -1: lod 1.
    si = _si_with((1 / 16, 0), (0, 1 / 16))
    foot = mi.load_dict({"type": "neubtf", "weights": in_memory(model), "lod": -1.0})
    fixed = mi.load_dict({"type": "neubtf", "weights": in_memory(model), "lod": 1.0,
                          "lod_mode": "fixed"})
    np.testing.assert_allclose(_eval(foot, si), _eval(fixed, si), rtol=1e-4, atol=1e-6)
    assert np.abs(_eval(foot, _si_with((0, 0), (0, 0))) - _eval(fixed, si)).max() > 1e-4


def test_lod_is_clamped_to_the_trained_range():
    m = NeuralBTF.create(poster_config(4, resolution=RES, hidden=8, seed=2))
    m.lod_range = (0.0, 2.0)
    si = _si_with((0.5, 0), (0, 0.5))                 # 32 texels: lod 5, beyond training
    foot = mi.load_dict({"type": "neubtf", "weights": in_memory(m)})
    top = mi.load_dict({"type": "neubtf", "weights": in_memory(m), "lod": 2.0,
                        "lod_mode": "fixed"})
    far = mi.load_dict({"type": "neubtf", "weights": in_memory(m), "lod": 5.0,
                        "lod_mode": "fixed"})
    np.testing.assert_allclose(_eval(foot, si), _eval(top, si), rtol=1e-4, atol=1e-6)
    np.testing.assert_allclose(_eval(far, si), _eval(top, si), rtol=1e-6)


def test_bad_lod_parameters_are_named(model):
    for bad, name in (({"lod_mode": "auto"}, "lod_mode"), ({"lod_axis": "x"}, "lod_axis"),
                      ({"lod_mode": "fixed", "lod": -1.0}, "lod")):
        with pytest.raises(Exception, match=name):
            mi.load_dict({"type": "neubtf", "weights": in_memory(model), **bad})


def ceiling_lods(monkeypatch, model, floor, tiles, fov, spp, zc=0.5, h=1.0, size=8):
    """Lods and view cosines of the queries on a ``neubtf`` ceiling at height ``h``,
    reached by the first bounce off ``floor`` (z = 0) of a camera at ``zc`` looking down."""
    scale = 100.0          # large enough that grazing bounces still hit the ceiling
    scene = mi.load_dict({
        "type": "scene",
        "integrator": {"type": "neubtf_path", "max_depth": 3},
        "sensor": {"type": "perspective", "fov": fov,
                   "to_world": mi.ScalarTransform4f().look_at(origin=[0, 0, zc], target=[0, 0, 0],
                                                              up=[0, 1, 0]),
                   "film": {"type": "hdrfilm", "width": size, "height": size,
                            "rfilter": {"type": "box"}},
                   "sampler": {"type": "independent", "sample_count": spp}},
        "floor": {"type": "rectangle", "to_world": mi.ScalarTransform4f().scale(scale),
                  "bsdf": floor},
        "ceiling": {"type": "rectangle",
                    "to_world": mi.ScalarTransform4f().translate([0, 0, h]).rotate(
                        [1, 0, 0], 180).scale(scale),
                    "bsdf": {"type": "neubtf", "weights": in_memory(model),
                             "to_uv": mi.ScalarTransform4f().scale([tiles, tiles, 1])}},
        "light": {"type": "constant"},
    })
    seen = []
    original = NeuBTF._lod

    def recording(self, si):
        lod = original(self, si)
        seen.append((np.array(lod), np.array(si.wi.z)))
        return lod
    monkeypatch.setattr(NeuBTF, "_lod", recording)
    mi.render(scene, spp=spp, seed=1)
    lods, cos = (np.concatenate(a) for a in zip(*seen))
    texels_per_unit = RES * tiles / (2 * scale)
    spread0 = pixel_angle(fov) / size / math.sqrt(spp)    # the primary cone's spread
    return lods, cos, texels_per_unit, spread0


def test_bounce_footprint_known_lod(monkeypatch, model):
    # After a diffuse bounce the spread grows by 2 / sqrt(pi pdf); cosine
    # sampling has pdf = cos / pi, so 2 / sqrt(cos) (at most pi). At the ceiling
    # (1 above the floor, reached after h / cos) the cone is
    #   width = spread0 zc + (spread0 + grow) h / cos,
    # and the mean axis of its footprint width / sqrt(cos).
    zc, h = 0.5, 1.0
    lods, cos, density, s0 = ceiling_lods(
        monkeypatch, model, {"type": "diffuse"}, tiles=6.25, fov=1.0, spp=4, zc=zc, h=h)
    grow = np.minimum(2 / np.sqrt(cos), math.pi)
    width = s0 * zc + (s0 + grow) * h / cos
    expected = np.log2(width / np.sqrt(cos) * density)
    inside = (expected > 0.3) & (expected < 5.7)          # away from the clamps at 0 and 6
    assert inside.sum() > 100, inside.sum()
    np.testing.assert_allclose(lods[inside], expected[inside], atol=0.02)


def test_delta_bounce_keeps_the_spread(monkeypatch, model):
    # A mirror floor: the spread is unchanged, so the cone reaching the ceiling
    # is the primary one stretched over the whole length zc + h (at normal view).
    zc, h = 0.5, 1.0
    lods, cos, density, s0 = ceiling_lods(
        monkeypatch, model, {"type": "conductor"}, tiles=4000, fov=1.0, spp=4, zc=zc, h=h)
    assert lods.size >= 8 * 8 * 4 and np.all(cos > 0.999)
    expected = math.log2(s0 * (zc + h) * density)                  # about 2.3
    np.testing.assert_allclose(lods, expected, atol=0.02)


def test_to_uv_maps_positions_affinely_and_footprints_linearly(model):
    # to_uv = translate(0.3, 0.1) rotate(30 deg) scale(2): the lookup is at the
    # mapped uv, and the footprint is scaled (x2: one level up) and rotated
    # (no change), not translated.
    to_uv = (mi.ScalarTransform4f().translate([0.3, 0.1, 0]).rotate([0, 0, 1], 30)
             .scale([2, 2, 1]))
    m = np.array(to_uv.matrix)
    si = _si_with((1 / 64, 0), (0, 1 / 64))            # 1 texel: lod 0, with x2: lod 1
    mapped = _si_with((0, 0), (0, 0))
    uv = np.array(si.uv)
    mapped.uv = mi.Point2f(*(m[:2, :2] @ uv + m[:2, 3:4]))
    mapped.duv_dx, mapped.duv_dy = si.duv_dx, si.duv_dy
    moved = mi.load_dict({"type": "neubtf", "weights": in_memory(model), "to_uv": to_uv})
    plain = mi.load_dict({"type": "neubtf", "weights": in_memory(model), "lod": 1.0,
                          "lod_mode": "fixed"})
    np.testing.assert_allclose(_eval(moved, si), _eval(plain, mapped), rtol=1e-4, atol=1e-6)
