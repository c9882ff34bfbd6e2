"""The dataset format: numpy-only writing/reading, split by direction pair, validation
messages that name the file, atomic writes, chunked writing."""

from __future__ import annotations

import json

import numpy as np
import pytest

from neubtf_mi.data import (FORMAT_NAME, FORMAT_VERSION, DatasetError, DatasetWriter,
                            load_dataset, write_dataset)
from neubtf_mi.data.dataset import dataset_nbytes


def _arrays(n_pairs=10, lods=(0, 1), h=4, w=6, seed=0):
    rng = np.random.default_rng(seed)
    d = rng.normal(size=(2, n_pairs, 3))
    d[..., 2] = np.abs(d[..., 2]) + 0.1
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    L = len(lods)
    wi, wo = np.repeat(d[0], L, 0), np.repeat(d[1], L, 0)
    lod = np.tile(np.asarray(lods, np.float32), n_pairs)
    rgb = rng.random((n_pairs * L, h, w, 3)).astype(np.float32)
    return rgb, wi, wo, lod


def test_roundtrip_memmap_and_split_by_pair(tmp_path):
    rgb, wi, wo, lod = _arrays(n_pairs=20, lods=(0, 1, 2))
    path = write_dataset(tmp_path / "ds", rgb, wi, wo, lod,
                         meta={"effects": {"parallax": True, "interreflections": 2}},
                         test_fraction=0.25, seed=3)
    ds = load_dataset(path)
    assert isinstance(ds.rgb, np.memmap) and not ds.rgb.flags.writeable
    np.testing.assert_array_equal(ds.rgb, rgb)
    np.testing.assert_allclose(ds.wi, wi, atol=1e-7)
    assert ds.wo.dtype == np.float32 and ds.lod.dtype == np.float32
    assert ds.resolution == (4, 6) and len(ds) == 60
    assert ds.effects == {"parallax": True, "interreflections": 2}
    assert ds.meta["format"] == FORMAT_NAME and ds.meta["version"] == FORMAT_VERSION == 2
    assert ds.meta["directions"] == "per image" and not ds.per_texel
    train, test = set(ds.train_indices), set(ds.test_indices)
    assert train.isdisjoint(test) and train | test == set(range(60))
    assert len(test) == 5 * 3                                # 25 % of 20 pairs, 3 levels
    pair_of = {i: (tuple(ds.wi[i]), tuple(ds.wo[i])) for i in range(60)}
    assert {pair_of[i] for i in train}.isdisjoint({pair_of[i] for i in test})
    assert not any(p.name.startswith("ds.tmp") for p in tmp_path.iterdir())


def test_refuses_to_clobber_unless_overwrite(tmp_path):
    rgb, wi, wo, lod = _arrays()
    write_dataset(tmp_path / "ds", rgb, wi, wo, lod, meta={})
    with pytest.raises(FileExistsError, match="overwrite"):
        write_dataset(tmp_path / "ds", rgb, wi, wo, lod, meta={})
    write_dataset(tmp_path / "ds", rgb * 0.5, wi, wo, lod, meta={}, overwrite=True)
    np.testing.assert_allclose(load_dataset(tmp_path / "ds").rgb, rgb * 0.5)
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "notes.txt").write_text("mine")
    with pytest.raises(FileExistsError, match="not a neubtf dataset"):
        write_dataset(tmp_path / "other", rgb, wi, wo, lod, meta={}, overwrite=True)
    assert (tmp_path / "other" / "notes.txt").exists()


def test_chunked_writer(tmp_path):
    rgb, wi, wo, lod = _arrays(n_pairs=8, lods=(0,))
    with DatasetWriter(tmp_path / "ds", 8, 4, 6, "float16", {"material": "x"}) as w:
        for start in range(0, 8, 3):
            w.write(start, rgb[start:start + 3], wi[start:start + 3], wo[start:start + 3],
                    lod[start:start + 3])
        w.close()
    ds = load_dataset(tmp_path / "ds")
    assert ds.rgb.dtype == np.float16 and ds.meta["material"] == "x"
    np.testing.assert_allclose(ds.rgb, rgb, atol=1e-3)
    # A chunk that was never written is an error, and nothing is left behind.
    w = DatasetWriter(tmp_path / "ds2", 8, 4, 6, "float32", {})
    w.write(0, rgb[:4], wi[:4], wo[:4], lod[:4])
    with pytest.raises(ValueError, match="image 4 was never written"):
        w.close()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ds"]


def test_exception_discards_temporary_directory(tmp_path):
    with pytest.raises(RuntimeError):
        with DatasetWriter(tmp_path / "ds", 2, 2, 2, "float32", {}):
            raise RuntimeError("boom")
    assert list(tmp_path.iterdir()) == []


def test_hand_written_with_numpy_only(tmp_path):
    """The snippet of docs/dataset_format.md, verbatim in spirit."""
    d = tmp_path / "by_hand"
    d.mkdir()
    N, H, W = 4, 8, 8
    theta = np.radians([0, 30, 45, 60])
    wi = np.stack([np.sin(theta), np.zeros(N), np.cos(theta)], 1).astype(np.float32)
    wo = np.tile(np.float32([0, 0, 1]), (N, 1))
    a = 0.5
    rgb = np.broadcast_to((a * wi[:, 2] / np.pi)[:, None, None, None], (N, H, W, 3))
    np.save(d / "rgb.npy", rgb.astype(np.float16))
    np.save(d / "wi.npy", wi)
    np.save(d / "wo.npy", wo)
    np.save(d / "lod.npy", np.zeros(N, np.float32))
    meta = {"format": "neubtf-dataset", "version": 2, "directions": "per image",
            "resolution": [H, W],
            "effects": {"parallax": False, "shadows": False, "interreflections": 0,
                        "prefilter": False},
            "split": {"train": [0, 1, 3], "test": [2]}}
    (d / "meta.json").write_text(json.dumps(meta))
    ds = load_dataset(d)
    assert list(ds.test_indices) == [2] and ds.effects["parallax"] is False


@pytest.mark.parametrize("version", [1, 3, None])
def test_other_versions_are_refused_naming_the_version(tmp_path, version):
    """A per-image dataset as version 1 wrote it (no "directions") and any other
    version: one line naming meta.json, the version and the one read."""
    rgb, wi, wo, lod = _arrays()
    path = write_dataset(tmp_path / "ds", rgb, wi, wo, lod, meta={})
    meta = json.loads((path / "meta.json").read_text())
    meta["version"] = version
    if version == 1:
        del meta["directions"]
    (path / "meta.json").write_text(json.dumps(meta))
    with pytest.raises(DatasetError) as info:
        load_dataset(path)
    assert str(info.value) == (f'{path / "meta.json"}: neubtf-dataset "version" {version!r} '
                               "is not supported; this reader reads version 2 only")


@pytest.mark.parametrize("directions", [None, "per pixel"])
def test_directions_layout_is_required(tmp_path, directions):
    rgb, wi, wo, lod = _arrays()
    path = write_dataset(tmp_path / "ds", rgb, wi, wo, lod, meta={})
    meta = json.loads((path / "meta.json").read_text())
    meta.pop("directions")
    if directions is not None:
        meta["directions"] = directions
    (path / "meta.json").write_text(json.dumps(meta))
    with pytest.raises(DatasetError, match=f'meta.json: "directions" is {directions!r}; '
                                           'expected "per image" or "per texel"'):
        load_dataset(path)


@pytest.mark.parametrize("umask", [0o022, 0o002])
def test_dataset_directory_gets_the_mode_of_a_new_folder(tmp_path, umask):
    import os
    old = os.umask(umask)
    try:
        path = write_dataset(tmp_path / "ds", *_arrays(), meta={})
        (tmp_path / "mine").mkdir()
    finally:
        os.umask(old)
    mode = path.stat().st_mode & 0o777
    assert mode == 0o777 & ~umask == (tmp_path / "mine").stat().st_mode & 0o777, oct(mode)


def _corrupt(tmp_path, name, value):
    rgb, wi, wo, lod = _arrays()
    path = write_dataset(tmp_path / "ds", rgb, wi, wo, lod, meta={})
    if name == "meta.json":
        meta = json.loads((path / name).read_text())
        meta.update(value)
        (path / name).write_text(json.dumps(meta))
    else:
        np.save(path / f"{name}.npy", value(dict(rgb=rgb, wi=wi, wo=wo, lod=lod)[name]))
    return path


@pytest.mark.parametrize("name, change, message", [
    ("wi", lambda a: a * 1.01, "unit"),
    ("wo", lambda a: a * np.float32([1, 1, -1]), "below the surface"),
    ("wi", lambda a: a[:-1], "shape"),
    ("lod", lambda a: a - 5, ">= 0"),
    ("rgb", lambda a: np.where(np.arange(a.size).reshape(a.shape) == 3 * 72 + 5, np.nan, a), "image 3"),
    ("rgb", lambda a: -a, "negative"),
    ("rgb", lambda a: a[..., :2], "[N, H, W, 3]"),
    ("rgb", lambda a: a.astype(np.float64), "dtype"),
    ("rgb", lambda a: np.array([None] * 4, dtype=object), "pickle"),
    ("meta.json", {"format": "something-else"}, '"format"'),
    ("meta.json", {"version": 99}, '"version"'),
    ("meta.json", {"resolution": [3, 3]}, "resolution"),
    ("meta.json", {"split": {"train": [0, 1], "test": [1]}}, "disjoint"),
    ("meta.json", {"split": {"train": [0, 1000], "test": []}}, "outside"),
])
def test_validation_names_the_file(tmp_path, name, change, message):
    path = _corrupt(tmp_path, name, change)
    with pytest.raises(DatasetError) as info:
        load_dataset(path)
    text = str(info.value)
    file = name if name.endswith(".json") else f"{name}.npy"
    assert str(path / file) in text and message in text, text


def test_missing_pieces(tmp_path):
    with pytest.raises(DatasetError, match="not a dataset directory"):
        load_dataset(tmp_path / "nope")
    rgb, wi, wo, lod = _arrays()
    path = write_dataset(tmp_path / "ds", rgb, wi, wo, lod, meta={})
    (path / "lod.npy").unlink()
    with pytest.raises(DatasetError, match=r"lod\.npy: missing"):
        load_dataset(path)


def test_size_on_disk_formula(tmp_path):
    rgb, wi, wo, lod = _arrays(n_pairs=6, lods=(0, 1), h=5, w=7)
    path = write_dataset(tmp_path / "ds", rgb.astype(np.float16), wi, wo, lod, meta={})
    on_disk = sum((path / f"{n}.npy").stat().st_size for n in ("rgb", "wi", "wo", "lod"))
    assert on_disk == dataset_nbytes(12, 5, 7, "float16")


def test_overwrite_is_atomic_when_the_final_rename_fails(tmp_path, monkeypatch):
    """The old dataset is moved aside, not deleted, until the new one is in place: a
    failing final rename puts it back whole (no rmtree-then-rename window)."""
    import os
    from neubtf_mi import atomic
    rgb, wi, wo, lod = _arrays(n_pairs=4, lods=(0,))
    path = write_dataset(tmp_path / "ds", rgb, wi, wo, lod, meta={})
    real = os.replace

    def fails_into_place(src, dst):
        if ".tmp-" in str(src):
            raise OSError("disk full")
        return real(src, dst)

    monkeypatch.setattr(atomic.os, "replace", fails_into_place)
    with pytest.raises(OSError, match="disk full"):
        write_dataset(path, rgb * 0 + 0.5, wi, wo, lod, meta={}, overwrite=True)
    np.testing.assert_array_equal(load_dataset(path).rgb, rgb)
    monkeypatch.setattr(atomic.os, "replace", real)
    write_dataset(path, np.full_like(rgb, 0.5), wi, wo, lod, meta={}, overwrite=True)
    assert (np.asarray(load_dataset(path).rgb) == 0.5).all()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ds"]
