"""What a material's learned sampler gains in image space, at equal CPU time.

    from neubtf_mi.model import weights
    from neubtf_mi.evaluate.sampler_gain import measure, pays, describe
    gains = measure(weights.load("bumps.npz"))
    print("\\n".join(describe(gains)), pays(gains))

The standard scene (:func:`scene`): a plane of the material, tiled, seen at
about 53 degrees from its normal, lit by

* ``sky``: a sky-gradient environment map alone (dim blue at the zenith, bright
  and warm at the horizon, dark below it; a numpy bitmap, so no file);
* ``sky+lamp``: the same sky and a small bright sphere light out of the frame,
  about where the plane mirrors the camera, giving the plane's centre a quarter of
  the sky's irradiance (:data:`LAMP_SHARE`; the stock ``path`` integrator samples
  it by next-event estimation too). A lamp as bright as the whole sky is a poor
  test: then the error of both strategies is dominated by what no BSDF sampler
  changes (``path``'s choice between the two emitters, the lamp's highlight inside
  a pixel), and every sampler measures below 1 by its time alone, even one that
  gains well under the sky alone.

Each is rendered by the stock ``path`` integrator in wavefront mode
(:func:`neubtf_mi.render.driver.render`), with ``importance="learned"`` and with
``importance="cosine"``, against a reference of :attr:`GainSettings.reference_spp`
samples per pixel with ``importance="cosine"`` (both strategies are unbiased; the
cosine reference does not depend on the sampler under test). After one warm-up
render of each (which compiles the kernels), the two are rendered alternately,
once per seed, and timed with :func:`time.process_time` (CPU seconds of every
thread). Then, per strategy,

* relative MSE = ``mean((image - reference)^2) / mean(reference)^2``, averaged
  over the seeds (:func:`relative_mse`);
* efficiency = ``1 / (relative MSE * seconds)`` (:func:`efficiency`): the inverse
  of the error at unit time; seconds are the median over the seeds (robust to the
  odd render slowed by other work on a shared machine);
* gain = efficiency(learned) / efficiency(cosine) (:func:`gain`).

The reference's own noise adds the same absolute error to both strategies and so
pulls the gain slightly toward 1 (by about ``spp / reference_spp`` of the
cosine's error). A sampler *pays* (:func:`pays`) when the gain is at least 1 in
both scenes; ``neubtf train-sampler`` keeps a sampler only then.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass

import drjit as dr
import mitsuba as mi
import numpy as np

from ..render.bsdf import in_memory
from ..render.driver import render

#: The two scenes, by name: whether each has the lamp.
SCENES = {"sky": False, "sky+lamp": True}
#: The lamp: a sphere's centre and radius, out of the frame, about where the plane
#: mirrors the camera (a highlight).
LAMP_CENTER, LAMP_RADIUS = (0.3, 1.4, -2.2), 0.05
#: The lamp's irradiance at the plane's centre over the sky's (its radiance follows).
LAMP_SHARE = 0.25
#: The strategies compared, as the ``neubtf`` BSDF's ``importance`` parameter.
IMPORTANCE = ("learned", "cosine")


@dataclass(frozen=True)
class GainSettings:
    """How large the measurement is (the defaults: tens of seconds per material on
    one thread; docs/training.md)."""
    resolution: int = 64          # the film is resolution x resolution pixels
    spp: int = 16                 # samples per pixel of each timed render
    reference_spp: int = 512      # of the reference (cosine sampling)
    seeds: int = 8                # timed renders of each strategy, alternated
    max_depth: int = 3
    tiles: float = 12.0           # the material's tiles across the plane's side (6 units)

    def __post_init__(self):
        for name in ("resolution", "spp", "reference_spp", "seeds", "max_depth"):
            v = getattr(self, name)
            if not isinstance(v, int) or isinstance(v, bool) or v < 1:
                raise ValueError(f"sampler gain setting {name}={v!r}: must be a positive "
                                 "integer")
        if not self.tiles > 0:
            raise ValueError(f"sampler gain setting tiles={self.tiles!r}: must be positive")


#: What :func:`measure` uses when given no settings (``neubtf train-sampler``'s gate).
DEFAULT_SETTINGS = GainSettings()


def sky_rows(height: int = 64) -> tuple[np.ndarray, np.ndarray]:
    """The sky's polar angle and radiance (RGB) per row of its bitmap, from the zenith
    (top) to the nadir. Above the horizon it rises smoothly from a dim blue at the
    zenith to a bright warm white at the horizon; below it, a dim ground."""
    theta = (np.arange(height) + 0.5) / height * np.pi
    t = np.clip(theta / (np.pi / 2), 0.0, 1.0)[:, None] ** 2
    zenith, horizon = np.float32([0.15, 0.25, 0.6]), np.float32([1.6, 1.45, 1.25])
    sky = zenith + (horizon - zenith) * t
    ground = np.float32([0.08, 0.07, 0.06])
    return theta, np.where((theta < np.pi / 2)[:, None], sky, ground).astype(np.float32)


def sky_bitmap(height: int = 64) -> mi.Bitmap:
    """The latitude-longitude bitmap of :func:`sky_rows`, constant along each row."""
    _, rows = sky_rows(height)
    return mi.Bitmap(np.ascontiguousarray(np.repeat(rows[:, None, :], 2 * height, 1)))


def lamp_radiance(share: float | None = None, height: int = 64) -> list:
    """The lamp's radiance (RGB) for an irradiance at the plane's centre (facing +y) of
    ``share`` (default :data:`LAMP_SHARE`) times the sky's: the sky's
    ``2 pi sum L cos(theta) sin(theta) dtheta`` over the rows above the horizon; the
    small sphere's ``L pi r^2 cos / d^2``."""
    share = LAMP_SHARE if share is None else share
    theta, rows = sky_rows(height)
    up = theta < np.pi / 2
    w = np.cos(theta[up]) * np.sin(theta[up]) * (np.pi / height) * 2 * np.pi
    sky = (rows[up] * w[:, None]).sum(0)
    c = np.asarray(LAMP_CENTER, np.float64)
    d2 = float(c @ c)
    per_radiance = np.pi * LAMP_RADIUS ** 2 * (c[1] / np.sqrt(d2)) / d2
    return [float(v) for v in share * sky / per_radiance]


def scene(model, lamp: bool, sampling: str, settings: GainSettings = DEFAULT_SETTINGS):
    """The standard scene (module doc) with ``model`` (a :class:`NeuralBTF`) on the plane,
    sampled by ``sampling`` (``"learned"`` or ``"cosine"``). The world's up is +y."""
    half = 3.0
    bsdf = {"type": "neubtf", "weights": in_memory(model), "importance": sampling,
            "to_uv": mi.ScalarTransform4f().scale([settings.tiles, settings.tiles, 1.0])}
    d = {"type": "scene",
         "integrator": {"type": "path", "max_depth": settings.max_depth},
         "sensor": {"type": "perspective", "fov": 30,
                    "to_world": mi.ScalarTransform4f().look_at(origin=[0, 1.5, 2.0],
                                                               target=[0, 0, 0], up=[0, 1, 0]),
                    "film": {"type": "hdrfilm", "width": settings.resolution,
                             "height": settings.resolution, "rfilter": {"type": "box"}},
                    "sampler": {"type": "independent", "sample_count": settings.spp}},
         "sky": {"type": "envmap", "bitmap": sky_bitmap()},
         # the xy rectangle turned to face +y, the material tiled `tiles` times per side
         "plane": {"type": "rectangle", "bsdf": bsdf,
                   "to_world": mi.ScalarTransform4f().rotate([1, 0, 0], -90).scale(
                       [half, half, 1.0])}}
    if lamp:
        d["lamp"] = {"type": "sphere", "center": list(LAMP_CENTER), "radius": LAMP_RADIUS,
                     "emitter": {"type": "area", "radiance": {"type": "rgb",
                                                              "value": lamp_radiance()}},
                     "bsdf": {"type": "diffuse", "reflectance": {"type": "rgb", "value": 0.0}}}
    return mi.load_dict(d)


def relative_mse(image, reference) -> float:
    """``mean((image - reference)^2) / mean(reference)^2`` over every pixel and channel."""
    a, r = np.asarray(image, np.float64), np.asarray(reference, np.float64)
    return float(np.mean((a - r) ** 2) / max(np.mean(r) ** 2, 1e-300))


def efficiency(rel_mse: float, seconds: float) -> float:
    """``1 / (relative MSE * seconds)``: the inverse of the error at unit time."""
    return 1.0 / max(rel_mse * seconds, 1e-300)


def gain(rel_mse: dict, seconds: dict) -> float:
    """efficiency(learned) / efficiency(cosine), from ``{sampling: value}`` dicts."""
    return (efficiency(rel_mse["learned"], seconds["learned"])
            / efficiency(rel_mse["cosine"], seconds["cosine"]))


def _timed(scn, spp: int, seed: int):
    t0 = time.process_time()
    image, _ = render(scn, spp, mode="wavefront", seed=seed)
    return np.asarray(image), time.process_time() - t0


def measure_scene(model, lamp: bool, settings: GainSettings = DEFAULT_SETTINGS) -> dict:
    """One scene's measurement (module doc): ``{"gain", "rel_mse": {sampling: ...},
    "seconds": {sampling: ...}}``, relative MSE (the mean over the seeds) and CPU
    seconds (the median) of one timed render."""
    scenes = {s: scene(model, lamp, s, settings) for s in IMPORTANCE}
    reference, _ = _timed(scenes["cosine"], settings.reference_spp, seed=1 << 20)
    for s in IMPORTANCE:                                      # compile: not timed
        _timed(scenes[s], settings.spp, seed=(1 << 20) + 1)
    errors = {s: [] for s in IMPORTANCE}
    seconds = {s: [] for s in IMPORTANCE}
    for k in range(settings.seeds):
        order = IMPORTANCE if k % 2 == 0 else IMPORTANCE[::-1]
        for s in order:
            image, t = _timed(scenes[s], settings.spp, seed=k)
            errors[s].append(relative_mse(image, reference))
            seconds[s].append(t)
    rel = {s: float(np.mean(errors[s])) for s in IMPORTANCE}
    sec = {s: float(np.median(seconds[s])) for s in IMPORTANCE}
    return {"gain": gain(rel, sec), "rel_mse": rel, "seconds": sec}


def measure(model, settings: GainSettings | None = None) -> dict:
    """The gain of ``model``'s sampler in both scenes: ``{"scenes": {name:
    measure_scene(...)}, "settings": ...}`` (JSON-ready: it goes into the weights
    file's ``info``). ``model`` must have a sampler."""
    if model.sampler is None:
        raise ValueError("the material has no learned sampler to measure")
    settings = settings or DEFAULT_SETTINGS
    return {"scenes": {name: measure_scene(model, lamp, settings)
                       for name, lamp in SCENES.items()},
            "settings": asdict(settings), "threads": dr.thread_count()}


def pays(record: dict) -> bool:
    """Whether the sampler's gain is at least 1 in every scene of ``record``
    (:func:`measure`)."""
    return all(m["gain"] >= 1.0 for m in record["scenes"].values())


def describe(record: dict) -> list[str]:
    """One line per scene of ``record`` (:func:`measure`): the gain, then the relative
    MSE and the CPU seconds of each strategy."""
    out = []
    for name, m in record["scenes"].items():
        r, t = m["rel_mse"], m["seconds"]
        out.append(f"  {name}: gain {m['gain']:.2f}x (relative MSE learned {r['learned']:.4g}, "
                   f"cosine {r['cosine']:.4g}; seconds learned {t['learned']:.3f}, "
                   f"cosine {t['cosine']:.3f})")
    return out
