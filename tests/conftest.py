"""Shared fixtures: the variant, the ``llvm_only`` marker and small neural BTFs.

The suite runs in ``$NEUBTF_VARIANT`` (``llvm_ad_rgb`` when unset):
``NEUBTF_VARIANT=cuda_ad_rgb python3 -m pytest -q`` on a GPU. A test that holds
on the LLVM backend only is marked ``@pytest.mark.llvm_only("why")`` and is
skipped in CUDA with that reason (list them: ``pytest --co -q -m llvm_only``).
"""

from __future__ import annotations

import os

import numpy as np
import pytest

import neubtf_mi

#: The variant of this run; exported so that the CLI processes tests start agree.
VARIANT = neubtf_mi.set_variant()
os.environ["NEUBTF_VARIANT"] = VARIANT

import drjit as dr  # noqa: E402
import mitsuba as mi  # noqa: E402

from neubtf_mi.model import NeuralBTF, poster_config  # noqa: E402


# The LLVM-only tests, one mark per reason (``@BIT_EXACT def test_...``).
#: Bit-identical reruns (resume, determinism) need one LLVM thread: the backward's
#: scatter-adds into the pyramids are atomic, and CUDA's land in any order.
BIT_EXACT = pytest.mark.llvm_only(
    "bit-identical reruns need one LLVM thread; CUDA's atomic scatter-adds sum in any order")
#: model/gemm_backward.py replaces the MLP backward on LLVM only (numpy reads host memory).
GEMM_BACKWARD = pytest.mark.llvm_only(
    "the GEMM weight-gradient backward (model/gemm_backward.py) is used on LLVM only")
#: Dr.Jit's LLVM backend and the libLLVM it loads.
LIBLLVM = pytest.mark.llvm_only("tests the libLLVM that Dr.Jit's LLVM backend loaded")


def pytest_configure(config):
    config.addinivalue_line(
        "markers", "llvm_only(reason): holds on Dr.Jit's LLVM backend only; "
                   "skipped with the reason in other variants (cuda_ad_rgb)")


def pytest_report_header(config):
    return f"neubtf_mi variant: {VARIANT} (NEUBTF_VARIANT)"


def pytest_collection_modifyitems(config, items):
    llvm = neubtf_mi.is_llvm()
    for item in items:
        marker = item.get_closest_marker("llvm_only")
        if marker is None:
            continue
        reason = marker.kwargs.get("reason") or (marker.args[0] if marker.args else "")
        if not reason:
            raise pytest.UsageError(f"{item.nodeid}: @pytest.mark.llvm_only needs a reason")
        if not llvm:
            item.add_marker(pytest.mark.skip(reason=f"LLVM only ({VARIANT}): {reason}"))


@pytest.fixture(params=[1, 2, 3, 4, 5, (4, True)],
                ids=["neumip", "sin", "cat", "sincat", "lobe", "sincat-shadow"])
def any_model(request):
    """A small, randomly initialised model of each configuration 1-5, and of the
    poster's model with the visibility module (ModelConfig.visibility)."""
    which, visibility = request.param if isinstance(request.param, tuple) else (request.param, False)
    return NeuralBTF.create(poster_config(which, resolution=16, hidden=16, seed=3,
                                          visibility=visibility))


@pytest.fixture
def tiny_gate(monkeypatch):
    """``neubtf train-sampler``'s gain measurement in image space at a tiny size
    (under a second, not tens of seconds)."""
    from neubtf_mi.evaluate import sampler_gain
    monkeypatch.setattr(sampler_gain, "DEFAULT_SETTINGS",
                        sampler_gain.GainSettings(resolution=8, spp=2, reference_spp=16,
                                                  seeds=1))


@pytest.fixture
def one_thread():
    """One Dr.Jit thread for the test. Bit-exact comparisons, and results a test
    holds to a threshold, need it: with several threads, floating-point atomics
    (the backward pass's scatter-adds into the pyramids, the film's accumulation
    of samples) sum in varying order, so two identical runs differ in the last
    bits, and a fit can end elsewhere."""
    n = dr.thread_count()
    dr.set_thread_count(1)
    yield
    dr.set_thread_count(n)


@pytest.fixture
def small_model(request):
    """A small random model of configuration 4 (``indirect`` parametrisation: another)."""
    which = getattr(request, "param", 4)
    return NeuralBTF.create(poster_config(which, resolution=16, hidden=16, seed=5))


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


def count_calls(monkeypatch, owner, name: str) -> list:
    """Replace ``owner.name`` (a module's function or a class's method) for this test by
    the same function that also appends 1 to the list returned, once per call."""
    calls = []
    real = getattr(owner, name)

    def counted(*args, **kwargs):
        calls.append(1)
        return real(*args, **kwargs)
    monkeypatch.setattr(owner, name, counted)
    return calls
