"""Shared fixtures: the llvm_ad_rgb variant and small neural BTFs."""

from __future__ import annotations

import numpy as np
import pytest

import neubtf_mi

neubtf_mi.set_variant("llvm_ad_rgb")

import drjit as dr  # noqa: E402
import mitsuba as mi  # noqa: E402

from neubtf_mi.model import NeuralBTF, poster_config  # noqa: E402


@pytest.fixture(params=[1, 2, 3, 4], ids=["neumip", "sin", "cat", "sincat"])
def any_model(request):
    """A small, randomly initialised model of each poster configuration."""
    return NeuralBTF.create(poster_config(request.param, resolution=16, hidden=16, seed=3))


@pytest.fixture
def small_model():
    return NeuralBTF.create(poster_config(4, resolution=16, hidden=16, seed=5))


def random_dirs(n, seed=0, hemisphere=True):
    """Cosine-distributed unit directions (numpy, [n, 3])."""
    rng = np.random.default_rng(seed)
    a = rng.random((n, 2))
    r = np.sqrt(a[:, 0])
    phi = 2 * np.pi * a[:, 1]
    z = np.sqrt(np.maximum(0, 1 - a[:, 0]))
    d = np.stack([r * np.cos(phi), r * np.sin(phi), z if hemisphere else -z], 1)
    return d.astype(np.float32)


def to_np(x) -> np.ndarray:
    """Dr.Jit Color3f/Vector3f -> numpy [n, 3]; Float -> [n]."""
    a = np.asarray(x.numpy() if hasattr(x, "numpy") else x)
    return a.T if a.ndim == 2 else a


def vec3(a):
    a = np.asarray(a, np.float32)
    return mi.Vector3f(*a.T)


def pt2(a):
    a = np.asarray(a, np.float32)
    return mi.Point2f(*a.T)


def edit_meta(path, change):
    """Apply ``change(meta)`` to a dataset's meta.json in place."""
    import json
    meta = json.loads((path / "meta.json").read_text())
    change(meta)
    (path / "meta.json").write_text(json.dumps(meta))
