import os
import subprocess
import sys
from pathlib import Path

import mitsuba as mi
import pytest

import neubtf_mi
from neubtf_mi import variant as variant_mod

from helpers import VARIANT

ROOT = Path(__file__).resolve().parents[1]


def test_no_variant_says_how_to_set_one():
    code = ("import neubtf_mi\n"
            "try:\n    neubtf_mi.register()\n"
            "except neubtf_mi.VariantError as e:\n    print(e)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120)
    assert "mi.set_variant('llvm_ad_rgb')" in out.stdout, out.stderr


def test_unsupported_variant_is_refused():
    with pytest.raises(neubtf_mi.VariantError, match="scalar_rgb"):
        neubtf_mi.set_variant("scalar_rgb")


def test_plugin_is_registered_after_set_variant():
    code = ("import mitsuba as mi, neubtf_mi\n"
            f"mi.set_variant({VARIANT!r})\n"
            "from neubtf_mi.model import NeuralBTF, poster_config\n"
            "m = NeuralBTF.create(poster_config(3, resolution=4))\n"
            "from neubtf_mi.render.bsdf import in_memory\n"
            "b = mi.load_dict({'type': 'neubtf', 'weights': in_memory(m)})\n"
            "print(type(b).__name__)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120)
    assert out.stdout.strip() == "NeuBTF", out.stderr


def test_environment_names_the_variant(monkeypatch):
    monkeypatch.delenv("NEUBTF_VARIANT", raising=False)
    assert variant_mod.requested_variant() == "llvm_ad_rgb"
    monkeypatch.setenv("NEUBTF_VARIANT", "cuda_ad_rgb")
    assert variant_mod.requested_variant() == "cuda_ad_rgb"
    monkeypatch.setenv("NEUBTF_VARIANT", "scalar_rgb")
    with pytest.raises(neubtf_mi.VariantError, match="NEUBTF_VARIANT='scalar_rgb'"):
        neubtf_mi.set_variant()


def test_a_backend_that_cannot_start_is_refused_with_the_fix(monkeypatch):
    import drjit as dr
    from neubtf_mi import _llvm
    monkeypatch.setattr(_llvm, "_MISSING", _llvm.LLVMNotFoundError(_llvm.INSTALL_HINT))
    with pytest.raises(_llvm.LLVMNotFoundError, match="apt-get install libllvm19"):
        variant_mod._check_backend("llvm_ad_rgb")
    monkeypatch.setattr(dr, "has_backend", lambda backend: backend != dr.JitBackend.CUDA)
    with pytest.raises(neubtf_mi.VariantError, match="needs an NVIDIA GPU"):
        variant_mod._check_backend("cuda_ad_rgb")


def _cli(*args, env=None):
    return subprocess.run([sys.executable, "-m", "neubtf_mi.cli", *args], capture_output=True,
                          text=True, timeout=120, cwd=ROOT, env=env)


@pytest.mark.slow
def test_cli_variant_option():
    import drjit as dr
    from neubtf_mi.cli import build_parser
    action = next(a for a in build_parser()._actions if a.dest == "variant")
    assert tuple(action.choices) == variant_mod.SUPPORTED_VARIANTS
    material = str(ROOT / "scenes/materials/bumps.npz")
    # --variant wins over $NEUBTF_VARIANT; the subcommand runs in the variant it names.
    code = ("import sys, mitsuba as mi\n"
            "from neubtf_mi.cli import info as cli_info\n"
            "cli_info.run = lambda args: print('VARIANT', mi.variant()) or 0\n"
            "from neubtf_mi.cli import main\n"
            "sys.exit(main(sys.argv[1:]))\n")
    other = "cuda_ad_rgb" if VARIANT == "llvm_ad_rgb" else "llvm_ad_rgb"
    env = {**os.environ, "NEUBTF_VARIANT": other}
    out = subprocess.run([sys.executable, "-c", code, "--variant", VARIANT, "info", material],
                         capture_output=True, text=True, timeout=120, cwd=ROOT, env=env)
    assert out.returncode == 0 and f"VARIANT {VARIANT}" in out.stdout, out.stderr
    out = _cli("--variant", "cuda_ad_rgb", "info", material)
    if dr.has_backend(dr.JitBackend.CUDA):
        assert out.returncode == 0, out.stderr
    else:                       # this machine has no GPU: a clear error, no traceback
        assert out.returncode == 2 and "needs an NVIDIA GPU" in out.stderr, out.stderr
        assert "Traceback" not in out.stderr
    out = _cli("--variant", "scalar_rgb", "info", material)
    assert out.returncode == 2 and "invalid choice: 'scalar_rgb'" in out.stderr


@pytest.mark.slow
def test_llvm_only_tests_skip_with_their_reason_elsewhere(tmp_path):
    # Outside LLVM (here faked: is_llvm() answers False) the marked test is
    # skipped with its reason, and the others in the file still run.
    (tmp_path / "fake_cuda.py").write_text(
        "import neubtf_mi\n"
        "def pytest_configure(config):\n"
        "    neubtf_mi.is_llvm = lambda: False\n")
    path = [str(tmp_path), str(ROOT)] + os.environ.get("PYTHONPATH", "").split(os.pathsep)
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(p for p in path if p)}
    out = subprocess.run([sys.executable, "-m", "pytest", "-q", "-rs", "-p", "fake_cuda",
                          "-p", "no:cacheprovider", "tests/test_llvm.py"],
                         capture_output=True, text=True, timeout=120, cwd=ROOT, env=env)
    assert out.returncode == 0, out.stdout + out.stderr
    assert "tests the libLLVM that Dr.Jit's LLVM backend loaded" in out.stdout, out.stdout
    assert "5 passed, 1 skipped" in out.stdout, out.stdout
