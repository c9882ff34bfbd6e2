"""Rendering: the ``neubtf`` BSDF and helpers to render scenes that use it."""
