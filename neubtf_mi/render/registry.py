"""Plugin registration, once per Mitsuba variant.

``mi.register_bsdf`` / ``mi.register_integrator`` register a plugin for the
*active* variant only, so ``import neubtf_mi`` registers again whenever the
variant changes (see ``neubtf_mi.__init__``); this keeps it idempotent.
"""

from __future__ import annotations

import mitsuba as mi

_registered: set = set()


def register_once(register, name: str, factory) -> None:
    """``register(name, factory)`` unless already done for the active variant."""
    key = (mi.variant(), name)
    if key in _registered:
        return
    register(name, factory)
    _registered.add(key)
