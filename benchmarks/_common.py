"""What every benchmark shares: its argument parser and its one result file.

Every benchmark writes one current result under ``docs/results/`` (``--result``;
``--result -`` prints only), the file the docs cite. A benchmark that prints
Markdown records what it prints with :func:`recorded`; one that writes JSON
writes ``args.result`` itself through :mod:`neubtf_mi.atomic`.

Import-light on purpose: ``--help`` loads neither Dr.Jit nor Mitsuba.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import os
import shlex
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "docs" / "results"


def parser(doc: str, result: str, threads: int | None = None) -> argparse.ArgumentParser:
    """An argument parser described by ``doc`` (a module docstring), with
    ``--result`` (default ``docs/results/<result>``) and, unless ``threads`` is
    None, ``--threads`` (Dr.Jit worker threads, default ``threads``)."""
    p = argparse.ArgumentParser(description=doc.strip().split("\n\n")[0],
                                epilog="\n\n".join(doc.strip().split("\n\n")[1:]),
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--result", default=str(RESULTS / result), metavar="PATH",
                   help=f"where the result goes (default docs/results/{result}; "
                        "'-': print only)")
    if threads is not None:
        p.add_argument("--threads", type=int, default=threads,
                       help=f"Dr.Jit worker threads (default {threads})")
    return p


def add_render_timing(p: argparse.ArgumentParser) -> None:
    """The options of a benchmark that times renders of small scenes at several thread
    counts: ``--threads`` (a list, default 1 2), ``--res``, ``--spp``, ``--max-depth``
    and ``--repeats``."""
    p.add_argument("--threads", type=int, nargs="+", default=[1, 2],
                   help="Dr.Jit thread counts to measure (default 1 2)")
    p.add_argument("--res", type=int, default=128, help="image side in pixels (default 128)")
    p.add_argument("--spp", type=int, default=16, help="samples per pixel (default 16)")
    p.add_argument("--max-depth", type=int, default=3,
                   help="integrators' max_depth (default 3)")
    p.add_argument("--repeats", type=int, default=3,
                   help="timed rounds, interleaved; the median is reported (default 3)")


def pick(text: str, known: dict, what: str) -> dict:
    """``{name: known[name]}`` for the comma-separated names of ``text`` (an option such
    as ``--materials``); exits with one line naming ``--<what>s`` and the known names for
    an unknown one."""
    out = {}
    for name in text.split(","):
        if name not in known:
            raise SystemExit(f"--{what}s: unknown {what} {name!r} (known: {', '.join(known)})")
        out[name] = known[name]
    return out


def write_plotted_result(args, argv, text: str, plot, caption: str) -> None:
    """``--result`` (unless ``-``): the command line, ``text`` and its plot beside it
    (``plot(png_path)`` draws it), the plot shown under ``caption``."""
    path = result_path(args)
    if path is None:
        return
    from neubtf_mi.atomic import atomic_write_text
    png = path.with_suffix(".png")
    atomic_write_text(path, f"$ {command_line(argv)}\n\n{text}\n\n![{caption}]({png.name})\n")
    plot(png)


def result_path(args) -> Path | None:
    """The ``--result`` path, or None for ``--result -``."""
    return None if args.result == "-" else Path(args.result)


def command_line(argv=None) -> str:
    """The command that ran this benchmark, as a user would type it."""
    raw = sys.argv[1:] if argv is None else list(argv)
    return shlex.join(["python", os.path.relpath(sys.argv[0])] + raw)


class _Tee(io.TextIOBase):
    def __init__(self, stream):
        self.stream, self.text = stream, io.StringIO()

    def write(self, s):
        self.text.write(s)
        return self.stream.write(s)

    def flush(self):
        self.stream.flush()


@contextlib.contextmanager
def recorded(args, argv=None):
    """Print the command line, then copy everything printed inside the block to
    the ``--result`` file (atomically, once the block finishes without error)."""
    tee = _Tee(sys.stdout)
    sys.stdout = tee
    try:
        print(f"$ {command_line(argv)}\n")
        yield
    finally:
        sys.stdout = tee.stream
    path = result_path(args)
    if path is not None:
        from neubtf_mi.atomic import atomic_write_text
        path.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_text(path, tee.text.getvalue())
        print(f"wrote {path}")
