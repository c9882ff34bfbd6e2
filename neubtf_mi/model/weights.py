"""The weights file: a trained neural BTF as plain arrays plus its configuration.

Format ``neubtf-weights`` version 4: one uncompressed ``.npz`` (a zip of
``.npy`` files, readable with ``numpy.load(path, allow_pickle=False)``):

``header``
    a UTF-8 JSON document stored as a ``uint8`` array::

        {"format": "neubtf-weights", "version": 4,
         "config": {...ModelConfig fields...},
         "lod_range": [lo, hi],
         "sampler": {"kind": "separable", ...its config fields...} or null,
         "info": {...free-form: data it was trained on, steps, PSNR...}}

    Every key is required (``sampler`` is ``null`` for a file without a learned
    sampler; ``info`` may be ``{}``). ``info["dataset"]`` (written by
    ``neubtf train``) is the provenance: ``{"name": <dataset directory name>,
    "meta": <its meta.json content>}``, no path of the machine that trained it
    (:func:`trained_on`). ``info["recipe"]`` (written by every training run) is the
    :class:`~neubtf_mi.train.recipe.Recipe` that made the file, every field included,
    so ``neubtf train DATA --recipe FILE.npz`` trains it again.

    ``lod_range`` is the range of levels of detail the training data covered
    (``NeuralBTF.lod_range``), ``0 <= lo <= hi <= levels - 1``; the renderer
    clamps lookups to it.

``<module>.pyramid.<k>``
    level ``k`` of a module's neural texture, ``float32 [size_k, size_k, C]``
    (``module`` is ``decoder``, and ``offset`` when ``config.parallax``).
``<module>.mlp.<j>.weight`` / ``<module>.mlp.<j>.bias``
    Linear layer ``j``: ``float32 [out, in]`` and ``[out]``; ``y = W x + b``.
``sampler.mlp.<j>.weight`` / ``sampler.mlp.<j>.bias``
    only when ``header["sampler"]`` is set: the learned importance sampler's
    layers (:mod:`neubtf_mi.model.importance_sampler`, ``neubtf train-sampler``).

Version 4 (``config`` names the pyramid's mode ``pyramid_mode``; the recipe in
``info``) is the one this code reads and writes: a file of any other version
is refused with an error naming the file, its version and this one.

Loading checks the format and version, the header's keys, every array's
presence, dtype and shape against the configuration, and that all values are
finite. Saving is atomic (a temporary file renamed over the target), so an
interrupted save never leaves a half-written file where a good one was.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..atomic import atomic_savez, read_format_npz
from . import lobe, mlp
from .config import ModelConfig
from .importance_sampler import ImportanceSampler, SamplerConfig
from .neural_btf import NeuralBTF

FORMAT_NAME = "neubtf-weights"
FORMAT_VERSION = 4
#: The header's keys, all required.
HEADER_KEYS = ("format", "version", "config", "lod_range", "sampler", "info")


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
        for j, (i, o) in enumerate(ImportanceSampler(sampler, cfg.lookup_features).layer_sizes()):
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
    header, arrays = read_format_npz(path, WeightsError, FORMAT_NAME, FORMAT_VERSION,
                                     "weights file", "neubtf train")
    missing = [k for k in HEADER_KEYS if k not in header]
    if missing:
        raise WeightsError(f"{path}: header has no {', '.join(map(repr, missing))}")
    if not isinstance(header["info"], dict):
        raise WeightsError(f"{path}: header 'info' is not an object")
    try:
        cfg = ModelConfig.from_dict(header["config"])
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
            hint = ""
            if cfg.lobe and key == f"decoder.mlp.{cfg.depth}.weight":
                hint = (f": configuration 5's analytic lobe has {lobe.OUTPUTS} outputs "
                        "(model/lobe.py); a file written for another lobe must be retrained")
            raise WeightsError(f"{path}: array {key!r} has shape {a.shape}, expected {shape} "
                               f"for its configuration{hint}")
        if not np.all(np.isfinite(a)):
            raise WeightsError(f"{path}: array {key!r} contains NaN or Inf values")
    header["config"] = cfg
    header["sampler"] = sampler
    header["lod_range"] = _lod_range(path, header["lod_range"], cfg)
    return header, arrays


def _lod_range(path, value, cfg: ModelConfig) -> tuple[float, float]:
    """The header's trained lod range, checked against the pyramid's levels."""
    top = float(cfg.levels - 1)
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
        model.sampler = ImportanceSampler(header["sampler"], cfg.lookup_features)
        model.sampler.set_layers([(arrays[f"sampler.mlp.{j}.weight"],
                                   arrays[f"sampler.mlp.{j}.bias"])
                                  for j in range(header["sampler"].depth + 1)])
    model.info = header["info"]
    model.lod_range = header["lod_range"]
    return model


def dataset_record(name: str, meta: dict) -> dict:
    """The provenance record ``info["dataset"]``: a dataset's name and meta.json."""
    return {"name": str(name), "meta": meta}


def trained_on(info: dict) -> tuple[str | None, dict | None]:
    """``(dataset name, meta.json content)`` of a weights file's ``info``, or
    ``(None, None)`` when it records no dataset (:func:`dataset_record`)."""
    d = info.get("dataset")
    if isinstance(d, dict) and "name" in d and isinstance(d.get("meta"), dict):
        return str(d["name"]), d["meta"]
    return None, None


def info(path) -> dict:
    """Header (config as a dict) of a weights file plus its size in MB."""
    header, arrays = read(path)
    cfg = header["config"]
    floats = sum(a.size for a in arrays.values())
    sampler = header["sampler"]
    return {"path": str(path), "config": cfg.to_dict(), "lod_range": list(header["lod_range"]),
            "sampler": sampler.to_dict() if sampler is not None else None,
            "info": header["info"],
            "floats": int(floats), "mb": floats * 4 / 1e6}

