"""Scene loading that accepts ``<bsdf type="neubtf" weights="m.npz">``.

Mitsuba 3's XML parser accepts no custom attributes: plain ``mi.load_file``
refuses ``weights="..."`` with ``unexpected attribute "weights" in element
<bsdf>``. :func:`load_file` and :func:`load_string` take the same arguments as
Mitsuba's and rewrite that one attribute, on ``neubtf`` BSDFs only, to the
child element Mitsuba understands::

    <bsdf type="neubtf" weights="m.npz"/>
      ->  <bsdf type="neubtf"><string name="weights" value="m.npz"/></bsdf>

Everything else goes to Mitsuba untouched, so any other unknown attribute still
gets Mitsuba's own error. Files pulled in with ``<include>`` are parsed by
Mitsuba directly and are not rewritten.
"""

from __future__ import annotations

import contextlib
import re
from pathlib import Path

import mitsuba as mi

from ..variant import VariantError, is_supported, require_variant
from .bsdf import PLUGIN_NAME

# An opening (or self-closing) <bsdf ...> tag; attribute values cannot contain
# '>' unescaped in well-formed XML... except that they can, so match quoted
# strings as units.
_BSDF_TAG = re.compile(r"<bsdf\b((?:[^>\"']|\"[^\"]*\"|'[^']*')*?)(/?)>", re.S)
_ATTR = re.compile(r"(\s+)([\w:.-]+)(\s*=\s*)(\"[^\"]*\"|'[^']*')", re.S)


def _rewrite_tag(match: re.Match) -> str:
    attrs, self_closing = match.group(1), match.group(2)
    found = {m.group(2): m for m in _ATTR.finditer(attrs)}
    kind, weights = found.get("type"), found.get("weights")
    if kind is None or kind.group(4)[1:-1] != PLUGIN_NAME or weights is None:
        return match.group(0)
    # Keep the value's quoting as written: it is already XML-escaped.
    rest = attrs[:weights.start()] + attrs[weights.end():]
    child = f'<string name="weights" value={weights.group(4)}/>'
    return f"<bsdf{rest}>{child}" + ("</bsdf>" if self_closing else "")


# ``neubtf`` and ``neubtf_path`` (render/integrator.py, which cannot be imported
# under a scalar variant to read its name).
_USES_PLUGIN = re.compile(r"""\btype\s*=\s*["']%s(_\w+)?["']""" % PLUGIN_NAME)


def check_variant(text: str, where: str) -> None:
    """Refuse a scene that uses a ``neubtf`` plugin while no JIT RGB variant is active:
    Mitsuba would say only ``Plugin "neubtf" not found!``."""
    if not is_supported(mi.variant()) and _USES_PLUGIN.search(text):
        try:
            require_variant()
        except VariantError as exc:
            raise VariantError(f"{where}: {exc}") from None


def rewrite(text: str) -> str:
    """``text`` with every ``neubtf`` BSDF's ``weights`` attribute made a child."""
    return _BSDF_TAG.sub(_rewrite_tag, text)


def add_to_neubtf(text: str, children: str) -> str:
    """``text`` with the XML ``children`` added at the start of every ``neubtf`` BSDF.

    E.g. ``add_to_neubtf(xml, '<boolean name="parallax" value="false"/>')``: the
    benchmarks' way of switching a render-time parameter scene-wide.
    """
    return re.sub(r'(<bsdf\b[^>]*\btype="neubtf"[^>]*>)', lambda m: m.group(1) + children,
                  rewrite(text))


def _serial(args: tuple, kwargs: dict) -> dict:
    """``kwargs`` with ``parallel=False`` unless the caller chose (Mitsuba's first
    optional argument). Mitsuba's parallel loading runs plugin constructors on its own
    worker threads (seen: the ``neubtf`` constructor on a worker in 2 of 6 loads of the
    preview), and there CPython 3.11's ``ast`` (numpy's ``.npy`` header parser, reading
    the weights) can raise a spurious ``SystemError: AST constructor recursion depth
    mismatch`` (python/cpython#106905; seen once in a full test run). A Python plugin's
    constructor holds the GIL, so loading in parallel gains it nothing."""
    return kwargs if args or "parallel" in kwargs else {**kwargs, "parallel": False}


def load_string(string: str, *args, **kwargs):
    """``mi.load_string`` that also accepts ``<bsdf type="neubtf" weights=...>``
    (loaded on this thread unless ``parallel`` is given: :func:`_serial`)."""
    check_variant(string, "scene string")
    return mi.load_string(rewrite(string), *args, **_serial(args, kwargs))


@contextlib.contextmanager
def resolving_from(folder):
    """Put ``folder`` first on Mitsuba's file resolver for the duration."""
    resolver = mi.file_resolver()
    saved = [resolver[i] for i in range(len(resolver))]
    resolver.prepend(str(Path(folder).resolve()))
    try:
        yield
    finally:
        resolver.clear()
        for p in saved:
            resolver.append(p)


def load_file(path, *args, **kwargs):
    """``mi.load_file`` that also accepts ``<bsdf type="neubtf" weights=...>``.

    A file that needs no rewriting goes to ``mi.load_file`` itself. Otherwise
    the rewritten text is parsed with the file's folder first on Mitsuba's file
    resolver, so relative paths resolve as they would for the file. Loaded on this
    thread unless ``parallel`` is given (:func:`_serial`).
    """
    path = Path(path)
    text = path.read_text()
    check_variant(text, str(path))
    new = rewrite(text)
    kwargs = _serial(args, kwargs)
    if new == text:
        return mi.load_file(str(path), *args, **kwargs)
    with resolving_from(path.parent):
        return mi.load_string(new, *args, **kwargs)
