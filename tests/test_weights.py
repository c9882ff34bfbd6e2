"""The weights file: exact round trip, versioning, validation with named errors."""

import json

import numpy as np
import pytest

from neubtf_mi.model import weights
from neubtf_mi.model.weights import WeightsError

from helpers import pt2, random_dirs, to_np, vec3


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
    assert header["format"] == "neubtf-weights" and header["version"] == weights.FORMAT_VERSION == 4
    assert header["config"]["pyramid_mode"] == "cat"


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
    (lambda a, h: h.update(info=[1]), "header 'info' is not an object"),
])
def test_bad_files_fail_with_a_message_naming_the_file(small_model, tmp_path, change, message):
    path = weights.save(small_model, tmp_path / "bad.npz")
    _rewrite(path, change)
    with pytest.raises(WeightsError, match=message) as exc:
        weights.load(path)
    assert "bad.npz" in str(exc.value)


def test_a_file_of_another_lobe_is_refused_naming_the_lobe(tmp_path):
    """A configuration-5 file whose decoder has another number of lobe outputs (an older
    lobe's) is refused with the reason, not loaded into the wrong parameters."""
    from neubtf_mi.model import NeuralBTF, lobe, poster_config
    model = NeuralBTF.create(poster_config(5, resolution=8, parallax=False, seed=1))
    path = weights.save(model, tmp_path / "lobe.npz")
    last = f"decoder.mlp.{model.cfg.depth}"
    _rewrite(path, lambda a, h: a.update({f"{last}.weight": a[f"{last}.weight"][:-2],
                                          f"{last}.bias": a[f"{last}.bias"][:-2]}))
    with pytest.raises(WeightsError, match=f"lobe.npz.*lobe has {lobe.OUTPUTS} outputs"):
        weights.load(path)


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


@pytest.mark.parametrize("version", [1, 2, 3, None])
def test_other_versions_are_refused_naming_the_file_and_version(small_model, tmp_path, version):
    path = weights.save(small_model, tmp_path / f"v{version}.npz")

    def older(arrays, header):
        header["version"] = version
        if version == 1:                     # version 1 had no sampler record
            header.pop("sampler")
    _rewrite(path, older)
    with pytest.raises(WeightsError) as exc:
        weights.load(path)
    message = str(exc.value)
    assert message.startswith(f"{path}: neubtf-weights version {version!r} is not supported")
    assert message.endswith("reads version 4 only") and "\n" not in message
    with pytest.raises(WeightsError, match=f"version {version!r} is not supported"):
        weights.info(path)


@pytest.mark.parametrize("key", ["config", "lod_range", "sampler", "info"])
def test_every_header_key_is_required(small_model, tmp_path, key):
    path = weights.save(small_model, tmp_path / "m.npz")
    _rewrite(path, lambda a, h: h.pop(key))
    with pytest.raises(WeightsError, match=f"m.npz: header has no '{key}'"):
        weights.load(path)


# ----------------------------------------------------------------------------- provenance

def test_provenance_is_the_dataset_name_and_meta(small_model, tmp_path):
    meta = {"format": "neubtf-dataset", "material": "bumps", "lods": [0, 1]}
    path = weights.save(small_model, tmp_path / "m.npz",
                        info={"dataset": weights.dataset_record("bumps", meta)})
    assert weights.trained_on(weights.load(path).info) == ("bumps", meta)
    assert weights.trained_on({}) == (None, None)
    # a record without the dataset's meta.json (an absolute path, say) names nothing
    assert weights.trained_on({"dataset": {"path": "/abs/out/data/bumps"}}) == (None, None)


def test_trained_lod_range_is_recorded_and_checked(small_model, tmp_path):
    top = small_model.cfg.levels - 1
    small_model.lod_range = (0.0, 2.0)
    path = weights.save(small_model, tmp_path / "m.npz")
    assert weights.load(path).lod_range == (0.0, 2.0)
    assert weights.info(path)["lod_range"] == [0.0, 2.0]
    for bad in ([0, top + 1], [2, 1], "x"):
        _rewrite(path, lambda a, h: h.update(lod_range=bad))
        with pytest.raises(WeightsError, match="lod_range"):
            weights.load(path)


def test_shipped_materials_are_the_current_format_and_know_their_range():
    from pathlib import Path
    root = Path(__file__).resolve().parents[1] / "scenes" / "materials"
    paths = sorted(root.glob("*.npz"))
    assert paths
    for path in paths:
        with np.load(path, allow_pickle=False) as npz:
            header = json.loads(npz["header"].tobytes())
        assert header["version"] == weights.FORMAT_VERSION, path
        name, meta = weights.trained_on(weights.info(path)["info"])
        assert name == path.stem and meta is not None, path      # provenance, no path
        lods = meta["lods"]
        assert weights.load(path).lod_range == (min(lods), max(lods)), path
