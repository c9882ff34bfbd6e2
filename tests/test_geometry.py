"""The generator records its micro-geometry completely (issue 9, part 2).

The strongest check: a new renderer built from nothing but the dataset's files
(geometry record, height, albedo) and its producer record (spp, seed, levels)
reproduces the dataset's images.
"""

from __future__ import annotations

import numpy as np
import pytest

import neubtf_mi  # noqa: F401  (first: points Dr.Jit at a working libLLVM)
from helpers import edit_meta
from neubtf_mi.data.dataset import load_dataset
from neubtf_mi.variant import ensure_variant
from neubtf_mi.data.generate import Effects, PatchRenderer, generate_preset
from neubtf_mi.seeds import SEED_STRIDE
from neubtf_mi.data.geometry import ALBEDO_MARKER, GeometryError, MicroGeometry

ensure_variant()


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    # Per-image data (a glossy base defaults to per texel): the test re-renders its pairs.
    return generate_preset("bumps", tmp_path_factory.mktemp("geom") / "bumps", resolution=12,
                           directions=3, lods=2, spp=4, seed=5, progress=False, per_texel=False)


def _rebuild(path):
    """A PatchRenderer from the recorded geometry only (not from the preset)."""
    g = MicroGeometry.from_dataset(path)
    b = g.record["base_bsdf"]
    return g, PatchRenderer(g.height, g.albedo, height_scale=g.height_scale, bsdf=b["type"],
                            roughness=b.get("alpha", 0.3))


def test_record_rebuilds_the_data(data):
    ds = load_dataset(data)
    g, renderer = _rebuild(data)
    rec, prod = g.record, ds.meta["producer"]
    assert rec["height_scale"] == 0.06 and rec["period"] == [1.0, 1.0]
    assert rec["base_bsdf"] == {"type": "roughplastic", "distribution": "ggx", "alpha": 0.2,
                                "diffuse_reflectance": ALBEDO_MARKER}
    assert rec["resolution"] == [12, 12] and rec["mean_height"] == pytest.approx(g.height.mean())
    e = ds.effects
    img = renderer.render(ds.wi[::2], ds.wo[::2], ds.lods, prod["spp"], prod["seed"] * SEED_STRIDE,
                          Effects(e["parallax"], e["shadows"], e["interreflections"],
                                  e["prefilter"]))
    np.testing.assert_allclose(img.reshape(-1, 12, 12, 3), np.asarray(ds.rgb, np.float32),
                               rtol=2e-3, atol=1e-5)          # float16 storage


def test_user_images_record_their_geometry(tmp_path):
    from neubtf_mi.data.generate import generate
    rng = np.random.default_rng(1)
    h = rng.random((8, 8)).astype(np.float32)
    a = rng.random((8, 8, 3)).astype(np.float32)
    out = generate(h, a, tmp_path / "user", height_scale=0.03, bsdf="roughconductor",
                   roughness=0.25, directions=2, lods=1, spp=1, progress=False)
    g = MicroGeometry.from_dataset(out)
    np.testing.assert_array_equal(g.height, h)
    np.testing.assert_array_equal(g.albedo, a)
    assert g.record["base_bsdf"]["material"] == "none"
    assert g.record["base_bsdf"]["specular_reflectance"] == ALBEDO_MARKER
    np.testing.assert_allclose(g.z(), 0.03 * (h - h.astype(np.float64).mean()))



def test_missing_geometry_is_named(data, tmp_path):
    import shutil
    old = tmp_path / "old"
    shutil.copytree(data, old)
    (old / "source_albedo.npy").unlink()
    with pytest.raises(GeometryError, match="source_albedo.npy: missing"):
        MicroGeometry.from_dataset(old)
    edit_meta(old, lambda m: m.pop("geometry"))
    with pytest.raises(GeometryError, match='no "geometry" record.*regenerate the dataset'):
        MicroGeometry.from_dataset(old)
    edit_meta(old, lambda m: (m.pop("producer"), m.update(source="UBO2014", file="c.btf")))
    with pytest.raises(GeometryError, match="no micro-geometry to compare with.*UBO2014 c.btf"):
        MicroGeometry.from_dataset(old)
