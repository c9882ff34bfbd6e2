"""Per-texel directions (issue 13): the design, the generator, dataset version 2, training.

Tiny patches (8-16 texels) and few images; every check compares with an independent
expectation: the analytic Lambertian value at each texel's own pair, the per-image
dataset of the same arguments, or the dataset arrays the batch was drawn from.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

import neubtf_mi  # noqa: F401  (first: points Dr.Jit at a working libLLVM)
from neubtf_mi.data.dataset import DatasetError, DatasetWriter, load_dataset
from neubtf_mi.data.directions import direction_pairs, texel_direction_pairs
from neubtf_mi.data.generate import PatchRenderer, generate

from helpers import edit_meta, random_dirs

ALBEDO = 0.4


@pytest.fixture(scope="module")
def flat(tmp_path_factory):
    """A flat Lambertian patch, direct light only, per texel: 12 images x 2 levels."""
    out = tmp_path_factory.mktemp("pt") / "flat"
    h = np.zeros((8, 8), np.float32)
    a = np.full((8, 8, 3), ALBEDO, np.float32)
    return generate(h, a, out, height_scale=0.0, directions=12, lods=2, spp=1,
                    interreflections=0, per_texel=True, dtype="float32", test_fraction=0.25,
                    progress=False, seed=4)


def test_flat_lambertian_per_texel_is_albedo_cos_over_pi(flat):
    ds = load_dataset(flat)
    assert ds.per_texel and ds.meta["version"] == 2 and ds.meta["directions"] == "per texel"
    assert ds.wi.shape == (24, 8, 8, 3)
    assert ds.wi.dtype == np.float16                    # per texel: stored at half precision
    want = ALBEDO * np.asarray(ds.wi, np.float64)[..., 2] / np.pi   # each texel: its own wi
    np.testing.assert_allclose(ds.rgb[..., 0], want, rtol=1e-4, atol=1e-6)
    np.testing.assert_allclose(ds.rgb[..., 2], want, rtol=1e-4, atol=1e-6)
    # many distinct pairs: every training texel has its own
    train = ds.train_indices
    distinct = np.unique(np.asarray(ds.wi[train], np.float64).reshape(-1, 3), axis=0)
    assert len(distinct) == len(train) * 64
    assert ds.meta["distinct_pairs"] == len(train) * 64 + len(ds.test_indices) // 2


def test_held_out_images_are_the_per_image_datasets_test_pairs(flat, tmp_path):
    """Same arguments per image: the same held-out pairs, the same held-out images."""
    h = np.zeros((8, 8), np.float32)
    a = np.full((8, 8, 3), ALBEDO, np.float32)
    ref = load_dataset(generate(h, a, tmp_path / "img", height_scale=0.0, directions=12,
                                lods=2, spp=1, interreflections=0, dtype="float32",
                                test_fraction=0.25, progress=False, seed=4))
    ds = load_dataset(flat)
    np.testing.assert_array_equal(ds.test_indices, ref.test_indices)
    for n in ds.test_indices:                  # the same pairs, rounded to float16
        wi, wo = ds.image_pair(int(n))
        np.testing.assert_allclose(wi, ref.wi[n], atol=3e-4)
        np.testing.assert_allclose(wo, ref.wo[n], atol=3e-4)
        np.testing.assert_allclose(ds.rgb[n], ref.rgb[n], rtol=2e-3)
    assert list(ds.pair_images()) == sorted(ds.test_indices)
    with pytest.raises(DatasetError, match="one pair per texel"):
        ds.image_pair(int(ds.train_indices[0]))


def test_texel_design_is_a_latin_hypercube_per_texel():
    n, texels = 16, 40
    wi, wo = texel_direction_pairs(n, texels, "stratified", seed=2)
    assert wi.shape == wo.shape == (n, texels, 3) and wi.dtype == np.float32
    np.testing.assert_allclose(np.linalg.norm(wi, axis=-1), 1, atol=1e-6)
    zmin = np.cos(np.radians(80))
    # the cap map: z = 1 - u (1 - zmin), so u = (1 - z) / (1 - zmin) is stratified
    for d in (wi, wo):
        u = (1 - d[..., 2]) / (1 - zmin)
        strata = np.sort(np.floor(u * n).astype(int), axis=0)
        assert (strata == np.arange(n)[:, None]).all()          # one per stratum, per texel
        phi = (np.arctan2(d[..., 1], d[..., 0]) / (2 * np.pi)) % 1.0
        assert (np.sort(np.floor(phi * n).astype(int), axis=0) == np.arange(n)[:, None]).all()
    # texels are independent designs, and the design is reproducible
    assert not np.allclose(wi[:, 0], wi[:, 1])
    np.testing.assert_array_equal(texel_direction_pairs(n, texels, "stratified", seed=2)[0], wi)
    s_wi, s_wo = texel_direction_pairs(n, texels, "specular", seed=2)
    h = s_wi + s_wo
    h /= np.linalg.norm(h, axis=-1, keepdims=True)
    near = h[..., 2] >= np.cos(np.radians(30)) - 1e-6
    assert (near.sum(0) >= n // 2).all()                       # half near the mirror, each texel
    with pytest.raises(ValueError, match="distribution"):
        texel_direction_pairs(4, 4, "gaussian")


def test_renderer_per_texel_equals_per_pair_rendering():
    """A per-texel call whose texels all hold one pair renders that pair's image."""
    from neubtf_mi.data.generate import Effects
    from neubtf_mi.data.presets import PRESETS
    height, albedo = PRESETS["bumps"](8, seed=1)
    r = PatchRenderer(height, albedo, height_scale=0.05)
    wi, wo = direction_pairs(2, seed=5)
    eff = Effects(parallax=True, shadows=True, interreflections=0, prefilter=True)
    per_pair = r.render(wi, wo, [0, 1], 4, 3, eff)
    bw = np.broadcast_to(wi[:, None, None, None], (2, 2, 8, 8, 3))
    bo = np.broadcast_to(wo[:, None, None, None], (2, 2, 8, 8, 3))
    np.testing.assert_array_equal(r.render(bw, bo, [0, 1], 4, 3, eff), per_pair)
    swapped = r.render(bw[::-1], bo[::-1], [0, 1], 4, 3, eff)
    assert not np.allclose(swapped[0], per_pair[0])
    with pytest.raises(ValueError, match="per-texel directions"):
        r.render(bw[:, :1], bo[:, :1], [0, 1], 4, 3, eff)


def _v2(tmp_path, n=4, h=2, w=3):
    wi = np.broadcast_to(random_dirs(n * h * w, seed=1).reshape(n, h, w, 3), (n, h, w, 3))
    wo = random_dirs(n * h * w, seed=2).reshape(n, h, w, 3)
    wi, wo = np.array(wi), np.array(wo)
    wi[0], wo[0] = wi[0, 0, 0], wo[0, 0, 0]                   # image 0: a fixed pair
    rgb = np.full((n, h, w, 3), 0.1, np.float32)
    with DatasetWriter(tmp_path / "v2", n, h, w, "float32", {}, per_texel=True,
                       test_images=[0]) as wr:
        wr.write(0, rgb, wi, wo, np.zeros(n))
        return wr.close()


@pytest.mark.parametrize("name, change, message", [
    ("wi", lambda a: a[:, :1], r"wi.npy: shape \(4, 1, 3, 3\), expected \(4, 2, 3, 3\)"),
    ("wo", lambda a: a.reshape(4, 6, 3)[:, 0], r"wo.npy: shape \(4, 3\), expected"),
    ("wi", lambda a: a * 1.1, r"wi.npy: wi\[0, 0, 0\] has length"),
    ("wo", lambda a: a * np.float32([1, 1, -1]), r"wo.npy: wo\[\d, \d, \d\] = .* below"),
])
def test_version2_bad_directions_are_refused_by_name(tmp_path, name, change, message):
    path = _v2(tmp_path)
    arr = np.load(path / f"{name}.npy")
    np.save(path / f"{name}.npy", change(arr).astype(np.float32))
    with pytest.raises(DatasetError, match=message):
        load_dataset(path)


def test_version2_test_images_must_hold_one_pair(tmp_path):
    path = _v2(tmp_path)
    edit_meta(path, lambda m: m["split"].update(test=[1], train=[0, 2, 3]))
    with pytest.raises(DatasetError, match="test image 1 has one direction per texel"):
        load_dataset(path)
    edit_meta(path, lambda m: m.update(version=1))
    with pytest.raises(DatasetError, match='"version" 1 is not supported'):
        load_dataset(path)
    with pytest.raises(ValueError, match="needs test_images"):
        DatasetWriter(tmp_path / "x", 2, 2, 2, per_texel=True)


def test_killed_generation_leaves_no_half_written_dataset(tmp_path, monkeypatch):
    """Interrupted mid-way: no dataset, no temporary directory; an older dataset at the
    same path survives an interrupted overwrite, whole."""
    h = np.zeros((8, 8), np.float32)
    a = np.full((8, 8, 3), ALBEDO, np.float32)
    kw = dict(height_scale=0.0, directions=6, lods=1, spp=1, interreflections=0,
              progress=False, batch_samples=64)         # one pair per batch
    old = generate(h, a, tmp_path / "ds", **kw)
    before = np.array(load_dataset(old).rgb)
    calls = []
    real = PatchRenderer.render

    def dies(self, *args, **kwargs):
        calls.append(1)
        if len(calls) == 3:
            raise KeyboardInterrupt                      # Ctrl-C in the third batch
        return real(self, *args, **kwargs)

    monkeypatch.setattr(PatchRenderer, "render", dies)
    for target, overwrite in ((tmp_path / "new", False), (old, True)):
        calls.clear()
        with pytest.raises(KeyboardInterrupt):
            generate(h, a, target, per_texel=True, overwrite=overwrite, **kw)
        assert sorted(p.name for p in tmp_path.iterdir()) == ["ds"]
    np.testing.assert_array_equal(load_dataset(old).rgb, before)


@pytest.mark.parametrize("host", [False, True])
def test_training_batches_read_each_texels_own_pair(flat, monkeypatch, host):
    from neubtf_mi.train import batches as sampler_mod
    if host:
        monkeypatch.setattr(sampler_mod, "DEVICE_BYTES_LIMIT", 0)
    ds = load_dataset(flat)
    s = sampler_mod.DatasetBatches(ds, 2048, seed=1)
    assert s.host == host
    b = s(5)
    uv, wi, wo, rgb = (np.array(getattr(b, k).numpy()).T for k in ("uv", "wi", "wo", "rgb"))
    x = np.floor(uv[:, 0] * 8).astype(int)
    y = np.floor(uv[:, 1] * 8).astype(int)
    # the target is the flat Lambertian value of the query's own light direction
    np.testing.assert_allclose(rgb[:, 0], ALBEDO * wi[:, 2] / np.pi, rtol=2e-4, atol=1e-6)
    # and (wi, wo) is one of the training images' pairs at that very texel
    tr = ds.train_indices
    for k in range(0, 2048, 97):
        hit = np.flatnonzero(np.all(np.abs(ds.wi[tr, y[k], x[k]] - wi[k]) < 1e-6, axis=1))
        assert len(hit) == 1
        np.testing.assert_allclose(ds.wo[tr[hit[0]], y[k], x[k]], wo[k], atol=1e-6)


def test_eval_and_preview_on_per_texel_data(flat, tmp_path):
    from neubtf_mi.cli.preview import contact_sheet
    from neubtf_mi.model import NeuralBTF, poster_config
    from neubtf_mi.cli.eval import comparison_image
    from neubtf_mi.train.heldout import evaluate
    ds = load_dataset(flat)
    model = NeuralBTF.create(poster_config(4, resolution=8, hidden=8, seed=1))
    out = evaluate(model, ds)
    assert out["images"] == len(ds.test_indices) and out["samples"] == len(ds.test_indices) * 64
    comparison_image(model, ds, tmp_path / "cmp.png", n=2)
    contact_sheet(flat, tmp_path / "sheet.png", pairs=2)
    assert (tmp_path / "cmp.png").stat().st_size > 0 and (tmp_path / "sheet.png").is_file()
    meta = json.loads((flat / "meta.json").read_text())
    assert meta["split"]["by"] == "fixed-pair images"
