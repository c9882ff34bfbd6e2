"""Render a synthetic BTF of a periodic height-field patch with Mitsuba 3.

The patch is the unit square of the local frame (u along +x, v along +y), tiled
periodically, with the surface ``z = height_scale * (h(u, v) - mean(h))``: the
reference plane z = 0 (the texel grid) is the mean height, so the offset network
has to learn the parallax of everything above and below it. Heights are in units of
the patch width.

A BTF sample for texel (x, y), level k and pair (wi, wo) is the average over
``spp`` points p = (u, v, 0) jittered in the 2^k x 2^k texel footprint centred on the
texel centre of the radiance seen along the line through p in direction -wo, lit by
a directional light from wi of unit irradiance perpendicular to wi (the dataset
convention, see :mod:`neubtf_mi.data.dataset`).

Effects (each a switch; one that is off is not computed at all):

``parallax``          real geometry along the view ray (parallax and masking). Off:
                      the surface point straight below p is shaded (a flat plane with
                      the patch's albedo and normals), no masking.
``shadows``           a shadow ray towards wi from every shaded point.
``interreflections``  number of indirect bounces (0 = direct light only).
``prefilter``         levels k > 0 rendered with their 2^k footprint. Off: level 0 only.

Directions (``per_texel``): every image is one (wi, wo) pair for all its texels
(:func:`direction_pairs`; the default for plastics and diffuse bases). With
``per_texel=True`` (the default for the glossy bases) every texel of every training
image draws its own pair (:func:`texel_direction_pairs`, a Latin hypercube per texel),
as NeuMIP's synthetic data does, so 256 images x 7 levels x 64^2 texels hold millions
of distinct pairs instead of 256, for the same samples and spp; the held-out images
stay fixed-pair images (the same pairs the per-image dataset of that seed holds out).

Rays are traced in batches of whole images (all texels x levels x spp) as
one Dr.Jit kernel; periodicity is exact: a ray that leaves the unit cell re-enters at
the opposite side (``_march``), so nothing depends on how many tiles are modelled.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path

import drjit as dr      # safe: importing this module ran neubtf_mi/__init__ (libLLVM) first
import mitsuba as mi
import numpy as np

from .dataset import max_levels
from ..seeds import SEED_STRIDE
from ..variant import ensure_variant
from .dataset import DatasetWriter, split_by_pair
from .directions import (check_distribution, default_pairs, default_per_texel,
                         direction_pairs, texel_direction_pairs)
from .geometry import (ALBEDO_FILE, HEIGHT_FILE, bsdf_dict, geometry_record, make_mesh,
                       mesh_arrays, surface_z)

#: A ray that crosses more unit cells than this is given up (counted as escaped).
MAX_SEGMENTS = 24


# ----------------------------------------------------------------------------- the scene

@dataclass
class Effects:
    parallax: bool = True
    shadows: bool = True
    interreflections: int = 1
    prefilter: bool = True

    def as_meta(self) -> dict:
        return {"parallax": self.parallax, "masking": self.parallax,
                "shadows": self.shadows, "interreflections": int(self.interreflections),
                "prefilter": self.prefilter}


class PatchRenderer:
    """A periodic height-field patch as a Mitsuba scene, and the BTF sample kernel."""

    def __init__(self, height: np.ndarray, albedo: np.ndarray, *, height_scale: float,
                 bsdf: str = "diffuse", roughness: float = 0.3, margin: int = 2):
        ensure_variant()
        height = np.asarray(height, np.float64)
        albedo = np.asarray(albedo, np.float32)
        if height.ndim != 2 or albedo.shape != height.shape + (3,):
            raise ValueError(f"height [H, W] and albedo [H, W, 3] must match, got "
                             f"{height.shape} and {albedo.shape}")
        if height_scale < 0 or not math.isfinite(height_scale):
            raise ValueError(f"height_scale must be finite and >= 0, got {height_scale}")
        if not 0 < roughness <= 1:
            raise ValueError(f"roughness must be in (0, 1], got {roughness}")
        self.H, self.W = height.shape
        z = surface_z(height, height_scale)
        self.zmin, self.zmax = float(z.min()), float(z.max())
        self.ztop = self.zmax + 1e-4 + 1e-3 * height_scale   # rays start/escape here
        self.geometry = geometry_record(height, height_scale=height_scale, bsdf=bsdf,
                                        roughness=roughness)
        # Vertices at texel centres, the grid extended periodically by `margin` texels
        # on every side so that the unit cell [0, 1]^2 is covered with no seam.
        mesh = make_mesh("patch", *mesh_arrays(z, margin))
        mesh.set_bsdf(mi.load_dict(bsdf_dict(self.geometry["base_bsdf"], albedo)))
        self.scene = mi.load_dict({"type": "scene", "patch": mesh})
        self.sampler = mi.load_dict({"type": "independent"})

    # -- periodic ray marching -------------------------------------------------------

    def _march(self, o, d, active, find_hit: bool):
        """Follow rays through the periodic tiling, one unit cell at a time.

        A ray that leaves the cell [0, 1]^2 re-enters at the opposite side; one that
        rises above the patch escapes. ``find_hit=False``: an occlusion query (cheap
        ``ray_test``), returns the hit mask. ``find_hit=True``: returns the surface
        interaction of the first hit and its validity mask.
        """
        scene, ztop = self.scene, self.ztop
        o = mi.Point3f(o.x - dr.floor(o.x), o.y - dr.floor(o.y), o.z)
        pi = dr.zeros(mi.PreliminaryIntersection3f) if find_hit else mi.Bool(False)
        state = (o, pi, mi.Bool(active), mi.UInt32(0))

        def body(o, pi, active, seg):
            tx = dr.select(d.x > 0, (1 - o.x) / d.x, dr.select(d.x < 0, -o.x / d.x, dr.inf))
            ty = dr.select(d.y > 0, (1 - o.y) / d.y, dr.select(d.y < 0, -o.y / d.y, dr.inf))
            tside = dr.maximum(dr.minimum(tx, ty), 0)
            ttop = dr.select(d.z > 0, dr.maximum((ztop - o.z) / d.z, 0), dr.inf)
            ray = mi.Ray3f(o, d)
            ray.maxt = dr.minimum(tside, ttop)
            if find_hit:
                pi = scene.ray_intersect_preliminary(ray, active=active)
                hit = pi.is_valid()
            else:
                pi = hit = scene.ray_test(ray, active)
            go = active & ~hit & (tside < ttop) & (seg + 1 < MAX_SEGMENTS)
            p = o + d * tside
            px = dr.select(tx <= ty, dr.select(d.x > 0, 0.0, 1.0), p.x - dr.floor(p.x))
            py = dr.select(ty <= tx, dr.select(d.y > 0, 0.0, 1.0), p.y - dr.floor(p.y))
            o = dr.select(go, mi.Point3f(px, py, p.z), o)
            return o, pi, go, seg + 1

        o, pi, _, _ = dr.while_loop(state, lambda o, pi, active, seg: active, body)
        if not find_hit:
            return pi & active
        valid = pi.is_valid() & active
        si = pi.compute_surface_interaction(mi.Ray3f(o, d), mi.RayFlags.All, valid)
        return si, valid & si.is_valid()

    def _direct(self, si, wi, active, shadows: bool):
        """Radiance towards si.wi from the unit-irradiance directional light along wi."""
        ctx = mi.BSDFContext()
        bsdf = si.bsdf()
        value = bsdf.eval(ctx, si, si.to_local(wi), active)      # f * cos(theta_i)
        lit = mi.Bool(active)
        if shadows:
            ray = si.spawn_ray(wi)
            blocked = self._march(ray.o, wi, active, find_hit=False)
            lit &= ~blocked
        return dr.select(lit, value, 0.0)

    # -- the sample kernel ------------------------------------------------------------

    def render(self, wi: np.ndarray, wo: np.ndarray, lods, spp: int, seed: int,
               effects: Effects) -> np.ndarray:
        """``P`` images per level: returns float32 [P, len(lods), H, W, 3].

        ``wi``/``wo``: [P, 3], one pair per image (all its levels and texels), or
        [P, len(lods), H, W, 3], one pair per texel of every level.
        """
        L, H, W, S = len(lods), self.H, self.W, int(spp)
        wi, wo = np.asarray(wi, np.float32), np.asarray(wo, np.float32)
        per_texel = wi.ndim == 5
        if per_texel and (wi.shape[1:] != (L, H, W, 3) or wo.shape != wi.shape):
            raise ValueError(f"per-texel directions must be [P, {L}, {H}, {W}, 3], got "
                             f"{wi.shape} and {wo.shape}")
        wi, wo = wi.reshape(-1, 3), wo.reshape(-1, 3)
        P = len(wi) // (L * H * W) if per_texel else len(wi)
        n = P * L * H * W * S

        idx = dr.arange(mi.UInt32, n)
        j = idx % S
        group = idx // S                  # = ((pair * L + lev) * H + y) * W + x
        x = group % W
        t = group // W
        y = t % H
        t = t // H
        lev = t % L
        pair = t // L

        def table(a):       # evaluated (opaque) arrays: new values, same kernel
            a = mi.Float(np.ascontiguousarray(a, np.float32)) if a.ndim == 1 else \
                mi.Vector3f(*(mi.Float(np.ascontiguousarray(a[:, c])) for c in range(3)))
            dr.make_opaque(a)
            return a
        which = group if per_texel else pair        # one gather either way
        wi_d = dr.gather(mi.Vector3f, table(wi), which)
        wo_d = dr.gather(mi.Vector3f, table(wo), which)
        footprint = dr.gather(mi.Float, table(np.exp2(np.asarray(lods, np.float32))), lev)

        sampler = self.sampler
        sampler.seed(seed, n)
        # Jitter in the footprint: stratified s x s when spp is a square, else random.
        s = int(round(math.sqrt(S)))
        xi = sampler.next_2d()
        if s * s == S:
            xi = mi.Point2f((mi.Float(j % s) + xi.x) / s, (mi.Float(j // s) + xi.y) / s)
        u = (mi.Float(x) + 0.5 + (xi.x - 0.5) * footprint) / W
        v = (mi.Float(y) + 0.5 + (xi.y - 0.5) * footprint) / H

        if effects.parallax:
            o = mi.Point3f(u, v, 0) + wo_d * (self.ztop / wo_d.z)
            si, active = self._march(o, -wo_d, True, find_hit=True)
        else:
            ray = mi.Ray3f(mi.Point3f(u, v, self.ztop), mi.Vector3f(0, 0, -1))
            si = self.scene.ray_intersect(ray)
            active = si.is_valid()
            si.wi = si.to_local(wo_d)
        radiance = self._direct(si, wi_d, active, effects.shadows)

        throughput = mi.Spectrum(1.0)
        ctx = mi.BSDFContext()
        for _ in range(int(effects.interreflections)):
            bs, weight = si.bsdf().sample(ctx, si, sampler.next_1d(), sampler.next_2d(), active)
            d = si.to_world(bs.wo)
            active &= dr.any(weight != 0) & (d.z != 0)
            throughput *= weight
            ray = si.spawn_ray(d)
            si, active = self._march(ray.o, d, active, find_hit=True)
            radiance += throughput * self._direct(si, wi_d, active, effects.shadows)

        radiance = dr.block_sum(radiance, S) / S
        out = np.array(radiance, dtype=np.float32)                # [3, P*L*H*W]
        return out.T.reshape(P, L, H, W, 3)


# ----------------------------------------------------------------------------- generate

def _lod_list(lods, resolution: int, prefilter: bool) -> list[int]:
    if not prefilter:
        return [0]
    if lods is None:
        lods = max_levels(resolution)
    levels = list(range(int(lods))) if np.isscalar(lods) else [int(k) for k in lods]
    if not levels or min(levels) < 0 or len(set(levels)) != len(levels):
        raise ValueError(f"lods must be a count >= 1 or distinct levels >= 0, got {lods!r}")
    if 2 ** max(levels) > resolution:
        raise ValueError(f"lods: level {max(levels)} has a footprint of {2 ** max(levels)} "
                         f"texels, more than the resolution {resolution}")
    return levels


def _effects(parallax, shadows, interreflections, prefilter) -> Effects:
    bounces = int(interreflections) if not isinstance(interreflections, bool) else (
        1 if interreflections else 0)
    if bounces < 0:
        raise ValueError(f"interreflections must be >= 0 bounces, got {interreflections}")
    return Effects(bool(parallax), bool(shadows), bounces, bool(prefilter))


def generate(height: np.ndarray, albedo: np.ndarray, out, *, height_scale: float,
             bsdf: str = "diffuse", roughness: float = 0.3, resolution: int | None = None,
             directions="auto", distribution: str = "stratified", lods=None, spp: int = 8,
             seed: int = 0, parallax: bool = True, shadows: bool = True,
             interreflections=True, prefilter: bool = True, dtype: str = "float16",
             test_fraction: float = 0.1, overwrite: bool = False, progress: bool = True,
             batch_samples: int = 1 << 20, meta: dict | None = None,
             per_texel="auto") -> Path:
    """Render a BTF dataset of a height-field patch into directory ``out``.

    ``height`` [h, w] in [0, 1] and ``albedo`` [h, w, 3] (linear) are resampled
    (periodically) to ``resolution`` if given. ``directions`` is a pair count or an
    explicit ``(wi, wo)`` tuple of [n, 3] arrays: the images per level; ``"auto"``
    (default): :func:`~neubtf_mi.data.directions.default_pairs` of the base BSDF
    (1,024 for glossy plastics, 256 otherwise). ``per_texel=True``:
    the training images draw one pair per texel (:func:`texel_direction_pairs`, same
    ``distribution``); the held-out images keep the fixed pairs that the per-image
    dataset of the same arguments holds out. ``"auto"`` (default):
    :func:`~neubtf_mi.data.directions.default_per_texel` of the base BSDF (per texel
    for roughplastic and roughconductor) unless ``directions`` is an explicit tuple. ``lods``: a count, a list of
    levels, or ``None`` (default) for every level down to one texel (so a
    renderer's footprint lod never has to leave the trained range). ``interreflections``: number of
    indirect bounces (True = 1, False = 0). Returns the dataset path.
    """
    from tqdm import tqdm
    from .images import resample_periodic

    if spp < 1:
        raise ValueError(f"spp must be >= 1, got {spp}")
    height = np.asarray(height, np.float32)
    albedo = np.asarray(albedo, np.float32)
    if resolution is not None:
        if resolution < 2:
            raise ValueError(f"resolution must be >= 2, got {resolution}")
        height = resample_periodic(height, resolution)
        albedo = resample_periodic(albedo, resolution)
    effects = _effects(parallax, shadows, interreflections, prefilter)
    H, W = height.shape
    levels = _lod_list(lods, min(H, W), effects.prefilter)
    if per_texel not in (True, False, "auto"):
        raise ValueError(f"per_texel must be True, False or 'auto', got {per_texel!r}")
    if per_texel == "auto":
        per_texel = not isinstance(directions, tuple) and default_per_texel(bsdf)
    if isinstance(directions, tuple):
        wi, wo = (np.asarray(a, np.float32).reshape(-1, 3) for a in directions)
        distribution = "explicit"
    else:
        check_distribution(distribution)
        if directions == "auto":
            directions = default_pairs(bsdf, roughness)
        wi, wo = direction_pairs(int(directions), distribution, seed)
    P, L = len(wi), len(levels)

    renderer = PatchRenderer(height, albedo, height_scale=height_scale, bsdf=bsdf,
                             roughness=roughness)
    per_pair = L * H * W * spp
    pairs_per_batch = max(1, min(P, batch_samples // per_pair))
    meta = dict(meta or {})
    meta.setdefault("producer", {})
    meta["producer"] = {"name": "neubtf generate", **meta["producer"],
                        "height_scale": height_scale, "bsdf": bsdf, "roughness": roughness,
                        "spp": spp, "seed": seed, "distribution": distribution,
                        "height_units": "patch width; reference plane z = 0 = mean height"}
    meta["geometry"] = renderer.geometry
    meta["effects"] = effects.as_meta()
    meta["n_pairs"] = P
    meta["image_order"] = "image n = pair * n_lods + level index"
    test_images = None
    if per_texel:
        # The held-out pairs of the per-image dataset of these arguments (same design,
        # same split), so both kinds of data are scored on the same held-out pairs.
        _, test_images = split_by_pair(np.repeat(wi, L, 0), np.repeat(wo, L, 0),
                                       test_fraction, seed)
        n_fixed = len(test_images) // L
        meta["image_order"] += ("; training images have one (wi, wo) per texel, "
                                "held-out images one per image")
        meta["distinct_pairs"] = (P - n_fixed) * L * H * W + n_fixed

    t0 = time.perf_counter()
    with DatasetWriter(out, P * L, H, W, dtype, meta, test_fraction=test_fraction,
                       seed=seed, overwrite=overwrite, per_texel=per_texel,
                       test_images=test_images) as writer:
        np.save(writer.tmp / HEIGHT_FILE, height)
        np.save(writer.tmp / ALBEDO_FILE, albedo)
        if per_texel:
            _fill_texel_directions(writer, wi, wo, test_images, L, distribution, seed)
        bar = tqdm(total=P, unit="pair", disable=not progress, desc=Path(out).name)
        for start in range(0, P, pairs_per_batch):
            sl = slice(start, min(P, start + pairs_per_batch))
            if per_texel:        # the design, as the writer holds it: [k, L, H, W, 3]
                img_sl = slice(sl.start * L, sl.stop * L)
                b_wi = np.asarray(writer.wi[img_sl]).reshape(-1, L, H, W, 3)
                b_wo = np.asarray(writer.wo[img_sl]).reshape(-1, L, H, W, 3)
            else:
                b_wi, b_wo = wi[sl], wo[sl]
            img = renderer.render(b_wi, b_wo, levels, spp, seed * SEED_STRIDE + start, effects)
            k = img.shape[0]
            rep = (lambda a: a.reshape(k * L, H, W, 3)) if per_texel else \
                (lambda a: np.repeat(a, L, 0))
            writer.write(start * L, img.reshape(k * L, H, W, 3), rep(b_wi), rep(b_wo),
                         np.tile(np.asarray(levels, np.float32), k))
            bar.update(k)
        bar.close()
        seconds = time.perf_counter() - t0
        writer.meta["generation"] = {"seconds": round(seconds, 3),
                                     "samples": P * per_pair,
                                     "samples_per_second": round(P * per_pair / seconds)}
        return writer.close()


def _fill_texel_directions(writer, wi, wo, test_images, L: int, distribution: str,
                           seed: int, max_samples: int = 1 << 22) -> None:
    """Write the per-texel design into ``writer``'s direction arrays: fixed pairs for
    the held-out images, :func:`texel_direction_pairs` for the others, one level and
    a band of rows at a time (at most ``max_samples`` pairs in memory), each band
    from its own seed ``(seed, level, row)`` so the design does not depend on
    the band size."""
    P, H, W = len(wi), writer.height, writer.width
    is_test = np.zeros(P, bool)
    is_test[np.asarray(test_images) // L] = True
    for p in np.flatnonzero(is_test):
        writer.wi[p * L:(p + 1) * L] = wi[p]
        writer.wo[p * L:(p + 1) * L] = wo[p]
    train = np.flatnonzero(~is_test)
    rows = max(1, min(H, max_samples // max(1, len(train) * W)))
    for lev in range(L):
        images = train * L + lev
        for y0 in range(0, H, rows):
            y1 = min(H, y0 + rows)
            d_wi, d_wo = texel_direction_pairs(len(train), (y1 - y0) * W, distribution,
                                               seed=[seed, lev, y0])
            writer.wi[images, y0:y1] = d_wi.reshape(len(train), y1 - y0, W, 3)
            writer.wo[images, y0:y1] = d_wo.reshape(len(train), y1 - y0, W, 3)


def generate_preset(name: str, out, *, resolution: int = 64, seed: int = 0,
                    height_scale: float | None = None, bsdf: str | None = None,
                    roughness: float | None = None, **kwargs) -> Path:
    """Render a built-in preset (see :mod:`neubtf_mi.data.presets`)."""
    from .presets import get_preset
    preset = get_preset(name)
    height, albedo = preset(resolution, seed)
    meta = kwargs.pop("meta", None) or {}
    meta.setdefault("material", name)
    meta.setdefault("producer", {"preset": name, "description": preset.description})
    return generate(height, albedo, out,
                    height_scale=preset.height_scale if height_scale is None else height_scale,
                    bsdf=bsdf or preset.bsdf,
                    roughness=preset.roughness if roughness is None else roughness,
                    seed=seed, meta=meta, **kwargs)
