"""The shipped scenes render as they did: small renders at fixed seeds against stored references.

A refactoring of the model, the samplers, the plugins or the file formats must
leave what a user sees unchanged. Each case renders a shipped scene, scaled down,
at a fixed seed, and compares it with ``tests/data/reference_renders.npz``
(plain float32 arrays, loaded without pickle). The tolerance is float noise: the
same program on the same machine gives the same bits, and a changed order of
floating-point operations moves a pixel by ~1e-6 of the image's mean, while any
change of what is computed (a sampler's density, a lookup's level, a lost
parallax) moves the image by 1e-3 or more.

Regenerate (only after a change that is *meant* to change renders, and say so in
the commit)::

    python3 tests/test_reference_renders.py --write
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
REFERENCE = ROOT / "tests" / "data" / "reference_renders.npz"

#: The cases left out of the fast subset (``-m "not slow"``): the largest renders.
SLOW_CASES = {"gallery", "preview_path_symbolic"}
#: name -> (scene, defines, integrator override or None, mode, spp)
CASES = {
    # The README's first command, scaled down: neubtf_path, footprint lod, learned sampler.
    "preview": ("preview.xml", {"res": "48"}, None, "wavefront", 8),
    # Stock path in Mitsuba's default symbolic mode (the learned sampler under path).
    "preview_path_symbolic": ("preview.xml", {"res": "32"}, {"type": "path", "max_depth": 4},
                              "symbolic", 4),
    # A second shipped material (rough plastic α 0.5, per-texel data).
    "preview_leather": ("preview.xml", {"res": "32", "material": "materials/leather.npz"},
                        None, "wavefront", 4),
    # Four shipped materials side by side.
    "gallery": ("gallery.xml", {"width": "96", "height": "32"}, None, "wavefront", 4),
    # A far plane that reads many levels of detail.
    "far_plane": ("far_plane.xml", {"width": "64", "height": "40"}, None, "wavefront", 4),
}

#: Relative tolerances: mean |difference| and the largest |difference|, over the image's mean.
MEAN_TOL, MAX_TOL = 1e-4, 1e-2


def render_case(name: str) -> np.ndarray:
    import mitsuba as mi

    import neubtf_mi
    from neubtf_mi.render.driver import render

    neubtf_mi.set_variant("llvm_ad_rgb")
    scene_file, defines, integrator, mode, spp = CASES[name]
    scene = neubtf_mi.load_file(str(ROOT / "scenes" / scene_file), **defines)
    image, _ = render(scene, spp=spp, mode=mode, seed=3,
                      integrator=mi.load_dict(integrator) if integrator else None)
    return np.asarray(image, np.float32)


@pytest.fixture(scope="module")
def references():
    if not REFERENCE.is_file():
        pytest.fail(f"{REFERENCE} is missing: python3 tests/test_reference_renders.py --write")
    with np.load(REFERENCE, allow_pickle=False) as f:
        return {k: f[k] for k in f.files}


@pytest.mark.parametrize("name", [pytest.param(n, marks=pytest.mark.slow) if n in SLOW_CASES else n
                                  for n in sorted(CASES)])
def test_shipped_scene_renders_as_its_reference(name, references):
    image, ref = render_case(name), references[name]
    assert image.shape == ref.shape, f"{name}: shape {image.shape}, reference {ref.shape}"
    assert np.isfinite(image).all(), f"{name}: NaN or inf in the render"
    scale = float(np.mean(np.abs(ref)))
    assert scale > 0, f"{name}: the reference is black"
    diff = np.abs(image - ref) / scale
    assert diff.mean() <= MEAN_TOL and diff.max() <= MAX_TOL, (
        f"{name}: differs from its reference by {diff.mean():.2e} in the mean and "
        f"{diff.max():.2e} at most (of the image's mean; tolerances {MEAN_TOL:g}, {MAX_TOL:g})")


def write_references() -> None:
    from neubtf_mi.atomic import atomic_savez
    images = {name: render_case(name) for name in sorted(CASES)}
    REFERENCE.parent.mkdir(parents=True, exist_ok=True)
    atomic_savez(REFERENCE, images)
    for name, img in images.items():
        print(f"{name}: {img.shape}, mean {img.mean():.4f}")


if __name__ == "__main__":
    if sys.argv[1:] != ["--write"]:
        sys.exit(__doc__)
    write_references()
