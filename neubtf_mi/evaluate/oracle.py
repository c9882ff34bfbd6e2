"""The data's ceiling: what a perfect fit of the BTF would score in a validation render.

A validation render of the plane (:mod:`neubtf_mi.evaluate.validate`) has one light
direction (the sun) and one view direction (the orthographic camera), so the neural
plane shows the network at a single pair ``(wi, wo)``. The *oracle* is the generator's
own BTF image of that pair (:class:`~neubtf_mi.data.generate.PatchRenderer`, many
samples per texel, the dataset's effects and level of detail), put on the same flat
plane as a stock ``diffuse`` BSDF of reflectance ``pi B / cos(theta_i)``: under the
directional light of unit irradiance the plane then leaves ``B`` towards the camera
(``f cos = (pi B / cos) / pi * cos = B``), looked up per texel (nearest, periodic)
as the dataset's texels are.

So the oracle against the reference is what the network would score if it matched its
data exactly at this pair: the part of the error the data itself carries (its texel
resolution, the texel-centre lookup, the footprint) and the renders' noise. The network's
own error is the rest. Its numbers on the fidelity suite: docs/fidelity.md, "The
oracle: the data's ceiling".

Only the plane has one pair per render; the sphere shows every pair at once.
"""

from __future__ import annotations

import math

import numpy as np

#: Samples per texel of the oracle's BTF image, at most, and its total budget: a 64^2
#: dataset gets 1,024 per texel, a 128^2 one 256, a 256^2 one 64 (the floor).
MAX_SPP = 1024
SAMPLES = 1 << 22
#: ``seed`` offset of the oracle's BTF image against the validation's (any value that
#: differs from the renders' own seeds).
SEED = 7919


def oracle_spp(height: int, width: int) -> int:
    """Samples per texel: :data:`MAX_SPP`, fewer for big datasets (total
    :data:`SAMPLES`), at least 64."""
    return max(64, min(MAX_SPP, SAMPLES // (height * width)))


def add_oracle(report: dict, data, setup) -> dict:
    """``report`` (of :func:`~neubtf_mi.evaluate.validate.validate`, for dataset
    ``data`` and ``setup``) with the oracle's image and numbers added (``images
    ["oracle"]``, ``report["oracle"]``); unchanged for the sphere."""
    from ..data.geometry import MicroGeometry
    from .validate import compare, render_seed
    if setup.sphere:
        return report
    image = oracle_image(MicroGeometry.from_dataset(data), setup, render_seed(setup, 4))
    report["images"]["oracle"] = image
    report["oracle"] = compare(image, report["images"]["reference"], setup)
    return report


def oracle_image(geometry, setup, seed: int) -> np.ndarray:
    """The oracle plane of ``setup`` rendered (``seed``): what
    :func:`~neubtf_mi.evaluate.validate.compare` takes against the reference."""
    from .validate import render_image
    return render_image(oracle_scene(oracle_btf(geometry, setup, setup.seed), setup), setup,
                        seed, "symbolic")


def oracle_btf(geometry, setup, seed: int = 0) -> np.ndarray:
    """The generator's BTF image ``[H, W, 3]`` (row = v) at ``setup``'s light and
    view, level ``setup.lod``, with the dataset's effects."""
    from .validate import direction
    if setup.sphere:
        raise ValueError("the oracle needs one (light, view) pair: the plane, not the sphere")
    wi, wo = direction(*setup.light), direction(*setup.view)
    H, W = geometry.height.shape
    return exact_btf(geometry, wi[None], wo[None], setup.lod, oracle_spp(H, W), seed)[0, 0]


def exact_btf(geometry, wi, wo, lod: float, spp: int, seed: int) -> np.ndarray:
    """The generator's BTF of ``geometry`` with its dataset's effects (``[P, 1, H, W,
    3]``): pairs ``wi``, ``wo`` as :meth:`~neubtf_mi.data.generate.PatchRenderer.render`
    takes them, one level ``lod``."""
    from ..data.generate import Effects, PatchRenderer
    base, effects = geometry.record["base_bsdf"], geometry.meta.get("effects", {})
    renderer = PatchRenderer(geometry.height, geometry.albedo,
                             height_scale=geometry.height_scale, bsdf=base["type"],
                             roughness=float(base.get("alpha", 0.3)))
    return renderer.render(wi, wo, [float(lod)], spp, seed + SEED,
                           Effects(bool(effects.get("parallax", True)),
                                   bool(effects.get("shadows", True)),
                                   int(effects.get("interreflections", 0)), True))


def oracle_scene(btf: np.ndarray, setup):
    """The flat plane of ``setup`` leaving ``btf`` (``[H, W, 3]``, row = v) towards its
    camera: a stock ``diffuse`` BSDF of reflectance ``pi btf / cos(theta_i)``."""
    from ..data.geometry import ALBEDO_MARKER, bsdf_dict
    from .validate import _scene, _surface
    cos_i = math.cos(math.radians(setup.light[0]))
    reflectance = (math.pi / cos_i) * np.asarray(btf, np.float32)
    shape = _surface(setup, bsdf_dict({"type": "diffuse", "reflectance": ALBEDO_MARKER},
                                      reflectance), np.zeros(btf.shape[:2]), False)
    return _scene(setup, shape, bounces=0)


#: Elevation bands (degrees from the normal) of :func:`training_fit`.
BANDS = ((0, 30), (30, 50), (50, 60), (60, 70), (70, 80))


def training_fit(weights, data, images: int = 24, spp: int = 256, seed: int = 0,
                 bands=BANDS, split: str = "train", by: str = "light") -> list[dict]:
    """The network against its own training data, per band of light (``by="light"``)
    or view (``by="view"``) elevation.

    For ``images`` images of ``data``'s ``split`` (``train`` or ``test``; level 0;
    their own pairs, per image or per texel), the generator renders the same pairs at
    ``spp`` samples per texel: the exact BTF, up to its small noise. Per band of
    ``theta``, relative
    to the exact BTF's mean there: ``target`` (the stored targets' own noise),
    ``model`` (the network's error), ``model_vs_target`` (what the training loss
    sees) and ``ratio`` (the network's mean / the exact mean). A network whose
    ``model`` error is well above ``target`` underfits its data; one whose error is
    about ``target`` or below on the training pairs but not on held-out ones
    overfits.
    """
    from ..data.dataset import load_dataset
    from ..data.geometry import MicroGeometry
    from ..model import weights as weights_io
    from ..train.batches import texel_queries
    from ..train.heldout import predict
    if split not in ("train", "test"):
        raise ValueError(f"split={split!r}: must be 'train' or 'test'")
    if by not in ("light", "view"):
        raise ValueError(f"by={by!r}: must be 'light' or 'view'")
    ds = load_dataset(data)
    geometry = MicroGeometry.from_dataset(data)
    pool = ds.train_indices if split == "train" else ds.test_indices
    level0 = pool[ds.lod[pool] == 0]
    if len(level0) == 0:
        raise ValueError(f"{data}: no {split} images at level 0")
    idx = np.sort(np.random.default_rng(seed).choice(level0, min(images, len(level0)),
                                                     replace=False))
    H, W = ds.resolution
    # Every texel of the images, image by image (what training queries: texel centres).
    uv, wi, wo, _, target = texel_queries(ds, idx)
    wi, wo = (a / np.linalg.norm(a, axis=-1, keepdims=True) for a in (wi, wo))
    per_texel = lambda a: a.reshape(len(idx), 1, H, W, 3)      # exact_btf's layout
    exact = exact_btf(geometry, per_texel(wi), per_texel(wo), 0.0, spp, seed)
    exact = exact.reshape(-1, 3).astype(np.float64)
    target = target.astype(np.float64)
    model = predict(weights_io.load(weights), uv, wi, wo, None, 0.0).astype(np.float64)
    axis = wi if by == "light" else wo
    theta = np.degrees(np.arccos(np.clip(axis[:, 2], -1, 1)))
    rows = []
    for lo, hi in bands:
        m = (theta >= lo) & (theta < hi)
        if not m.any():
            continue
        mean = exact[m].mean()
        err = lambda a, b: float(np.sqrt(np.mean((a[m] - b[m]) ** 2)) / mean)
        rows.append({"band": (lo, hi), "texels": int(m.sum()), "target": err(target, exact),
                     "model": err(model, exact), "model_vs_target": err(model, target),
                     "ratio": float(model[m].mean() / mean)})
    return rows
