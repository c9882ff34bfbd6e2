"""Shared fixtures: the variant, the ``llvm_only`` marker, small neural BTFs and a
small dataset (the plain helpers are in helpers.py).

The suite runs in ``$NEUBTF_VARIANT`` (``llvm_ad_rgb`` when unset):
``NEUBTF_VARIANT=cuda_ad_rgb python3 -m pytest -q`` on a GPU. A test that holds
on the LLVM backend only is marked ``@pytest.mark.llvm_only("why")`` and is
skipped in CUDA with that reason (list them: ``pytest --co -q -m llvm_only``);
the marks are helpers.BIT_EXACT, GEMM_BACKWARD and LIBLLVM.

Tests marked ``slow`` (``@pytest.mark.slow``) are left out of the fast subset,
``python3 -m pytest -m "not slow" -q``; the full suite, ``python3 -m pytest -q``,
runs them all.
"""

from __future__ import annotations

import pytest

import neubtf_mi       # before Dr.Jit: it points Dr.Jit at a usable libLLVM (neubtf_mi._llvm)

from helpers import VARIANT, make_dataset, make_suite  # noqa: E402

import drjit as dr  # noqa: E402

from neubtf_mi.model import NeuralBTF, poster_config  # noqa: E402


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


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    """A small synthetic dataset (helpers.make_dataset), one per test module."""
    return make_dataset(tmp_path_factory.mktemp("data") / "ds")


@pytest.fixture(scope="module")
def suite(tmp_path_factory):
    """A small suite of datasets (helpers.make_suite: two and a broken one), one per
    test module."""
    return make_suite(tmp_path_factory.mktemp("suite"))
