"""Optional dependencies of the tests: a test module that needs one is skipped,
with the reason, on a machine without it.

At the top of such a module, before it imports the package::

    from optional import require
    require("ray", extra="cluster")

The extras are those of ``pyproject.toml`` (``cluster``: Ray, ``bench``: PyTorch,
``validate``: flip-evaluator). Only a package that is not there skips:
:func:`require` looks for the package's top-level module
(:func:`importlib.util.find_spec`) without importing it, so an installed package
that then fails to import (a broken install, a dependency of it missing) fails
the module's collection and the suite, as it should. Not importing also leaves
the module free to import the package its own way (the Ray tests set an
environment variable first: ``neubtf_mi.jobs.ray_backend.import_ray``).
``sys.modules[name] = None`` counts as absent, which is how
``tests/test_optional.py`` hides Ray.
"""

from __future__ import annotations

import importlib.util

import pytest


def missing_reason(module: str, extra: str) -> str:
    """The skip reason of a module that needs ``module`` (``pip install -e '.[extra]'``)."""
    return f"needs {module}, which is not installed (pip install -e '.[{extra}]')"


def require(module: str, extra: str) -> None:
    """Skip the calling test module when ``module`` (a top-level name) is not installed."""
    __tracebackhide__ = True        # pytest reports the skip at the caller's line
    if "." in module:
        raise ValueError(f"require({module!r}): give the top-level package name")
    if importlib.util.find_spec(module) is None:
        pytest.skip(missing_reason(module, extra), allow_module_level=True)
