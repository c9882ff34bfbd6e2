"""Render a scene that uses ``neubtf`` materials and write PNG/EXR atomically.

Execution mode. A Python BSDF is traced into Mitsuba's kernels; how Dr.Jit runs
the integrator's loop and the BSDF's virtual call decides the speed:

``symbolic`` (Dr.Jit's default)
    one megakernel; the path loop and the BSDF call are recorded symbolically.
    Low memory, but the network inside a symbolic loop/call is slow on LLVM.
``wavefront``
    ``SymbolicLoops`` and ``SymbolicCalls`` off: each bounce is evaluated as
    its own set of kernels over all paths, so the network runs as straight-line
    vectorised code. Much faster, but memory grows with pixels × spp, so
    :func:`render` splits the samples into passes of at most ``max_paths``
    paths (different seeds) and averages them: the estimate is the same.

``benchmarks/bench_render.py`` measures both (and a third, weights baked into
the kernel as literals); ``wavefront`` is the default of ``neubtf render``.
"""

from __future__ import annotations

import contextlib
import time
from pathlib import Path

import drjit as dr
import mitsuba as mi

from ..atomic import atomic_target

MODES = ("wavefront", "symbolic")
#: Paths (pixels × spp) per wavefront pass. Measured on the preview scene at
#: 256² × 16 spp (2 cores): 2^20 paths/pass 3.8 s, 660 MB peak RSS; 2^18: 2.4 s,
#: 265 MB; 2^16: 3.6 s, 190 MB. Passes that fit the CPU caches better win.
DEFAULT_MAX_PATHS = 1 << 18


@contextlib.contextmanager
def execution_mode(mode: str):
    """Context manager selecting ``wavefront`` or ``symbolic`` evaluation."""
    if mode not in MODES:
        raise ValueError(f"render mode must be one of {MODES}, got {mode!r}")
    if mode == "symbolic":
        yield
        return
    with dr.scoped_set_flag(dr.JitFlag.SymbolicLoops, False), \
            dr.scoped_set_flag(dr.JitFlag.SymbolicCalls, False):
        yield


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


def render(scene, spp: int | None = None, mode: str = "wavefront", seed: int = 0,
           max_paths: int = DEFAULT_MAX_PATHS, integrator=None):
    """Render ``scene``; returns ``(image TensorXf, seconds)``.

    ``spp`` defaults to the scene's sampler. In ``wavefront`` mode the samples
    are split into passes of at most ``max_paths`` paths. A ``neubtf_path``
    integrator does that itself inside ``mi.render`` (its ``max_paths`` and
    ``wavefront`` are set from the arguments for this call); any other
    integrator is called once per pass here. ``integrator`` overrides the
    scene's, as for ``mi.render``.
    """
    from .integrator import NeuBTFPath
    spp_scene = scene.sensors()[0].sampler().sample_count()
    if spp is None:
        spp = spp_scene
    if spp < 1:
        raise ValueError(f"spp must be >= 1, got {spp}")
    if mode not in MODES:
        raise ValueError(f"render mode must be one of {MODES}, got {mode!r}")
    integrator = integrator or scene.integrator()
    t0 = time.perf_counter()
    if isinstance(integrator, NeuBTFPath):
        saved = integrator.max_paths, integrator.wavefront
        integrator.max_paths, integrator.wavefront = max_paths, mode == "wavefront"
        try:
            total = mi.render(scene, spp=spp, seed=seed, integrator=integrator)
            dr.eval(total)
        finally:
            integrator.max_paths, integrator.wavefront = saved
    else:
        passes = (pass_sizes(spp, film_pixels(scene.sensors()[0]), max_paths)
                  if mode == "wavefront" else [spp])
        total = None
        # Mitsuba's C++ integrators set the sensor's own sampler to the spp of
        # the call: restore it, or the next render(scene) would read the last
        # pass's spp as "the scene's" (measured: 4 instead of 16).
        sampler = scene.sensors()[0].sampler()
        try:
            with execution_mode(mode):
                for i, n in enumerate(passes):
                    img = mi.render(scene, spp=n, seed=seed + i * 7919, integrator=integrator)
                    img = img * (n / spp)
                    total = img if total is None else total + img
                    dr.eval(total)
        finally:
            sampler.set_sample_count(spp_scene)
    dr.sync_thread()
    return total, time.perf_counter() - t0


def _write_bitmap(bitmap: "mi.Bitmap", path: Path) -> None:
    threads = dr.thread_count()
    try:
        # Bitmap.write hands work to Dr.Jit's thread pool and waits for it: with
        # a pool of one thread (neubtf --threads 1) that deadlocks. Measured on
        # mitsuba 3.9.1 / drjit 1.5.0.
        if threads < 2:
            dr.set_thread_count(2)
        with atomic_target(path) as tmp:
            bitmap.write(str(tmp))
    finally:
        if threads < 2:
            dr.set_thread_count(threads)


def write_image(image, path) -> list[Path]:
    """Write ``image`` (linear RGB tensor) to ``path``.

    ``.png`` (sRGB, 8 bit) or ``.exr`` (linear, float32); any other or no suffix
    writes both ``<path>.png`` and ``<path>.exr``. Returns the files written.
    """
    path = Path(path)
    targets = [path] if path.suffix.lower() in (".png", ".exr") else \
        [path.with_suffix(".png"), path.with_suffix(".exr")]
    bitmap = mi.Bitmap(image)
    for target in targets:
        if target.suffix.lower() == ".png":
            out = bitmap.convert(mi.Bitmap.PixelFormat.RGB, mi.Struct.Type.UInt8, srgb_gamma=True)
        else:
            out = bitmap.convert(mi.Bitmap.PixelFormat.RGB, mi.Struct.Type.Float32,
                                 srgb_gamma=False)
        _write_bitmap(out, target)
    return targets

