"""Which Mitsuba variants neubtf_mi runs in, and how to select one.

The networks are ``drjit.nn`` code, which needs a JIT backend (LLVM or CUDA) with
automatic differentiation, and the BSDF returns RGB: hence ``*_ad_rgb``.
"""

from __future__ import annotations

import mitsuba as mi

#: The variant the command line uses and the README documents (CPU).
DEFAULT_VARIANT = "llvm_ad_rgb"
SUPPORTED_VARIANTS = ("llvm_ad_rgb", "cuda_ad_rgb")


class VariantError(RuntimeError):
    """No (or an unsupported) Mitsuba variant is active."""


def is_supported(variant: str | None) -> bool:
    return variant in SUPPORTED_VARIANTS


def require_variant() -> str:
    """Return the active variant, or raise an error that says how to set one."""
    variant = mi.variant()
    if variant is None:
        raise VariantError(
            "No Mitsuba variant is set. neubtf_mi needs a JIT RGB variant: call "
            "mi.set_variant('llvm_ad_rgb') (CPU) or mi.set_variant('cuda_ad_rgb') "
            "(GPU) before using it, or neubtf_mi.set_variant().")
    if not is_supported(variant):
        raise VariantError(
            f"Mitsuba variant {variant!r} is not supported by neubtf_mi: its networks "
            f"are Dr.Jit JIT code returning RGB. Use one of {SUPPORTED_VARIANTS}, e.g. "
            "mi.set_variant('llvm_ad_rgb').")
    return variant


def set_variant(variant: str = DEFAULT_VARIANT) -> str:
    """Select a supported variant (this also registers the ``neubtf`` plugin)."""
    if not is_supported(variant):
        raise VariantError(
            f"variant {variant!r} is not supported; choose one of {SUPPORTED_VARIANTS}")
    if mi.variant() != variant:
        mi.set_variant(variant)
    return variant
