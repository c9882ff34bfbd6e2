"""libLLVM discovery: Dr.Jit 1.5 needs libLLVM >= 17 (15 and 16 abort)."""

import os

import pytest

from neubtf_mi import _llvm
from helpers import LIBLLVM


def test_major_version_from_file_names():
    assert _llvm._major("/usr/lib/x86_64-linux-gnu/libLLVM-19.so") == 19
    assert _llvm._major("/usr/lib/x86_64-linux-gnu/libLLVM.so.19.1") == 19
    assert _llvm._major("/usr/lib/llvm-17/lib/libLLVM.so") == 17
    assert _llvm._major("/usr/lib/x86_64-linux-gnu/libLLVM-15.so.1") == 15


def test_old_versions_are_refused(monkeypatch):
    monkeypatch.setattr(_llvm, "candidates", lambda: [(16, "/x/libLLVM-16.so"),
                                                      (15, "/x/libLLVM-15.so")])
    with pytest.raises(_llvm.LLVMNotFoundError, match="apt-get install libllvm19"):
        _llvm.find_libllvm()


def test_newest_usable_version_wins(monkeypatch):
    monkeypatch.setattr(_llvm, "candidates", lambda: [(19, "/x/libLLVM-19.so"),
                                                      (17, "/x/libLLVM-17.so")])
    assert _llvm.find_libllvm() == "/x/libLLVM-19.so"


def test_user_setting_is_respected_and_checked(monkeypatch, tmp_path):
    lib = tmp_path / "libLLVM-42.so"
    lib.write_bytes(b"")
    monkeypatch.setenv("DRJIT_LIBLLVM_PATH", str(lib))
    assert _llvm.configure() == str(lib)
    monkeypatch.setenv("DRJIT_LIBLLVM_PATH", str(tmp_path / "missing.so"))
    with pytest.raises(_llvm.LLVMNotFoundError, match="missing.so"):
        _llvm.configure()


def test_no_libllvm_is_an_error_only_for_llvm_variants(monkeypatch):
    # A GPU machine may have no libLLVM: importing neubtf_mi must still work
    # (cuda_ad_rgb needs none); selecting an LLVM variant then says what to do.
    import sys
    monkeypatch.setattr(_llvm, "_MISSING", None)
    monkeypatch.setattr(_llvm, "candidates", lambda: [(15, "/x/libLLVM-15.so")])
    monkeypatch.delenv("DRJIT_LIBLLVM_PATH", raising=False)
    monkeypatch.delitem(sys.modules, "drjit")        # as before the first import
    _llvm.require()                                  # not configured yet: nothing to say
    assert _llvm.configure() is None
    assert "DRJIT_LIBLLVM_PATH" not in os.environ
    with pytest.raises(_llvm.LLVMNotFoundError, match="apt-get install libllvm19"):
        _llvm.require()


@LIBLLVM
def test_the_backend_in_use_survives_maximum():
    """The call that aborts the process with libLLVM 15 (dr.maximum) works."""
    import drjit as dr
    import mitsuba as mi
    assert os.environ.get("DRJIT_LIBLLVM_PATH")
    x = dr.maximum(mi.Float([-1.0, 2.0]), 0.0)
    assert x.numpy().tolist() == [0.0, 2.0]
