"""The render driver: render a scene that uses ``neubtf`` materials, write PNG/JPEG/EXR atomically.

:func:`render` is what ``neubtf render``, the benchmarks and the validation call.
It renders in passes (:mod:`neubtf_mi.render.passes`: the execution modes, the
pass sizes and seeds): an integrator that renders its own passes
(``neubtf_path``, with a ``render_passes`` method) is asked to; any other one is
called once per pass through ``mi.render`` and the passes are averaged here.

``benchmarks/bench_render.py`` measures both modes (and a third, weights baked
into the kernel as literals); ``wavefront`` is the default of ``neubtf render``.
"""

from __future__ import annotations

import time
from pathlib import Path

import drjit as dr
import mitsuba as mi

from ..atomic import atomic_target
from ..bitmap_threads import bitmap_threads
from .passes import DEFAULT_MAX_PATHS, MODES, check_mode, execution_mode, passes, pass_seed

__all__ = ["DEFAULT_MAX_PATHS", "IMAGE_SUFFIXES", "FilmSizeError", "MODES", "image_targets",
           "render", "write_image"]

#: Suffixes :func:`write_image` writes: 8-bit sRGB ones, and linear float32 ``.exr``.
SRGB_SUFFIXES = (".png", ".jpg", ".jpeg")
IMAGE_SUFFIXES = SRGB_SUFFIXES + (".exr",)


class FilmSizeError(ValueError):
    """The scene's film has no pixels (a zero width or height)."""


def check_film(sensor) -> None:
    """Raise :class:`FilmSizeError` for a film of zero width or height: Mitsuba loads
    it, and rendering it fails deep in Dr.Jit (``jit_var_shr(...): operands have
    incompatible sizes``)."""
    width, height = (int(v) for v in sensor.film().crop_size())
    if width < 1 or height < 1:
        raise FilmSizeError(f"the film is {width} x {height} pixels; its width and height "
                            "must be >= 1")


def render(scene, spp: int | None = None, mode: str = "wavefront", seed: int = 0,
           max_paths: int = DEFAULT_MAX_PATHS, integrator=None):
    """Render ``scene``; returns ``(image TensorXf, seconds)``.

    ``spp`` defaults to the scene's sampler. In ``wavefront`` mode the samples
    are split into passes of at most ``max_paths`` paths. An integrator with a
    ``render_passes(scene, sensor, seed, spp, max_paths, mode)`` method
    (``neubtf_path``) renders them itself, into one image block; any other
    integrator is called once per pass here. ``integrator`` overrides the
    scene's, as for ``mi.render``.
    """
    check_film(scene.sensors()[0])
    spp_scene = scene.sensors()[0].sampler().sample_count()
    if spp is None:
        spp = spp_scene
    if spp < 1:
        raise ValueError(f"spp must be >= 1, got {spp}")
    check_mode(mode)
    integrator = integrator or scene.integrator()
    sensor = scene.sensors()[0]
    t0 = time.perf_counter()
    if hasattr(integrator, "render_passes"):
        total = integrator.render_passes(scene, sensor, seed=seed, spp=spp,
                                         max_paths=max_paths, mode=mode)
        dr.eval(total)
    else:
        total = None
        # Mitsuba's C++ integrators set the sensor's own sampler to the spp of
        # the call: restore it, or the next render(scene) would read the last
        # pass's spp as "the scene's" (test_repeated_renders_keep_the_scenes_spp).
        sampler = sensor.sampler()
        try:
            with execution_mode(mode):
                for i, n in passes(spp, sensor, max_paths, mode):
                    img = mi.render(scene, spp=n, seed=pass_seed(seed, i),
                                    integrator=integrator)
                    img = img * (n / spp)
                    total = img if total is None else total + img
                    dr.eval(total)
        finally:
            sampler.set_sample_count(spp_scene)
    dr.sync_thread()
    return total, time.perf_counter() - t0


def _write_bitmap(bitmap: "mi.Bitmap", path: Path) -> None:
    with bitmap_threads(), atomic_target(path) as tmp:     # (a pool of one deadlocks)
        bitmap.write(str(tmp))


def image_targets(path) -> list[Path]:
    """The files :func:`write_image` writes for ``path``: itself for a suffix of
    :data:`IMAGE_SUFFIXES`, ``<path>.png`` and ``<path>.exr`` for none; another
    suffix raises ``ValueError`` (rather than writing files of other names)."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix in IMAGE_SUFFIXES:
        return [path]
    if suffix:
        raise ValueError(f"{path}: cannot write {path.suffix!r} images; name a "
                         f"{', '.join(IMAGE_SUFFIXES)} file, or give no suffix for both "
                         f"{path.stem}.png and {path.stem}.exr")
    return [path.with_suffix(".png"), path.with_suffix(".exr")]


def write_image(image, path) -> list[Path]:
    """Write ``image`` (linear RGB tensor) to ``path``.

    ``.png``/``.jpg``/``.jpeg`` (sRGB, 8 bit) or ``.exr`` (linear, float32); no
    suffix writes both ``<path>.png`` and ``<path>.exr``; any other suffix is an
    error (:func:`image_targets`). Returns the files written.
    """
    targets = image_targets(path)
    bitmap = mi.Bitmap(image)
    for target in targets:
        if target.suffix.lower() in SRGB_SUFFIXES:
            out = bitmap.convert(mi.Bitmap.PixelFormat.RGB, mi.Struct.Type.UInt8, srgb_gamma=True)
        else:
            out = bitmap.convert(mi.Bitmap.PixelFormat.RGB, mi.Struct.Type.Float32,
                                 srgb_gamma=False)
        _write_bitmap(out, target)
    return targets

