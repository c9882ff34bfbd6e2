"""Fidelity in a real render: a neural material against its own micro-geometry.

``neubtf validate MATERIAL.npz DATA`` renders, with Mitsuba's stock ``path``
integrator, the same camera, sun and tiling up to four times:

``reference``  the dataset's micro-geometry (:mod:`neubtf_mi.data.geometry`): a
               tiled triangle mesh, vertices at texel centres, ``z = scale (h -
               mean h)``, the recorded albedo texture and base BSDF, rendered twice
               with different seeds (the second gives the noise floor);
``neural``     a flat plane at z = 0 (the dataset's reference plane) carrying the
               ``neubtf`` material;
``textured``   the same flat plane with the base BSDF and albedo but no geometry
               (what one would use without a BTF: a baseline, not a target);
``oracle``     (plane only; :func:`neubtf_mi.evaluate.oracle.add_oracle`) the same
               flat plane leaving the generator's own BTF image of the render's one
               (light, view) pair: what a perfect fit of the data would score.

Why these match in expectation. A BTF value is the radiance leaving toward
``wo`` under a distant light of unit irradiance perpendicular to ``wi``, seen
along the line through ``(u, v, 0)`` in direction ``-wo``, interreflections
included up to the generator's bounce count. An orthographic camera along
``-wo`` traces exactly those lines; a ``directional`` emitter of irradiance 1
towards ``-wi`` is the light; ``path`` with ``max_depth = 2 + bounces`` gives the
direct light plus that many interreflections inside the micro-geometry. On the
flat neural plane every bounce escapes to the black sky, so the neural render is
the BTF itself.

Both planes use uv = world (x, y): the patch (period 1 in uv) has width 1, and
``tiles`` copies of it cover ``[0, tiles]^2``. The camera's footprint on the
plane stays inside that square whatever the view elevation (see
:func:`camera_dict`), so no edge is ever seen.

``sphere``: the same three on a unit sphere (pole along +y) instead of the plane,
so that one image shows every local (light, view) pair. uv is longitude/latitude
in patch units: ``2 tiles`` patches around the equator, ``tiles`` from pole to
pole, so texels are square at the equator (patch width ``pi / tiles``). The
reference displaces the sphere mesh radially by ``z * patch width`` (face
normals); the neural sphere is smooth (vertex normals). Away from the equator
the parametrisation squeezes texels in u, which the micro-geometry feels and a
BTF of square texels cannot know, so the comparison is taken only on the band of
latitudes within :data:`SPHERE_BAND_DEG` and inside 0.9 of the silhouette.

PSNR (linear and sRGB, peak 1: :func:`neubtf_mi.metrics.psnr_pair`), the
relative RMSE and the mean ratio (:func:`neubtf_mi.metrics.scale_free`) are
taken after a ``downsample x downsample`` box filter, over the interior (plane:
a ``border`` fraction cropped on each side; sphere: the band above); the
relative RMSE also per rendered pixel (:func:`compare`).
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import mitsuba as mi     # safe: importing this module ran neubtf_mi/__init__ (libLLVM) first
import numpy as np

from ..data.geometry import MicroGeometry, bsdf_dict, grid_faces, make_mesh, mesh_arrays
from ..render.driver import render
from ..seeds import SEED_STRIDE

#: Latitudes (degrees) of the sphere's comparison band, where texels are square
#: within cos(30 deg) = 0.87.
SPHERE_BAND_DEG = 30.0
#: The sphere fills the view up to this radius (1 + room for the displacement).
SPHERE_HALF_VIEW = 1.1
#: Default tiles of the sphere: 16 patches around the equator, each 22.5 degrees.
SPHERE_TILES = 8
#: Default view of the sphere: from the equator, facing it.
SPHERE_VIEW = (0.0, 0.0)


@dataclass
class Setup:
    """Camera, light and sampling of a validation render (angles in degrees)."""
    view: tuple[float, float] = (30.0, 60.0)        # (theta, phi) of the camera
    light: tuple[float, float] = (40.0, 210.0)      # (theta, phi) of the sun
    tiles: int = 4
    resolution: int = 256                            # rendered pixels per side
    downsample: int = 4
    spp: int = 128
    border: float = 0.0625
    coverage: float = 0.9                            # fraction of the tiles in view
    seed: int = 0
    lod: float = 0.0
    sphere: bool = False

    @classmethod
    def for_surface(cls, sphere: bool = False, tiles: int | None = None, view=None,
                    **fields) -> "Setup":
        """A setup whose unset ``tiles`` and ``view`` are the plane's or the sphere's defaults."""
        return cls(sphere=sphere, **fields,
                   tiles=tiles or (SPHERE_TILES if sphere else cls.tiles),
                   view=view or (SPHERE_VIEW if sphere else cls.view))

    def check(self) -> None:
        for name, (theta, _) in (("view", self.view), ("light", self.light)):
            if not 0 <= theta < 89:
                raise ValueError(f"--{name}: theta must be in [0, 89) degrees, got {theta}")
        for name in ("tiles", "resolution", "downsample", "spp"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"--{name.replace('_', '-')} must be >= 1, "
                                 f"got {getattr(self, name)}")
        if self.resolution % self.downsample:
            raise ValueError(f"--resolution {self.resolution} must be a multiple of "
                             f"--downsample {self.downsample}")
        if not 0 < self.coverage <= 1:
            raise ValueError(f"coverage must be in (0, 1], got {self.coverage}")
        if not 0 <= self.border < 0.5:
            raise ValueError(f"--border must be in [0, 0.5), got {self.border}")


def direction(theta_deg: float, phi_deg: float) -> np.ndarray:
    """Unit vector of polar angle theta from +z and azimuth phi from +x."""
    t, p = math.radians(theta_deg), math.radians(phi_deg)
    return np.array([math.sin(t) * math.cos(p), math.sin(t) * math.sin(p), math.cos(t)])


# ----------------------------------------------------------------------------- scenes

def _camera_basis(wo: np.ndarray):
    """(right, up) of the image for a camera along -wo, as Mitsuba's look_at makes
    them: left = cross(up0, dir), up = cross(dir, left), image x runs along -left."""
    up0 = np.array([0, 1, 0.0]) if abs(wo[1]) < 0.9 else np.array([-1, 0, 0.0])
    d = -wo
    left = np.cross(up0, d)
    left /= np.linalg.norm(left)
    return -left, np.cross(d, left), up0


def camera_dict(setup: Setup) -> dict:
    """An orthographic camera looking along ``-wo`` at the centre of the object.

    Mitsuba's orthographic sensor sees camera-space ``[-1, 1]^2``, scaled by its
    ``to_world``: half-width ``s`` across. On the plane z = 0 the square view is
    ``2s`` wide across the view azimuth and ``2s / cos(theta)`` along it, so
    ``s = coverage * tiles * cos(theta) / 2`` keeps it inside the tiles (at
    ``coverage`` 1 and theta 0 the pixels are exactly the tiles' texel grid).
    The sphere is seen whole: ``s`` = :data:`SPHERE_HALF_VIEW`.
    """
    wo = direction(*setup.view)
    if setup.sphere:
        centre, half = np.zeros(3), SPHERE_HALF_VIEW
    else:
        centre = np.array([setup.tiles / 2, setup.tiles / 2, 0.0])
        half = setup.coverage * setup.tiles * math.cos(math.radians(setup.view[0])) / 2
    up = _camera_basis(wo)[2]            # image rows run along v (+y) when looking down
    to_world = mi.ScalarTransform4f().look_at(origin=(centre + 4 * wo).tolist(),
                                              target=centre.tolist(), up=up.tolist()) \
        @ mi.ScalarTransform4f().scale([half, half, 1])
    return {"type": "orthographic", "to_world": to_world,
            "film": {"type": "hdrfilm", "width": setup.resolution, "height": setup.resolution,
                     "rfilter": {"type": "box"}, "pixel_format": "rgb"},
            "sampler": {"type": "independent", "sample_count": setup.spp}}


def _scene(setup: Setup, shape, bounces: int, sensor=None, lights=None):
    """The scene of ``shape``: ``setup``'s orthographic camera and sun, or ``sensor``
    (a sensor dict) and ``lights`` (``{name: emitter dict}``) instead."""
    wi = direction(*setup.light)
    # Mitsuba's `direction` is the way the light travels: from wi towards the
    # surface. `irradiance` is per unit area perpendicular to it: the BTF's unit.
    sun = {"sun": {"type": "directional", "direction": (-wi).tolist(), "irradiance": 1.0}}
    return mi.load_dict({
        "type": "scene",
        # max_depth 2 = direct light only; each further vertex one interreflection.
        "integrator": {"type": "path", "max_depth": 2 + int(bounces), "hide_emitters": True},
        "sensor": camera_dict(setup) if sensor is None else sensor,
        **(sun if lights is None else lights),
        "surface": shape,
    })


def sphere_shape(z: np.ndarray, tiles: int, bsdf: dict, displaced: bool):
    """The unit sphere with longitude/latitude uv in patch units (see module doc).

    Vertex (i, j) sits at the texel centre u = (i + 0.5) / W, v = (j + 0.5) / H,
    longitude phi = 2 pi u / (2 tiles), latitude from -90 deg (v = 0) to +90 deg
    (v = tiles). Position ``(cos lat sin phi, sin lat, cos lat cos phi)``: then
    dp/du (east) x dp/dv (north) points outwards, as the BTF frame needs (+x = u,
    +y = v, +z = normal), and Mitsuba's shading frame (s along dp/du) agrees.
    """
    H, W = z.shape
    nu, nv = 2 * tiles * W, tiles * H
    i, j = np.arange(nu + 1), np.arange(nv)          # one duplicated column closes the seam
    u, v = (i + 0.5) / W, (j + 0.5) / H
    phi = (2 * math.pi / (2 * tiles)) * u
    lat = (math.pi / tiles) * v - math.pi / 2
    P, L = np.meshgrid(phi, lat)
    n = np.stack([np.cos(L) * np.sin(P), np.sin(L), np.cos(L) * np.cos(P)], -1)
    width = math.pi / tiles                           # a patch's width on the unit sphere
    r = 1 + width * z[np.ix_(j % H, i % W)] if displaced else np.ones(L.shape)
    verts = (n * r[..., None]).reshape(-1, 3)
    U, V = np.meshgrid(u, v)
    uv = np.stack([U, V], -1).reshape(-1, 2)
    mesh = make_mesh("sphere", verts, grid_faces(nv, nu + 1), uv=uv,
                     normals=None if displaced else n.reshape(-1, 3))
    mesh.set_bsdf(mi.load_dict(bsdf))
    return mesh


def _surface(setup: Setup, bsdf: dict, z: np.ndarray, displaced: bool):
    """The plane (or sphere) carrying ``bsdf``: the mesh of height ``z`` when
    ``displaced`` (even when z is 0 everywhere), else the smooth surface.

    A smooth sphere keeps the micro-geometry's tessellation (one vertex per texel)
    with vertex normals: a coarser one would show its facets in the shading. The
    smooth plane needs no more than one texel's grid.
    """
    if setup.sphere:
        return sphere_shape(z, setup.tiles, bsdf, displaced=displaced)
    mesh = make_mesh("surface", *mesh_arrays(z if displaced else np.zeros((1, 1)), margin=1,
                                             tiles=setup.tiles))
    mesh.set_bsdf(mi.load_dict(bsdf))
    return mesh


def reference_scene(geometry: MicroGeometry, setup: Setup, bounces: int, sensor=None,
                    lights=None):
    """The dataset's micro-geometry: ``tiles x tiles`` copies of its mesh (or the
    sphere); ``sensor``, ``lights``: as :func:`_scene`'s, instead of the setup's."""
    return _scene(setup, _surface(setup, geometry.bsdf_dict(), geometry.z(), True), bounces,
                  sensor, lights)


def textured_scene(albedo: np.ndarray, base_bsdf: dict, setup: Setup, bounces: int):
    """The base BSDF and albedo on the smooth surface: no geometry at all."""
    return _scene(setup, _surface(setup, bsdf_dict(base_bsdf, albedo),
                                  np.zeros(albedo.shape[:2]), False), bounces)


def neural_scene(weights, setup: Setup, bounces: int, texels: tuple[int, int], sensor=None,
                 lights=None):
    """The ``neubtf`` material on the smooth surface (``texels``: the data's H, W);
    ``sensor``, ``lights``: as :func:`reference_scene`'s."""
    bsdf = {"type": "neubtf", "weights": str(weights), "lod": float(setup.lod)}
    return _scene(setup, _surface(setup, bsdf, np.zeros(texels), False), bounces, sensor,
                  lights)


# ----------------------------------------------------------------------------- metrics

def render_seed(setup: Setup, i: int) -> int:
    """The seed of a validation's render ``i`` (0, 1: the reference pair; 2: the
    textured plane; 3: the neural plane; 4: the oracle). A seed of its own per render:
    shared seeds would correlate the renders' noise (the flat-plane test shares them on
    purpose, to cancel it)."""
    return setup.seed * SEED_STRIDE + 17 * i


def render_image(scene, setup: Setup, seed: int, mode: str) -> np.ndarray:
    """Linear RGB ``[res, res, 3]`` float64 (row 0 = top of the image)."""
    image, _ = render(scene, spp=setup.spp, mode=mode, seed=seed)
    return np.asarray(image, np.float64)[..., :3]


def box_downsample(img: np.ndarray, k: int) -> np.ndarray:
    h, w, c = img.shape
    return img.reshape(h // k, k, w // k, k, c).mean(axis=(1, 3))


def comparison_mask(setup: Setup) -> np.ndarray:
    """Pixels (at the downsampled resolution) that the PSNR is taken over."""
    n = setup.resolution // setup.downsample
    mask = np.zeros((n, n), bool)
    if not setup.sphere:
        b = int(round(setup.border * n))
        mask[b:n - b, b:n - b] = True
        return mask
    # Where the pixel's centre ray meets the smooth unit sphere: p = a right + b up
    # + sqrt(1 - a^2 - b^2) wo; keep |latitude| <= the band and r <= 0.9.
    wo = direction(*setup.view)
    right, up, _ = _camera_basis(wo)
    t = (np.arange(n) + 0.5) / n * 2 - 1
    a, b = np.meshgrid(t * SPHERE_HALF_VIEW, -t * SPHERE_HALF_VIEW)   # row 0 = top
    r2 = a * a + b * b
    inside = r2 < 0.81
    p = (a[..., None] * right + b[..., None] * up
         + np.sqrt(np.clip(1 - r2, 0, None))[..., None] * wo)
    lat = np.degrees(np.arcsin(np.clip(p[..., 1], -1, 1)))
    return inside & (np.abs(lat) <= SPHERE_BAND_DEG)


def flip_available() -> bool:
    try:
        import flip_evaluator  # noqa: F401  (NVIDIA's FLIP, `pip install flip-evaluator`)
    except ImportError:
        return False
    return True


def compare(a: np.ndarray, b: np.ndarray, setup: Setup) -> dict:
    """``a`` against reference ``b`` over the mask.

    After the box filter: PSNR linear and sRGB (peak 1), the scale-free
    ``rel_rmse`` (RMSE / mean of ``b``: PSNR at peak 1 flatters dim materials,
    this does not) and ``ratio`` (mean of ``a`` / mean of ``b``), and HDR-FLIP
    (mean over the mask, on the linear images) when the ``flip-evaluator``
    package is installed. Per rendered pixel (no filter, the same area):
    ``rel_rmse_pixel``, the detail a close-up shows.
    """
    from ..metrics import psnr_pair, scale_free
    mask = comparison_mask(setup)
    k = setup.downsample
    pixel_mask = np.repeat(np.repeat(mask, k, axis=0), k, axis=1)
    pixel = scale_free(a[pixel_mask], b[pixel_mask])
    a, b = box_downsample(a, k), box_downsample(b, k)
    out = {key: round(v, 3) for key, v in psnr_pair(a[mask], b[mask]).items()}
    out.update({key: round(v, 5) for key, v in scale_free(a[mask], b[mask]).items()})
    out["rel_rmse_pixel"] = round(pixel["rel_rmse"], 5)
    if flip_available():
        import flip_evaluator
        err, _, _ = flip_evaluator.evaluate(np.ascontiguousarray(b, np.float32),
                                            np.ascontiguousarray(a, np.float32), "HDR",
                                            applyMagma=False)
        out["flip"] = round(float(np.asarray(err)[..., 0][mask].mean()), 5)
    return out


# ----------------------------------------------------------------------------- the run

def validate(weights, data, setup: Setup | None = None, progress: bool = True, *,
             textured: bool = True, references=None) -> dict:
    """Render and compare (see module doc). Returns numbers, notes and images.

    ``textured=False`` skips the textured-plane baseline (the oracle is
    :func:`neubtf_mi.evaluate.oracle.add_oracle`'s). ``references``: a
    folder where the two reference renders are kept (:func:`reference_images`),
    so that validating several materials trained on one dataset, with one setup,
    renders the micro-geometry once.
    """
    from tqdm import tqdm

    from ..model import weights as weights_io
    from ..variant import ensure_variant
    # A caller that only reuses finished training runs (the fidelity suite's rerun)
    # has rendered nothing yet: it may have no variant set.
    ensure_variant()
    t0 = time.perf_counter()
    setup = setup or Setup()
    setup.check()
    data, weights = Path(data), Path(weights)
    geometry = MicroGeometry.from_dataset(data)        # GeometryError names what's missing
    info = weights_io.read(weights)[0]["info"]
    meta = geometry.meta
    effects = meta.get("effects", {})
    bounces = int(effects.get("interreflections", 0))
    notes = _notes(info, meta, effects, data)
    if not flip_available():
        notes.append("FLIP not computed: `pip install flip-evaluator` (NVIDIA's FLIP) adds it")

    # Stock-plugin scenes render fastest as Dr.Jit's default symbolic megakernel; the
    # neural plane renders wavefront (neubtf_mi.render.passes: it is faster there).
    seed = lambda i: render_seed(setup, i)
    bar = tqdm(total=3 + textured, desc="validate", unit="render", disable=not progress)
    bar.set_postfix_str("reference")
    images = reference_images(geometry, setup, bounces, references, seeds=(seed(0), seed(1)))
    bar.update(2)
    if textured:
        bar.set_postfix_str("textured")
        images["textured"] = render_image(
            textured_scene(geometry.albedo, geometry.record["base_bsdf"], setup, bounces),
            setup, seed(2), "symbolic")
        bar.update(1)
    bar.set_postfix_str("neural")
    images["neural"] = render_image(neural_scene(weights, setup, bounces, geometry.height.shape),
                                    setup, seed(3), "wavefront")
    bar.update(1)
    bar.close()
    ref = images["reference"]
    mask = comparison_mask(setup)
    shown = [k for k in ("reference", "neural", "textured") if k in images]
    compared = {k: box_downsample(images[k], setup.downsample)[mask] for k in shown}
    report = {
        "material": str(weights.name), "data": data.name, "setup": asdict(setup),
        "base_bsdf": dict(geometry.record["base_bsdf"]),
        "bounces": bounces,
        "neural": compare(images["neural"], ref, setup),
        "noise_floor": compare(images["reference_seed2"], ref, setup),
        # Over the compared pixels, after the box filter.
        "mean": {k: float(v.mean()) for k, v in compared.items()},
        "peak": {k: float(v.max()) for k, v in compared.items()},
        "notes": notes, "seconds": round(time.perf_counter() - t0, 2),
        "mask": mask, "images": images,
    }
    if textured:
        report["textured"] = compare(images["textured"], ref, setup)
    return report


def reference_images(geometry: MicroGeometry, setup: Setup, bounces: int, folder=None,
                     seeds=(0, 17)) -> dict:
    """``{"reference", "reference_seed2"}``: the micro-geometry rendered with the two
    ``seeds`` (the second gives the noise floor).

    With ``folder`` the pair is kept there as ``reference-<key>.npz``, ``key`` a hash
    of everything that fixes the renders (the height and albedo maps, the geometry
    record, the setup but its ``lod``, the seeds, the bounces), and read back
    instead of rendered next time.
    """
    import hashlib
    import json

    from ..atomic import atomic_savez, read_npz
    path = None
    if folder is not None:
        fixed = {k: v for k, v in asdict(setup).items() if k != "lod"}
        text = json.dumps([geometry.record, fixed, list(seeds), bounces], sort_keys=True,
                          default=str)
        digest = hashlib.sha1(text.encode())
        for array in (geometry.height, geometry.albedo):
            digest.update(np.ascontiguousarray(array, np.float32).tobytes())
        path = Path(folder) / f"reference-{digest.hexdigest()[:16]}.npz"
        if path.is_file():
            return read_npz(path)
    images = {name: render_image(reference_scene(geometry, setup, bounces), setup, s, "symbolic")
              for name, s in zip(("reference", "reference_seed2"), seeds)}
    if path is not None:
        atomic_savez(path, images)
    return images


def _notes(info: dict, meta: dict, effects: dict, data: Path) -> list[str]:
    """Warnings about a comparison that cannot be exact."""
    from ..model.weights import trained_on
    notes = []
    name, trained_meta = trained_on(info)
    if trained_meta is not None:
        keys = ("producer", "effects", "geometry", "resolution", "lods")
        differ = [k for k in keys if k in trained_meta and trained_meta.get(k) != meta.get(k)]
        if differ:
            notes.append(f"the material was trained on dataset {name!r} whose "
                         f"{', '.join(differ)} differ from {data}'s")
    if not effects.get("parallax", True):
        notes.append("the data was rendered without parallax/masking (a flat plane with "
                     "the patch's normals); the micro-geometry reference has them")
    if not effects.get("shadows", True):
        notes.append("the data was rendered without cast shadows; the reference has them")
    return notes
