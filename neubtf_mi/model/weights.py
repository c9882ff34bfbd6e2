"""The weights file: a trained neural BTF as plain arrays plus its configuration.

Format ``neubtf-weights`` version 3: one uncompressed ``.npz`` (a zip of
``.npy`` files, readable with ``numpy.load(path, allow_pickle=False)``):

``header``
    a UTF-8 JSON document stored as a ``uint8`` array::

        {"format": "neubtf-weights", "version": 3,
         "config": {...ModelConfig fields...},
         "lod_range": [lo, hi],
         "sampler": {"kind": "separable", ...its config fields...} or null,
         "info": {...free-form: data it was trained on, steps, PSNR...}}

    ``info["dataset"]`` (written by ``neubtf train``) is the provenance:
    ``{"name": <dataset directory name>, "meta": <its meta.json content>}``,
    no path of the machine that trained it. Files written before this record
    have ``{"path": "/abs/...", "material": ..., ...}`` instead; they load the
    same, and :func:`trained_on` reads both.

    ``lod_range`` is the range of levels of detail the training data covered
    (``NeuralBTF.lod_range``); the renderer clamps lookups to it. Optional:
    files written before it existed get ``[min, max]`` of
    ``info.dataset.lods`` (what ``neubtf train`` recorded), else every pyramid
    level ``[0, levels - 1]``.

``<module>.pyramid.<k>``
    level ``k`` of a module's neural texture, ``float32 [size_k, size_k, C]``
    (``module`` is ``decoder``, and ``offset`` when ``config.parallax``).
``<module>.mlp.<j>.weight`` / ``<module>.mlp.<j>.bias``
    Linear layer ``j``: ``float32 [out, in]`` and ``[out]``; ``y = W x + b``.
``sampler.mlp.<j>.weight`` / ``sampler.mlp.<j>.bias``
    only when ``header["sampler"]`` is set: the learned importance sampler's
    layers (:mod:`neubtf_mi.model.importance_sampler`, ``neubtf train-sampler``).

Versions: 2 added the optional ``sampler``; 3 its ``kind`` (the histogram
sampler; a version 2 sampler record has no ``kind`` and is a lobe sampler). The
``separable`` kind came later within version 3: a reader without it names the
kind it does not know.
Version 1 files (no sampler) load as before, and the BSDF samples their cosine.

Loading checks the format and version, every array's presence, dtype and
shape against the configuration, and that all values are finite. Saving is
atomic (a temporary file renamed over the target), so an interrupted save
never leaves a half-written file where a good one was.
"""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

import numpy as np

from ..atomic import atomic_savez, atomic_target
from . import mlp
from .config import ModelConfig
from .importance_sampler import ImportanceSampler, SamplerConfig
from .neural_btf import NeuralBTF

FORMAT_NAME = "neubtf-weights"
FORMAT_VERSION = 3
#: Versions this code reads (1: before the learned sampler; 2: before its kinds).
READABLE_VERSIONS = (1, 2, 3)


class WeightsError(ValueError):
    """A weights file is missing, malformed, or inconsistent with its config."""


def to_arrays(model: NeuralBTF) -> dict[str, np.ndarray]:
    arrays = {}
    for name, m in model.modules().items():
        for k, level in enumerate(m.pyramid.to_numpy()):
            arrays[f"{name}.pyramid.{k}"] = level
        for j, (w, b) in enumerate(m.layers()):
            arrays[f"{name}.mlp.{j}.weight"] = w
            arrays[f"{name}.mlp.{j}.bias"] = b
    if model.sampler is not None:
        for j, (w, b) in enumerate(model.sampler.layers()):
            arrays[f"sampler.mlp.{j}.weight"] = w
            arrays[f"sampler.mlp.{j}.bias"] = b
    return arrays


def expected_shapes(cfg: ModelConfig, sampler=None) -> dict[str, tuple]:
    model = NeuralBTF(cfg)   # structure only: no allocation
    shapes = {}
    if sampler is not None:
        for j, (i, o) in enumerate(ImportanceSampler(sampler, cfg.features).layer_sizes()):
            shapes[f"sampler.mlp.{j}.weight"] = (o, i)
            shapes[f"sampler.mlp.{j}.bias"] = (o,)
    for name, m in model.modules().items():
        for k, s in enumerate(cfg.level_sizes()):
            shapes[f"{name}.pyramid.{k}"] = (s, s, cfg.channels)
        for j, (i, o) in enumerate(mlp.layer_sizes(m.n_in, cfg.hidden, cfg.depth, m.n_out)):
            shapes[f"{name}.mlp.{j}.weight"] = (o, i)
            shapes[f"{name}.mlp.{j}.bias"] = (o,)
    return shapes


def save(model: NeuralBTF, path, info: dict | None = None) -> Path:
    """Write ``model`` to ``path`` (``.npz``) atomically; returns the path."""
    path = Path(path)
    header = {"format": FORMAT_NAME, "version": FORMAT_VERSION,
              "config": model.cfg.to_dict(), "lod_range": list(model.lod_range),
              "sampler": model.sampler.cfg.to_dict() if model.sampler is not None else None,
              "info": info or {}}
    arrays = to_arrays(model)
    arrays["header"] = np.frombuffer(json.dumps(header, indent=1).encode(), dtype=np.uint8)
    atomic_savez(path, arrays)
    return path


def read(path) -> tuple[dict, dict[str, np.ndarray]]:
    """Validated ``(header, arrays)`` of a weights file, without building a model."""
    path = Path(path)
    if not path.is_file():
        raise WeightsError(f"{path}: no such weights file")
    try:
        with np.load(path, allow_pickle=False) as npz:
            arrays = {k: npz[k] for k in npz.files}
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
        raise WeightsError(f"{path}: not a readable .npz weights file ({exc})") from None
    if "header" not in arrays:
        raise WeightsError(f"{path}: no 'header' entry; not a {FORMAT_NAME} file")
    try:
        header = json.loads(arrays.pop("header").tobytes().decode())
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise WeightsError(f"{path}: header is not valid JSON ({exc})") from None
    if not isinstance(header, dict) or header.get("format") != FORMAT_NAME:
        raise WeightsError(f"{path}: format is {header.get('format')!r}, expected {FORMAT_NAME!r}"
                           if isinstance(header, dict) else f"{path}: header is not an object")
    if header.get("version") not in READABLE_VERSIONS:
        raise WeightsError(f"{path}: format version {header.get('version')!r} is not supported "
                           f"(this neubtf_mi reads versions {READABLE_VERSIONS})")
    try:
        cfg = ModelConfig.from_dict(header.get("config", {}))
    except (TypeError, ValueError) as exc:
        raise WeightsError(f"{path}: bad configuration: {exc}") from None
    sampler = header.get("sampler")
    if sampler is not None:
        try:
            sampler = SamplerConfig.from_dict(sampler)
        except (TypeError, ValueError, AttributeError) as exc:
            raise WeightsError(f"{path}: bad sampler configuration: {exc}") from None
    expected = expected_shapes(cfg, sampler)
    missing = sorted(set(expected) - set(arrays))
    extra = sorted(set(arrays) - set(expected))
    if missing:
        raise WeightsError(f"{path}: missing arrays {missing[:5]}{' ...' if len(missing) > 5 else ''}")
    if extra:
        raise WeightsError(f"{path}: unexpected arrays {extra[:5]} for its configuration")
    for key, shape in expected.items():
        a = arrays[key]
        if a.dtype != np.float32:
            raise WeightsError(f"{path}: array {key!r} has dtype {a.dtype}, expected float32")
        if a.shape != shape:
            raise WeightsError(f"{path}: array {key!r} has shape {a.shape}, expected {shape} "
                               f"for its configuration")
        if not np.all(np.isfinite(a)):
            raise WeightsError(f"{path}: array {key!r} contains NaN or Inf values")
    header["config"] = cfg
    header["sampler"] = sampler
    header["lod_range"] = _lod_range(path, header, cfg)
    return header, arrays


def _lod_range(path, header: dict, cfg: ModelConfig) -> tuple[float, float]:
    """The header's trained lod range, or the one derived for older files."""
    top = float(cfg.levels - 1)
    value = header.get("lod_range")
    if value is None:
        # The old provenance record has the dataset's "lods"; the new one its meta.json.
        dataset = (header.get("info") or {}).get("dataset") or {}
        lods = dataset.get("lods") or (dataset.get("meta") or {}).get("lods")
        value = [min(lods), max(lods)] if lods else [0.0, top]
    try:
        lo, hi = (float(v) for v in value)
    except (TypeError, ValueError):
        raise WeightsError(f"{path}: lod_range {value!r} is not a pair of numbers") from None
    if not 0.0 <= lo <= hi <= top:
        raise WeightsError(f"{path}: lod_range {value!r} must satisfy 0 <= lo <= hi <= "
                           f"{top:g} (levels - 1)")
    return lo, hi


def load(path) -> NeuralBTF:
    """Build the neural BTF stored in ``path`` (see module doc). Needs a JIT variant."""
    header, arrays = read(path)
    cfg = header["config"]
    model = NeuralBTF(cfg)
    for name, m in model.modules().items():
        m.pyramid.from_numpy([arrays[f"{name}.pyramid.{k}"] for k in range(cfg.levels)])
        n_layers = cfg.depth + 1
        m.set_layers([(arrays[f"{name}.mlp.{j}.weight"], arrays[f"{name}.mlp.{j}.bias"])
                      for j in range(n_layers)])
    if header["sampler"] is not None:
        model.sampler = ImportanceSampler(header["sampler"], cfg.features)
        model.sampler.set_layers([(arrays[f"sampler.mlp.{j}.weight"],
                                   arrays[f"sampler.mlp.{j}.bias"])
                                  for j in range(header["sampler"].depth + 1)])
    model.info = header.get("info", {})
    model.lod_range = header["lod_range"]
    return model


def dataset_record(name: str, meta: dict) -> dict:
    """The provenance record ``info["dataset"]``: a dataset's name and meta.json."""
    return {"name": str(name), "meta": meta}


def trained_on(info: dict) -> tuple[str | None, dict | None]:
    """``(dataset name, meta.json content or None)`` from a weights file's ``info``.

    Old files recorded an absolute ``path`` and a few meta fields: their name is
    the path's last component and their meta is ``None`` (not recorded).
    """
    d = info.get("dataset") or {}
    if "name" in d:
        return d["name"], d.get("meta")
    if "path" in d:
        return Path(str(d["path"])).name, None
    return None, None


def rewrite_info(path, info: dict) -> Path:
    """Replace the ``info`` of a weights file in place, atomically.

    Every other entry is copied as it is (the arrays stay bit-identical: they are
    read and written as raw ``.npy`` bytes, checked after writing).
    """
    path = Path(path)
    header, _ = read(path)                    # validates the file first
    sampler = header["sampler"]
    header = {**header, "config": header["config"].to_dict(), "info": info,
              "sampler": sampler.to_dict() if sampler is not None else None}
    with zipfile.ZipFile(path) as z:
        entries = {n: z.read(n) for n in z.namelist() if n != "header.npy"}
    raw = _npy_bytes(np.frombuffer(json.dumps(header, indent=1).encode(), dtype=np.uint8))
    with atomic_target(path) as tmp:
        with zipfile.ZipFile(tmp, "w", zipfile.ZIP_STORED) as z:
            z.writestr("header.npy", raw)
            for name, data in entries.items():
                z.writestr(name, data)
        with zipfile.ZipFile(tmp) as z:           # the network itself must be untouched
            if any(z.read(n) != data for n, data in entries.items()):
                raise WeightsError(f"{path}: rewriting the header changed an array; "
                                   "the original file is kept")
        read(tmp)
    return path


def _npy_bytes(a: np.ndarray) -> bytes:
    import io
    buf = io.BytesIO()
    np.lib.format.write_array(buf, a, allow_pickle=False)
    return buf.getvalue()


def info(path) -> dict:
    """Header (config as a dict) of a weights file plus its size in MB."""
    header, arrays = read(path)
    cfg = header["config"]
    floats = sum(a.size for a in arrays.values())
    sampler = header["sampler"]
    return {"path": str(path), "config": cfg.to_dict(), "lod_range": list(header["lod_range"]),
            "sampler": sampler.to_dict() if sampler is not None else None,
            "info": header.get("info", {}),
            "floats": int(floats), "mb": floats * 4 / 1e6}

