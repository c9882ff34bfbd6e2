"""Which Mitsuba variants neubtf_mi runs in, and how to select one.

The networks are ``drjit.nn`` code, which needs a JIT backend (LLVM or CUDA) with
automatic differentiation, and the BSDF returns RGB: hence ``*_ad_rgb``.

The variant is a choice everywhere, in this order of precedence:

1. an explicit argument: ``set_variant("cuda_ad_rgb")``, ``neubtf --variant cuda_ad_rgb``;
2. the environment variable ``NEUBTF_VARIANT`` (read by ``set_variant()`` without
   an argument, so by the command line, the benchmarks and the test suite);
3. :data:`DEFAULT_VARIANT`, ``llvm_ad_rgb`` (the CPU).

Code that works on one backend only asks :func:`is_llvm` and says why next to
the check (e.g. ``model/gemm_backward.py``).
"""

from __future__ import annotations

import os

import mitsuba as mi

#: The variant the command line uses and the README documents (CPU).
DEFAULT_VARIANT = "llvm_ad_rgb"
SUPPORTED_VARIANTS = ("llvm_ad_rgb", "cuda_ad_rgb")
#: The environment variable that names the variant when no argument does.
ENV_VAR = "NEUBTF_VARIANT"


class VariantError(RuntimeError):
    """No (or an unsupported, or an unusable) Mitsuba variant is active."""


def is_supported(variant: str | None) -> bool:
    return variant in SUPPORTED_VARIANTS


def requested_variant() -> str:
    """``$NEUBTF_VARIANT`` when set (and supported), else :data:`DEFAULT_VARIANT`."""
    variant = os.environ.get(ENV_VAR, "").strip()
    if not variant:
        return DEFAULT_VARIANT
    if not is_supported(variant):
        raise VariantError(
            f"{ENV_VAR}={variant!r} is not a supported variant; choose one of "
            f"{SUPPORTED_VARIANTS} (or unset it for {DEFAULT_VARIANT}).")
    return variant


def _check_backend(variant: str) -> None:
    """Refuse a variant whose Dr.Jit backend cannot start, with what to do.

    Without this, ``mi.set_variant('cuda_ad_rgb')`` on a machine without a GPU
    fails with Dr.Jit's ``jit_init_thread_state(): the CUDA backend hasn't been
    initialized`` (mitsuba 3.9.1, drjit 1.5.0), which names neither the cause
    nor the fix.
    """
    import drjit as dr
    if variant.startswith("cuda_"):
        if not dr.has_backend(dr.JitBackend.CUDA):
            raise VariantError(
                f"variant {variant!r} needs an NVIDIA GPU with a working CUDA driver, and "
                "Dr.Jit's CUDA backend could not start on this machine (check nvidia-smi). "
                f"Use {DEFAULT_VARIANT!r} for the CPU.")
    else:
        from . import _llvm
        _llvm.require()


def require_variant() -> str:
    """Return the active variant, or raise an error that says how to set one."""
    variant = mi.variant()
    if variant is None:
        raise VariantError(
            "No Mitsuba variant is set. neubtf_mi needs a JIT RGB variant: call "
            "mi.set_variant('llvm_ad_rgb') (CPU) or mi.set_variant('cuda_ad_rgb') "
            f"(GPU) before using it, or neubtf_mi.set_variant() (reads ${ENV_VAR}).")
    if not is_supported(variant):
        raise VariantError(
            f"Mitsuba variant {variant!r} is active, and the neubtf plugins need a JIT RGB "
            f"variant ({' or '.join(SUPPORTED_VARIANTS)}): their networks are Dr.Jit JIT "
            "code returning RGB. Call mi.set_variant('llvm_ad_rgb') first, or "
            "neubtf_mi.set_variant().")
    return variant


def set_variant(variant: str | None = None) -> str:
    """Select a supported variant (this also registers the ``neubtf`` plugin).

    ``variant=None`` means :func:`requested_variant` (``$NEUBTF_VARIANT``, else
    ``llvm_ad_rgb``). Returns the variant now active.
    """
    variant = requested_variant() if variant is None else variant
    if not is_supported(variant):
        raise VariantError(
            f"variant {variant!r} is not supported; choose one of {SUPPORTED_VARIANTS}")
    if mi.variant() != variant:
        _check_backend(variant)
        mi.set_variant(variant)
    return variant


def ensure_variant() -> str:
    """The active variant if neubtf_mi supports it, else :func:`set_variant` (for code
    that needs *a* JIT RGB variant and should respect one the caller chose)."""
    variant = mi.variant()
    return variant if is_supported(variant) else set_variant()


def is_llvm() -> bool:
    """Whether the active variant runs on Dr.Jit's LLVM (CPU) backend."""
    return require_variant().startswith("llvm_")
