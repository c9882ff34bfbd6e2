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
``(si, active)``, of the material's weights (``state``: an update between the two
calls gives them new variables) and the context to be the ones ``eval_pdf`` saw.
The entry holds references of its own to those variables (:func:`_hold`): so no
index can be freed and handed to another array meanwhile, and an in-place update
(``x[i] = v``, which Dr.Jit writes into the same variable when nothing else
refers to it -- seen in the test) must copy, which gives the updated array a new
index.

In a symbolic recording (Dr.Jit's default mode) the value is a set of symbolic
variables, which must not be used outside the scope they belong to. So there the key
also holds Dr.Jit's scope identifier (``dr.detail.scope``), read where ``eval_pdf``
stores, after its work, and where ``sample`` takes, before its work: a hit means no
symbolic construct began or ended in between (Mitsuba's default ``eval_pdf_sample``
calls the two back to back inside one callable, seen to hit under ``path``), while an
``eval_pdf`` inside a symbolic branch or loop and a ``sample`` outside it miss. The
``neubtf`` BSDF stores the loop outputs of its active-packets loop
(:mod:`neubtf_mi.render.active_packets`), which belong to the callable's scope. One
entry per BSDF instance, dropped by the ``sample`` that reads it.
"""

from __future__ import annotations

import drjit as dr

from .passes import evaluated


def _hold(x):
    """A reference of its own to every Dr.Jit variable of ``x`` (a copy of the
    handles, not of the data: ``type(x)(x)`` shares the variables)."""
    if isinstance(x, (bool, int, float)) or x is None:
        return x
    if isinstance(x, (list, tuple)):
        return [_hold(v) for v in x]
    return type(x)(x)


def _key(ctx, si, active, state) -> tuple:
    symbolic = not evaluated()
    scope = dr.detail.scope(dr.backend_v(si.wi)) if symbolic else None
    return (symbolic, scope, ctx.mode, int(ctx.type_mask), int(ctx.component),
            tuple(dr.detail.collect_indices((si, active, state))))


class LastQuery:
    """The value ``eval_pdf`` computed for its ``(ctx, si, active)``, for one ``sample``."""

    def __init__(self):
        self.clear()

    def clear(self) -> None:
        self._key, self._held, self._value = None, None, None

    def store(self, ctx, si, active, state, value) -> None:
        """Remember ``value`` for these inputs and weights ``state``."""
        self._key = _key(ctx, si, active, state)
        self._held, self._value = _hold((si, active, state)), value

    def take(self, ctx, si, active, state):
        """The stored value if these are the very inputs and weights it was stored for,
        else None; the entry is dropped either way."""
        key, value = self._key, self._value
        self.clear()
        if key is None or _key(ctx, si, active, state) != key:
            return None
        return value
