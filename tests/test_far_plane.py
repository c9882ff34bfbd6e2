"""Footprint lod on the far grazing tiled plane (scenes/far_plane.xml), small images.

Truth: stock ``path``, ``lod_mode=fixed``, ``lod=0``, at many samples. A per-pixel
level must beat every single constant level at few samples (aliasing), and must not
blur away from the truth at many. The full-size numbers are benchmarks/bench_lod.py's.

Those two are a trade-off (a level biased by +1 scores higher at 4 spp: less
aliasing), so they cannot pin the level itself: the top view below does, with
the same material and tiling seen where every pixel's footprint is known.
"""

import math
from pathlib import Path

import numpy as np
import pytest

import neubtf_mi
from neubtf_mi.render.driver import render
from neubtf_mi.metrics import psnr

SCENE = Path(__file__).resolve().parents[1] / "scenes" / "far_plane.xml"
SIZE = dict(width="80", height="48")


def _psnr(img, ref):
    return psnr(float(np.mean((np.asarray(img, np.float64) - ref) ** 2)))


@pytest.fixture(scope="module")
def truth():
    scene = neubtf_mi.load_file(SCENE, integrator="path", lod_mode="fixed", lod="0", **SIZE)
    return np.array(render(scene, spp=512, seed=99)[0], np.float64), \
        scene.shapes()[0].bsdf().model.lod_range


@pytest.mark.parametrize("spp", [4, 64])
@pytest.mark.slow
def test_footprint_lod_against_every_constant_lod(truth, spp):
    ref, (lo, hi) = truth
    assert hi - lo >= 4, "the shipped weave covers levels down to one texel"
    ours = _psnr(render(neubtf_mi.load_file(SCENE, **SIZE), spp=spp, seed=spp)[0], ref)
    constant = {}
    for lod in range(int(lo), int(hi) + 1):
        scene = neubtf_mi.load_file(SCENE, integrator="path", lod_mode="fixed", lod=str(lod),
                                    **SIZE)
        constant[lod] = _psnr(render(scene, spp=spp, seed=spp)[0], ref)
    best = max(constant.values())
    print(f"{spp} spp: footprint {ours:.2f} dB, constant {constant}")
    if spp == 4:
        assert ours > best + 0.5, (ours, constant)      # beats every constant level
    else:
        assert ours > best - 1.0, (ours, constant)      # and is not blurred away


def top_view(lod_mode, lod, spp, size=16):
    """The far plane's material and tiling seen straight down by an orthographic camera."""
    import mitsuba as mi
    T = mi.ScalarTransform4f
    return mi.load_dict({
        "type": "scene",
        "integrator": {"type": "neubtf_path", "max_depth": 2},
        "sensor": {"type": "orthographic",
                   "to_world": T().look_at(origin=[0.1, 0.2, 5], target=[0.1, 0.2, 0],
                                           up=[0, 1, 0]) @ T().scale([VIEW, VIEW, 1]),
                   "film": {"type": "hdrfilm", "width": size, "height": size,
                            "rfilter": {"type": "box"}},
                   "sampler": {"type": "independent", "sample_count": spp}},
        "plane": {"type": "rectangle", "to_world": T().scale(30),
                  "bsdf": {"type": "neubtf", "weights": str(WEAVE), "lod_mode": lod_mode,
                           "lod": lod, "to_uv": T().scale([TILES, TILES, 1])}},
        "sun": {"type": "directional", "direction": [-0.3, -0.2, -0.9],
                "irradiance": {"type": "rgb", "value": 2.0}},
    })


WEAVE = SCENE.parent / "materials" / "weave.npz"
TILES, VIEW = 160, 0.2          # the far plane's tiling; the view is 0.4 x 0.4 wide


def test_footprint_lod_is_the_pixel_footprint(spp=4):
    # Orthographic and straight down, every pixel's footprint is the same: a
    # 2 VIEW / 16 wide square, each of the spp samples covering 1/sqrt(spp) of
    # its width, at 64 * TILES / 60 texels per unit. Footprint mode must then
    # render the very image (same seed, same paths) of fixed mode at that
    # level; a level biased by +-0.5 or +-1 does not.
    level = math.log2(2 * VIEW / 16 / math.sqrt(spp) * 64 * TILES / 60)     # 2.74
    foot = render(top_view("footprint", 0.0, spp), spp=spp, seed=7)[0]
    fixed = render(top_view("fixed", level, spp), spp=spp, seed=7)[0]
    foot, fixed = np.array(foot), np.array(fixed)
    assert foot.mean() > 0.05
    np.testing.assert_allclose(foot, fixed, rtol=1e-3, atol=1e-4)
    # The comparison can tell half a level apart:
    off = np.array(render(top_view("fixed", level + 0.5, spp), spp=spp, seed=7)[0])
    assert np.abs(off - fixed).max() > 1e-2
