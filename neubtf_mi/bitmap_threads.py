"""Dr.Jit's thread pool around ``mi.Bitmap`` file I/O.

Mitsuba 3.9.1's ``Bitmap`` hands its reading and writing of a file (EXR in particular)
to Dr.Jit's thread pool and waits for it: with a pool of one thread (``neubtf --threads
1``, a one-thread job) that deadlocks, and the call never returns (measured with
drjit 1.5.0). Every read or write of an image file goes through :func:`bitmap_threads`.
"""

from __future__ import annotations

import contextlib


@contextlib.contextmanager
def bitmap_threads():
    """Dr.Jit's pool at two threads or more for the block, then as it was."""
    import drjit as dr
    threads = dr.thread_count()
    if threads < 2:
        dr.set_thread_count(2)
    try:
        yield
    finally:
        if threads < 2:
            dr.set_thread_count(threads)
