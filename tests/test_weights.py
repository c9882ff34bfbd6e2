"""The weights file: exact round trip, versioning, validation with named errors."""

import json
import zipfile

import numpy as np
import pytest

from neubtf_mi.model import weights
from neubtf_mi.model.weights import WeightsError

from conftest import pt2, random_dirs, to_np, vec3


def test_round_trip_is_exact(any_model, tmp_path):
    path = weights.save(any_model, tmp_path / "m.npz", info={"note": "test"})
    loaded = weights.load(path)
    assert loaded.cfg == any_model.cfg
    assert loaded.info == {"note": "test"}
    a, b = weights.to_arrays(any_model), weights.to_arrays(loaded)
    assert a.keys() == b.keys()
    for k in a:
        assert np.array_equal(a[k], b[k]), k
    uv, wi, wo = pt2(np.random.default_rng(0).random((64, 2))), vec3(random_dirs(64, 1)), \
        vec3(random_dirs(64, 2))
    assert np.array_equal(to_np(any_model.eval(uv, wi, wo, 0.5)),
                          to_np(loaded.eval(uv, wi, wo, 0.5)))


def test_file_is_plain_arrays_without_pickle(small_model, tmp_path):
    path = weights.save(small_model, tmp_path / "m.npz")
    with np.load(path, allow_pickle=False) as npz:
        header = json.loads(npz["header"].tobytes())
        assert all(npz[k].dtype != object for k in npz.files)
    assert header["format"] == "neubtf-weights" and header["version"] == weights.FORMAT_VERSION == 3
    assert header["config"]["sampling"] == "cat"


def _rewrite(path, change):
    with np.load(path, allow_pickle=False) as npz:
        arrays = {k: npz[k] for k in npz.files}
    header = json.loads(arrays["header"].tobytes())
    change(arrays, header)
    arrays["header"] = np.frombuffer(json.dumps(header).encode(), np.uint8)
    np.savez(path, **arrays)


@pytest.mark.parametrize("change,message", [
    (lambda a, h: h.update(version=99), "version 99"),
    (lambda a, h: h.update(format="other"), "format is 'other'"),
    (lambda a, h: a.update({"decoder.pyramid.0": a["decoder.pyramid.0"][:-1]}), "shape"),
    (lambda a, h: a["decoder.mlp.1.weight"].__setitem__((0, 0), np.nan), "NaN or Inf"),
    (lambda a, h: a.update({"decoder.mlp.0.bias": a["decoder.mlp.0.bias"].astype(np.float64)}),
     "dtype"),
    (lambda a, h: a.pop("offset.mlp.2.bias"), "missing arrays"),
    (lambda a, h: h["config"].update(channels=5), "shape"),
    (lambda a, h: h["config"].update(bogus=1), "unknown keys"),
])
def test_bad_files_fail_with_a_message_naming_the_file(small_model, tmp_path, change, message):
    path = weights.save(small_model, tmp_path / "bad.npz")
    _rewrite(path, change)
    with pytest.raises(WeightsError, match=message) as exc:
        weights.load(path)
    assert "bad.npz" in str(exc.value)


def test_missing_and_non_npz_files(tmp_path):
    with pytest.raises(WeightsError, match="no such weights file"):
        weights.load(tmp_path / "absent.npz")
    junk = tmp_path / "junk.npz"
    junk.write_bytes(b"not a zip")
    with pytest.raises(WeightsError, match="junk.npz"):
        weights.load(junk)


def test_save_is_atomic_and_keeps_the_old_file_on_failure(small_model, tmp_path, monkeypatch):
    path = weights.save(small_model, tmp_path / "m.npz")
    before = path.read_bytes()

    def broken(*args, **kwargs):
        raise OSError("disk full")
    monkeypatch.setattr(np, "savez", broken)
    with pytest.raises(OSError):
        weights.save(small_model, path)
    assert path.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["m.npz"]


# ----------------------------------------------------------------------------- provenance

OLD_RECORD = {"path": "/abs/machine/out/data/bumps", "material": "bumps",
              "effects": {"parallax": True}, "resolution": [64, 64]}


def _zip_entries(path):
    with zipfile.ZipFile(path) as z:
        return {n: z.read(n) for n in z.namelist()}


def test_old_path_record_loads_and_reads_as_a_name(small_model, tmp_path):
    path = weights.save(small_model, tmp_path / "old.npz", info={"dataset": OLD_RECORD})
    model = weights.load(path)
    assert weights.trained_on(model.info) == ("bumps", None)
    assert weights.trained_on({}) == (None, None)
    meta = {"format": "neubtf-dataset", "material": "bumps"}
    assert weights.trained_on({"dataset": weights.dataset_record("bumps", meta)}) == \
        ("bumps", meta)


def test_rewrite_info_keeps_the_network_bit_identical(small_model, tmp_path):
    path = weights.save(small_model, tmp_path / "m.npz", info={"dataset": OLD_RECORD, "x": 1})
    before = _zip_entries(path)
    eval_before = weights.to_arrays(weights.load(path))
    record = weights.dataset_record("bumps", {"material": "bumps", "lods": [0, 1, 2]})
    weights.rewrite_info(path, {"dataset": record, "x": 1})
    after = _zip_entries(path)
    assert before.keys() == after.keys()
    changed = [n for n in before if before[n] != after[n]]
    assert changed == ["header.npy"]                     # every array byte for byte
    loaded = weights.load(path)
    assert loaded.info == {"dataset": record, "x": 1}
    assert loaded.cfg == small_model.cfg
    for k, a in weights.to_arrays(loaded).items():
        assert a.tobytes() == eval_before[k].tobytes(), k
    assert [p.name for p in tmp_path.iterdir()] == ["m.npz"]    # no temporary left


def test_rewrite_info_refuses_a_bad_file_and_leaves_it(tmp_path):
    junk = tmp_path / "junk.npz"
    junk.write_bytes(b"not a zip")
    with pytest.raises(WeightsError, match="junk.npz"):
        weights.rewrite_info(junk, {})
    assert junk.read_bytes() == b"not a zip"


def _rewrite_header(path, change):
    with np.load(path) as npz:
        arrays = {k: npz[k] for k in npz.files}
    header = json.loads(arrays["header"].tobytes())
    change(header)
    arrays["header"] = np.frombuffer(json.dumps(header).encode(), np.uint8)
    np.savez(path, **arrays)


def test_trained_lod_range_is_recorded_and_derived_for_old_files(small_model, tmp_path):
    top = small_model.cfg.levels - 1
    small_model.lod_range = (0.0, 2.0)
    path = weights.save(small_model, tmp_path / "m.npz", info={"dataset": {"lods": [0, 1]}})
    assert weights.load(path).lod_range == (0.0, 2.0)          # the header wins
    assert weights.info(path)["lod_range"] == [0.0, 2.0]
    _rewrite_header(path, lambda h: h.pop("lod_range"))         # a file from before
    assert weights.load(path).lod_range == (0.0, 1.0)          # from the dataset's lods
    record = weights.dataset_record("d", {"lods": [1, 3]})       # the provenance record
    _rewrite_header(path, lambda h: h["info"].update(dataset=record))
    assert weights.load(path).lod_range == (1.0, 3.0)          # from its meta.json
    _rewrite_header(path, lambda h: h.pop("info"))
    assert weights.load(path).lod_range == (0.0, float(top))   # every level
    for bad in ([0, top + 1], [2, 1], "x"):
        _rewrite_header(path, lambda h: h.update(lod_range=bad))
        with pytest.raises(WeightsError, match="lod_range"):
            weights.load(path)


def test_shipped_materials_know_their_trained_range():
    from pathlib import Path
    root = Path(__file__).resolve().parents[1] / "scenes" / "materials"
    for path in sorted(root.glob("*.npz")):
        name, meta = weights.trained_on(weights.info(path)["info"])
        assert name == path.stem and meta is not None, path      # provenance, no path
        lods = meta["lods"]
        assert weights.load(path).lod_range == (min(lods), max(lods)), path
