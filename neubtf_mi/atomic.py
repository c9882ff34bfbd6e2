"""Atomic outputs: write to a temporary sibling, then ``os.replace`` it over the target.

A finished result is never clobbered by a half-written one: if writing fails or
is interrupted, the temporary file is removed and the target is untouched. The
``.npz`` files written here are read back by :func:`read_npz`, never unpickled.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
import zipfile
from pathlib import Path

import numpy as np


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


@contextlib.contextmanager
def atomic_target(path):
    """Yields a temporary path next to ``path``; on success it replaces ``path``.

    The temporary name keeps ``path``'s suffix, so writers that pick the file
    format from the name (``mi.Bitmap.write``) work unchanged.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=path.stem + ".", suffix=".tmp" + path.suffix,
                               dir=path.parent)
    os.close(fd)
    try:
        yield Path(tmp)
        with open(tmp, "rb+") as f:
            os.fsync(f.fileno())
        os.chmod(tmp, 0o666 & ~_umask())    # mkstemp creates 0600 files
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def temp_dir(path) -> Path:
    """A new empty directory ``<path>.tmp-XXXX`` beside ``path``, to fill and then
    move into place with :func:`replace_dir`. Its mode is what ``mkdir`` gives
    (0777 less the umask), so the finished directory is like any other the user
    makes (``tempfile.mkdtemp`` alone makes it 0700)."""
    path = Path(path)
    tmp = Path(tempfile.mkdtemp(prefix=path.name + ".tmp-", dir=path.parent))
    os.chmod(tmp, 0o777 & ~_umask())
    return tmp


def replace_dir(tmp, path) -> Path:
    """Move the finished directory ``tmp`` to ``path``, replacing what is there.

    POSIX cannot swap a directory over a non-empty one in one step, so an old
    ``path`` is first renamed aside (``path.old-XXXX``), the new one renamed in,
    and only then is the old one deleted: at every moment ``path`` is either the
    old result or the new one, never half of either (an interruption in between
    leaves the old result in ``path.old-XXXX``, not lost).
    """
    tmp, path = Path(tmp), Path(path)
    aside = None
    if path.exists():
        aside = Path(tempfile.mkdtemp(prefix=path.name + ".old-", dir=path.parent))
        os.replace(path, aside / path.name)
    try:
        os.replace(tmp, path)
    except BaseException:
        if aside is not None:                        # put the old result back
            os.replace(aside / path.name, path)
            aside.rmdir()
        raise
    if aside is not None:
        import shutil
        shutil.rmtree(aside, ignore_errors=True)
    return path


def atomic_savez(path, arrays: dict) -> Path:
    """``np.savez`` (no pickle) to ``path`` atomically."""
    with atomic_target(path) as tmp:
        with open(tmp, "wb") as f:
            np.savez(f, **arrays)
    return Path(path)


def atomic_write_text(path, text: str) -> Path:
    with atomic_target(path) as tmp:
        Path(tmp).write_text(text)
    return Path(path)


def atomic_write_report(out_dir, stem: str, markdown: str, results) -> tuple[Path, Path]:
    """A results table as ``<out_dir>/<stem>.md`` and its data as ``<stem>.json``."""
    import json
    out_dir = Path(out_dir)
    return (atomic_write_text(out_dir / f"{stem}.md", markdown),
            atomic_write_text(out_dir / f"{stem}.json", json.dumps(results, indent=1)))


def atomic_savefig(fig, path, dpi: int = 110, rect=None) -> Path:
    """Lay out a matplotlib figure (``rect``: the area for the axes, e.g. to leave
    room for a suptitle) and save it as PNG through :func:`atomic_target`."""
    fig.tight_layout(**({} if rect is None else {"rect": rect}))
    with atomic_target(path) as tmp:
        fig.savefig(tmp, dpi=dpi, format="png")
    return Path(path)


class NotAnArchive(ValueError):
    """The file is not an ``.npz`` (zip) archive at all."""


def read_npz(path) -> dict:
    """The arrays of the ``.npz`` archive ``path``, never unpickled.

    Raises :class:`NotAnArchive` for a file that is no archive (``np.load`` would
    take it for a pickle and advise loading it "unsafely"), and ``ValueError``
    saying why for an archive it cannot read. The caller names the file's kind.
    """
    if not zipfile.is_zipfile(path):
        raise NotAnArchive(f"{path}: not an .npz archive")
    try:
        with np.load(path, allow_pickle=False) as npz:
            return {k: npz[k] for k in npz.files}
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
        raise ValueError("it holds Python objects" if "pickle" in str(exc) else str(exc)) \
            from None


def read_format_npz(path, error, name: str, version: int, what: str, writer: str):
    """``(header, arrays)`` of one of the project's ``.npz`` formats: an uncompressed
    archive with a JSON ``header`` (a ``uint8`` array) whose ``format`` is ``name`` and
    ``version`` is ``version``. Anything else raises ``error`` with one line naming the
    file: what it is not (``what``, written by ``writer``) and what was found."""
    import json
    path = Path(path)
    if not path.is_file():
        raise error(f"{path}: no such {what}")
    try:
        arrays = read_npz(path)
    except NotAnArchive:
        raise error(f"{path}: not a {what} (a {what} is an .npz archive written by "
                    f"{writer})") from None
    except (ValueError, OSError) as exc:
        raise error(f"{path}: not a readable {what} ({exc})") from None
    if "header" not in arrays:
        raise error(f"{path}: no 'header' entry; not a {name} file")
    try:
        header = json.loads(arrays.pop("header").tobytes().decode())
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise error(f"{path}: header is not valid JSON ({exc})") from None
    if not isinstance(header, dict):
        raise error(f"{path}: header is not an object")
    if header.get("format") != name:
        raise error(f"{path}: format is {header.get('format')!r}, expected {name!r} (a "
                    f"file written by {writer})")
    if header.get("version") != version:
        raise error(f"{path}: {name} version {header.get('version')!r} is not supported; "
                    f"this neubtf_mi reads version {version} only")
    return header, arrays
