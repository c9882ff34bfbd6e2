"""``eval_pdf``'s decoder lookup and sampler parameters, reused by the ``sample`` after it.

Mitsuba's integrators evaluate the emitter direction and sample the next one
with ``bsdf.eval_pdf_sample``, whose vectorised call runs the C++ default for a
Python BSDF: ``eval_pdf(ctx, si, wo, active)``, then ``sample(ctx, si, s1, s2,
active)`` on the same instance, with the very same ``si`` and ``active``
variables (checked: identical Dr.Jit variable indices in both calls, under
``path`` in evaluated and in symbolic mode). ``neubtf``'s features depend on
the view only, and its sampler's parameters on the features and the view, so
what ``eval_pdf`` computed is what ``sample`` would compute again: one decoder
lookup and one sampler MLP per bounce instead of two (``neubtf_path`` gets the
same through ``dr.dispatch``, :func:`neubtf_mi.render.integrator.eval_pdf_sample`).

The reuse is exact, not approximate: a hit needs every Dr.Jit variable of
``(si, active)`` and the context to be the ones ``eval_pdf`` saw, and the entry
holds references to them, so no index can be freed and handed to another
array meanwhile (a Dr.Jit variable's value never changes; an in-place update
makes a new index). Evaluated mode only: a symbolic call records each method
in a scope of its own, and a variable must not leave its scope. One entry per
BSDF instance, dropped by the ``sample`` that reads it.
"""

from __future__ import annotations

import drjit as dr


def evaluated() -> bool:
    """Whether Dr.Jit runs calls and loops evaluated (``neubtf render``'s wavefront mode)."""
    return not (dr.flag(dr.JitFlag.SymbolicCalls) or dr.flag(dr.JitFlag.SymbolicLoops))


def _key(ctx, si, active) -> tuple:
    return (ctx.mode, int(ctx.type_mask), int(ctx.component),
            tuple(dr.detail.collect_indices((si, active))))


class LastQuery:
    """The value ``eval_pdf`` computed for its ``(ctx, si, active)``, for one ``sample``."""

    def __init__(self):
        self.clear()

    def clear(self) -> None:
        self._key, self._held, self._value = None, None, None

    def store(self, ctx, si, active, value) -> None:
        """Remember ``value`` for these inputs (evaluated mode; else forget)."""
        if not evaluated():
            self.clear()
            return
        self._key, self._held, self._value = _key(ctx, si, active), (si, active), value

    def take(self, ctx, si, active):
        """The stored value if these are the very inputs it was stored for, else None;
        the entry is dropped either way."""
        key, value = self._key, self._value
        self.clear()
        if key is None or not evaluated() or _key(ctx, si, active) != key:
            return None
        return value
