"""Rendering in passes: execution modes, pass sizes and the seed of each pass.

Execution mode. A Python BSDF is traced into Mitsuba's kernels; how Dr.Jit runs
the integrator's loop and the BSDF's virtual call decides the speed:

``symbolic`` (Dr.Jit's default)
    one megakernel; the path loop and the BSDF call are recorded symbolically.
    Low memory, but the network inside a symbolic loop/call is slow on LLVM.
``wavefront``
    ``SymbolicLoops`` and ``SymbolicCalls`` off: each bounce is evaluated as
    its own set of kernels over all paths, so the network runs as straight-line
    vectorised code. Much faster, but memory grows with pixels × spp, so the
    samples are split into passes of at most ``max_paths`` paths
    (:func:`pass_sizes`), each with its own seed (:func:`pass_seed`), and
    averaged: the estimate is the same.

Both the driver (:func:`neubtf_mi.render.driver.render`, which splits the
samples of any integrator into ``mi.render`` calls) and ``neubtf_path`` (which
splits them inside one ``render()`` and accumulates one image block) use these
helpers, so the two agree on what pass ``i`` renders.
"""

from __future__ import annotations

import contextlib

import drjit as dr

from ..seeds import SEED_STRIDE

MODES = ("wavefront", "symbolic")
#: Paths (pixels × spp) per wavefront pass: passes that fit the CPU caches better
#: win, in time and in peak memory (measured: experiments/pass-size).
DEFAULT_MAX_PATHS = 1 << 18


def pass_seed(seed, i: int):
    """Seed of pass ``i`` of a render at ``seed``: an int, or a Dr.Jit ``UInt32`` (the
    opaque seed of a render under ``dr.freeze``, which a Python int would make part of
    the recording's key)."""
    return (seed if isinstance(seed, dr.ArrayBase) else int(seed)) + int(i) * SEED_STRIDE


def check_mode(mode: str) -> None:
    if mode not in MODES:
        raise ValueError(f"render mode must be one of {MODES}, got {mode!r}")


@contextlib.contextmanager
def execution_mode(mode: str):
    """Context manager selecting ``wavefront`` or ``symbolic`` evaluation."""
    check_mode(mode)
    if mode == "symbolic":
        yield
        return
    with dr.scoped_set_flag(dr.JitFlag.SymbolicLoops, False), \
            dr.scoped_set_flag(dr.JitFlag.SymbolicCalls, False):
        yield


def evaluated() -> bool:
    """Whether Dr.Jit runs loops and calls evaluated (the ``wavefront`` mode of
    :func:`execution_mode`), so that Python sees each call's inputs as arrays."""
    return not (dr.flag(dr.JitFlag.SymbolicCalls) or dr.flag(dr.JitFlag.SymbolicLoops))


def film_pixels(sensor) -> int:
    """Pixels a pass traces for ``sensor``: the crop, plus the filter's border when sampled."""
    film = sensor.film()
    size = film.crop_size()
    if film.sample_border():
        size += 2 * film.rfilter().border_size()
    return int(size[0]) * int(size[1])


def pass_sizes(spp: int, pixels: int, max_paths: int) -> list[int]:
    """Samples per pass: ``spp`` split so that no pass exceeds ``max_paths`` paths."""
    per_pass = max(1, max_paths // max(1, pixels))
    return [per_pass] * (spp // per_pass) + ([spp % per_pass] if spp % per_pass else [])


def passes(spp: int, sensor, max_paths: int, mode: str) -> list[tuple[int, int]]:
    """``[(pass index, samples), ...]`` of a render: one pass in ``symbolic`` mode."""
    check_mode(mode)
    sizes = pass_sizes(spp, film_pixels(sensor), max_paths) if mode == "wavefront" else [spp]
    return list(enumerate(sizes))
