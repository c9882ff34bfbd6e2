"""neubtf_mi: neural BTF materials for Mitsuba 3, written in Dr.Jit.

Importing the package
  1. points Dr.Jit at a libLLVM that works with its LLVM backend (see ``_llvm``),
     unless ``DRJIT_LIBLLVM_PATH`` is already set (a machine without one can
     still run ``cuda_ad_rgb``; selecting ``llvm_ad_rgb`` there says what to install);
  2. registers the ``neubtf`` BSDF and the ``neubtf_path`` integrator with Mitsuba for the active variant, and again
     whenever the variant changes (``mi.set_variant``). The plugin needs a JIT
     RGB variant (``llvm_ad_rgb`` on the CPU, ``cuda_ad_rgb`` on a GPU).

Typical use::

    import mitsuba as mi
    mi.set_variant("llvm_ad_rgb")
    import neubtf_mi                      # registers <bsdf type="neubtf">
    scene = mi.load_file("scenes/preview.xml")

or ``neubtf_mi.set_variant()``, which takes ``$NEUBTF_VARIANT`` (``llvm_ad_rgb``
when unset; ``cuda_ad_rgb`` on a GPU), see :mod:`neubtf_mi.variant`.
"""

from __future__ import annotations

from . import _llvm

LIBLLVM_PATH = _llvm.configure()

import mitsuba as mi  # noqa: E402  (must come after _llvm.configure())

from .variant import (  # noqa: E402
    DEFAULT_VARIANT,
    VariantError,
    is_llvm,
    require_variant,
    set_variant,
)

__version__ = "0.1.0"

__all__ = [
    "DEFAULT_VARIANT",
    "LIBLLVM_PATH",
    "VariantError",
    "is_llvm",
    "register",
    "require_variant",
    "load_file",
    "load_string",
    "set_variant",
]


def load_file(path, *args, **kwargs):
    """``mi.load_file`` that also accepts ``<bsdf type="neubtf" weights="m.npz">``.

    Same arguments as Mitsuba's; see :mod:`neubtf_mi.render.xml`.
    """
    from .render.xml import load_file as _load_file
    return _load_file(path, *args, **kwargs)


def load_string(string, *args, **kwargs):
    """``mi.load_string`` that also accepts ``<bsdf type="neubtf" weights="m.npz">``."""
    from .render.xml import load_string as _load_string
    return _load_string(string, *args, **kwargs)


def register() -> None:
    """Register the ``neubtf`` and ``btftable`` BSDFs and the ``neubtf_path`` integrator for
    the active variant.

    Raises :class:`VariantError` (saying how to set one) when no JIT RGB variant
    is active.
    """
    require_variant()
    from .render import bsdf, btftable, integrator
    bsdf.register_plugin()
    btftable.register_plugin()
    integrator.register_plugin()


def _on_variant_change(old, new) -> None:
    from .variant import is_supported
    if new is not None and is_supported(new):
        register()


mi.detail.add_variant_callback(_on_variant_change)
if mi.variant() is not None:
    _on_variant_change(None, mi.variant())
