"""What the test modules share: plain functions, constants and marks (fixtures are in
conftest.py). A test module imports from here, never from another test module.

Importing this module selects the variant of the run (``$NEUBTF_VARIANT``,
``llvm_ad_rgb`` when unset) and exports it, so that CLI processes the tests start
agree.
"""

from __future__ import annotations

import importlib.util
import json
import os
from pathlib import Path

import numpy as np
import pytest

import neubtf_mi

#: The variant of this run; exported so that the CLI processes tests start agree.
VARIANT = neubtf_mi.set_variant()
os.environ["NEUBTF_VARIANT"] = VARIANT

import drjit as dr  # noqa: E402
import mitsuba as mi  # noqa: E402

from neubtf_mi.data import write_dataset  # noqa: E402
from neubtf_mi.model import mlp, weights  # noqa: E402
from neubtf_mi.render.bsdf import in_memory  # noqa: E402
from neubtf_mi.timing import random_queries  # noqa: E402
from neubtf_mi.train import fit  # noqa: E402
from neubtf_mi.train.batches import Batch  # noqa: E402
from neubtf_mi.train.loss import poster_loss  # noqa: E402

#: The repository's root.
ROOT = Path(__file__).resolve().parents[1]


# -- the LLVM-only marks, one per reason (``@BIT_EXACT def test_...``) ----------
#: Bit-identical reruns (resume, determinism) need one LLVM thread: the backward's
#: scatter-adds into the pyramids are atomic, and CUDA's land in any order.
BIT_EXACT = pytest.mark.llvm_only(
    "bit-identical reruns need one LLVM thread; CUDA's atomic scatter-adds sum in any order")
#: model/gemm_backward.py replaces the MLP backward on LLVM only (numpy reads host memory).
GEMM_BACKWARD = pytest.mark.llvm_only(
    "the GEMM weight-gradient backward (model/gemm_backward.py) is used on LLVM only")
#: Dr.Jit's LLVM backend and the libLLVM it loads.
LIBLLVM = pytest.mark.llvm_only("tests the libLLVM that Dr.Jit's LLVM backend loaded")


# -- arrays and Dr.Jit types ----------------------------------------------------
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


# -- calling a BSDF directly on arrays of directions -----------------------------
def make_bsdf(model, **params):
    return mi.load_dict({"type": "neubtf", "weights": in_memory(model), **params})


def interaction(uv, view):
    """A SurfaceInteraction with ``si.wi = view`` (the camera side), local frame = world."""
    uv = np.asarray(uv, np.float32)
    si = dr.zeros(mi.SurfaceInteraction3f, len(uv))
    si.uv = pt2(uv)
    si.wi = vec3(view)
    si.sh_frame = mi.Frame3f(mi.Normal3f(0, 0, 1))
    si.n = mi.Normal3f(0, 0, 1)
    return si


# -- small synthetic datasets and suites ------------------------------------------
#: Texels per side of :func:`make_dataset`'s datasets.
RES = 16


def make_dataset(path, n_pairs=12, lods=(0.0, 1.0), seed=0):
    """A smooth, direction-dependent synthetic BTF (albedo x cos_i x a view lobe)."""
    rng = np.random.default_rng(seed)
    t = (np.arange(RES) + 0.5) / RES
    u, v = np.meshgrid(t, t)
    albedo = np.stack([0.5 + 0.3 * np.sin(2 * np.pi * u), 0.4 + 0.3 * np.cos(2 * np.pi * v),
                       0.3 + 0.2 * np.sin(2 * np.pi * (u + v))], -1)

    def hemi(n):
        z = rng.uniform(0.3, 1.0, n)
        phi = rng.uniform(0, 2 * np.pi, n)
        r = np.sqrt(1 - z * z)
        return np.stack([r * np.cos(phi), r * np.sin(phi), z], 1).astype(np.float32)

    wi_p, wo_p = hemi(n_pairs), hemi(n_pairs)
    rgb, wi, wo, lod = [], [], [], []
    for p in range(n_pairs):
        lobe = 1 + 0.5 * (wi_p[p] @ wo_p[p])
        for k in lods:
            rgb.append(albedo * wi_p[p, 2] * lobe / np.pi * (1 - 0.1 * k))
            wi.append(wi_p[p]), wo.append(wo_p[p]), lod.append(k)
    meta = {"material": "synthetic", "effects": {"parallax": False, "prefilter": len(lods) > 1}}
    return write_dataset(path, np.array(rgb, np.float32), np.array(wi), np.array(wo),
                         np.array(lod, np.float32), meta=meta, test_fraction=0.25)


def make_suite(root: Path, beta: bool = True) -> Path:
    """Two small datasets (``beta``: the second) and a broken one (meta.json that
    is not JSON)."""
    make_dataset(root / "alpha", seed=1)
    if beta:
        make_dataset(root / "beta", n_pairs=8, seed=2)
    (root / "broken").mkdir()
    (root / "broken" / "meta.json").write_text('{"format": "neubtf-btf"')
    return root


def edit_meta(path, change):
    """Apply ``change(meta)`` to a dataset's meta.json in place."""
    meta = json.loads((path / "meta.json").read_text())
    change(meta)
    (path / "meta.json").write_text(json.dumps(meta))


# -- training runs and their weights files ------------------------------------------
#: The trainer's options of the small training tests.
OPTS = dict(batch_size=2048, lr=3e-3, seed=3)


def arrays(path):
    """A weights file's arrays."""
    return weights.read(path)[1]


def same_weights(a, b) -> bool:
    """Whether two weights files hold the same arrays, bit for bit."""
    wa, wb = arrays(a), arrays(b)
    return wa.keys() == wb.keys() and all(np.array_equal(wa[k], wb[k]) for k in wa)


def assert_same(a, b, tol):
    """Two weights files' arrays are equal (``tol=0``) or within ``tol``."""
    wa, wb = arrays(a), arrays(b)
    for k in wa:
        if tol == 0:
            np.testing.assert_array_equal(wa[k], wb[k], err_msg=k)
        else:
            np.testing.assert_allclose(wa[k], wb[k], rtol=0, atol=tol, err_msg=k)


class Killed(Exception):
    """Stands for SIGKILL: nothing after the last periodic checkpoint survives."""


def stop_at(step: int, exc=Killed):
    """A training loop's ``callback`` that raises ``exc`` at ``step``."""
    def stop(s, record):
        if s == step:
            raise exc
    return stop


def interrupt_at(monkeypatch, owner, name: str, step: int):
    """Replace ``owner.name`` (a training loop taking ``callback=``) for this test by
    the same loop interrupted by Ctrl-C (KeyboardInterrupt) at ``step``."""
    real = getattr(owner, name)

    def interrupted(*args, **kwargs):
        return real(*args, callback=stop_at(step, KeyboardInterrupt), **kwargs)
    monkeypatch.setattr(owner, name, interrupted)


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


# -- the training step's fast backward against Dr.Jit's autodiff --------------------
TOLERANCE = 1e-4     # of the gradient's norm, per buffer (the bound)
#: float16 MLP weights (model/mlp.py, on CUDA) get float16 gradients: the same
#: sums in another order differ in float16's last bits, so they get a looser bound.
HALF_MLP_TOLERANCE = 1e-2


def half_mlp(key: str) -> bool:
    """Whether the parameter buffer ``key`` is an MLP's float16 weights."""
    return key.endswith(".mlp") and mlp.half_precision()


def above_tolerance(errs: dict) -> dict:
    """The buffers whose relative gradient error exceeds their bound."""
    return {k: e for k, e in errs.items()
            if not e <= (HALF_MLP_TOLERANCE if half_mlp(k) else TOLERANCE)}


def make_batch(n=4096, seed=2, lod_max=4.0, lod="per-query"):
    uv, wi, wo, rng = random_queries(n, seed)
    lod = rng.next_float32() * lod_max if lod == "per-query" else lod
    rgb = mi.Color3f(rng.next_float32(), rng.next_float32(), rng.next_float32())
    dr.eval(lod, rgb)
    return Batch(uv, wi, wo, lod, rgb)


def gradients(model, batch, fast: bool) -> dict[str, np.ndarray]:
    """Every parameter buffer's gradient of the training loss on ``batch``, and the loss."""
    params = model.params()
    for value in params.values():
        dr.enable_grad(value)
    loss = fit.backpropagate(model, batch, poster_loss, fast=fast)
    out = {k: np.array(dr.grad(v).numpy(), dtype=np.float64) for k, v in params.items()}
    out["loss"] = np.array([float(loss[0])])
    for value in params.values():
        dr.clear_grad(value)
        dr.disable_grad(value)
    return out


def relative_errors(model, batch) -> dict[str, float]:
    """Per buffer, |fast - autodiff| / |autodiff| of the gradients."""
    ref = gradients(model, batch, fast=False)
    new = gradients(model, batch, fast=True)
    assert ref.keys() == new.keys()
    errs = {}
    for key in ref:
        norm = np.linalg.norm(ref[key])
        assert norm > 0, f"{key}: zero reference gradient (the test would prove nothing)"
        errs[key] = float(np.linalg.norm(new[key] - ref[key]) / norm)
    return errs


# -- the repository's scripts ---------------------------------------------------------
def load_script(name: str):
    """``scripts/<name>.py`` imported as a module (the scripts are not a package)."""
    spec = importlib.util.spec_from_file_location(name, ROOT / "scripts" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module
