"""Built-in procedural micro-geometry presets (numpy only).

Each preset maps ``(resolution, seed)`` to ``(height, albedo)``: ``height`` is an
``[H, W]`` float32 array in [0, 1] and ``albedo`` an ``[H, W, 3]`` linear-RGB float32
array in [0, 1]. Everything is periodic with period 1 in u and v (all frequencies are
integers per patch, distances wrap), so a patch tiles seamlessly. Row index = v,
column index = u, as in the dataset format. A preset also carries its default height
scale (in units of the patch width) and base BSDF.

    >>> from neubtf_mi.data.presets import PRESETS
    >>> height, albedo = PRESETS["bricks"](64, seed=0)
    >>> PRESETS["bricks"].height_scale, PRESETS["bricks"].bsdf
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np


@dataclass(frozen=True)
class Preset:
    name: str
    make: Callable[[int, int], tuple[np.ndarray, np.ndarray]]
    height_scale: float
    bsdf: str
    roughness: float
    description: str

    def __call__(self, resolution: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
        if resolution < 2:
            raise ValueError(f"resolution must be >= 2, got {resolution}")
        height, albedo = self.make(int(resolution), int(seed))
        return (np.clip(height, 0, 1).astype(np.float32),
                np.clip(albedo, 0, 1).astype(np.float32))


# ----------------------------------------------------------------------------- helpers

def _grid(res: int) -> tuple[np.ndarray, np.ndarray]:
    """Texel-centre coordinates (u, v) in [0, 1), arrays of shape [res, res] (row = v)."""
    t = (np.arange(res) + 0.5) / res
    u, v = np.meshgrid(t, t)
    return u, v


def periodic_noise(res: int, rng: np.random.Generator, scale: float, octaves: int = 1,
                   channels: int = 1) -> np.ndarray:
    """Smooth periodic noise, zero mean, unit variance: white noise low-passed in
    Fourier space (a Gaussian of width ``scale`` cycles per patch). Several octaves
    add finer detail with halving amplitude."""
    fx = np.fft.fftfreq(res) * res
    f2 = fx[None, :] ** 2 + fx[:, None] ** 2
    out = np.zeros((channels, res, res))
    for o in range(octaves):
        s = scale * 2 ** o
        spectrum = np.fft.fft2(rng.standard_normal((channels, res, res)))
        layer = np.real(np.fft.ifft2(spectrum * np.exp(-f2 / (2 * s * s))))
        layer /= layer.std(axis=(1, 2), keepdims=True) + 1e-12
        out += layer * 0.5 ** o
    out /= out.std(axis=(1, 2), keepdims=True) + 1e-12
    return out[0] if channels == 1 else np.moveaxis(out, 0, -1)


def _normalise(h: np.ndarray) -> np.ndarray:
    lo, hi = h.min(), h.max()
    return (h - lo) / (hi - lo) if hi > lo else np.zeros_like(h)


def _mix(a, b, t):
    """Blend colours a and b (length-3) with weight t [H, W] -> [H, W, 3]."""
    t = np.asarray(t)[..., None]
    return np.asarray(a) * (1 - t) + np.asarray(b) * t


def _smoothstep(e0, e1, x):
    t = np.clip((x - e0) / (e1 - e0), 0, 1)
    return t * t * (3 - 2 * t)


def _wrap(d: np.ndarray) -> np.ndarray:
    """Shortest periodic difference in [-0.5, 0.5)."""
    return d - np.round(d)


# ----------------------------------------------------------------------------- presets

def weave(res: int, seed: int):
    """Plain-weave cloth: threads along u and v, alternating over/under."""
    rng = np.random.default_rng(seed)
    u, v = _grid(res)
    n = max(2, res // 16) * 2                    # even number of threads per patch
    pu, pv = u * n, v * n
    iu, iv = np.floor(pu), np.floor(pv)
    fu, fv = pu - iu, pv - iv
    thread_u = np.sin(np.pi * fv) ** 0.5         # thread running along u (profile across v)
    thread_v = np.sin(np.pi * fu) ** 0.5
    over = ((iu + iv) % 2) == 0                  # which thread is on top in this cell
    # The top thread bulges in the middle of its crossing and dips at its ends.
    bulge_u = 0.6 + 0.4 * np.cos(np.pi * (fu - 0.5))
    bulge_v = 0.6 + 0.4 * np.cos(np.pi * (fv - 0.5))
    hu, hv = thread_u * bulge_u, thread_v * bulge_v
    height = np.where(over, np.maximum(hu, 0.55 * hv), np.maximum(hv, 0.55 * hu))
    fibre = periodic_noise(res, rng, res / 6) * 0.04
    height = _normalise(height + fibre)
    top_is_u = np.where(over, hu >= 0.55 * hv, 0.55 * hu > hv)
    warp, weft = np.array([0.55, 0.12, 0.10]), np.array([0.80, 0.65, 0.35])
    albedo = np.where(top_is_u[..., None], warp, weft) * (0.75 + 0.25 * height[..., None])
    return height, albedo


def bricks(res: int, seed: int):
    """Running-bond bricks with recessed mortar joints and per-brick colour."""
    rng = np.random.default_rng(seed)
    u, v = _grid(res)
    rows, cols = 4, 2                            # bricks per patch (2:1 bricks)
    pv = v * rows
    row = np.floor(pv)
    pu = u * cols + 0.5 * (row % 2)
    col = np.floor(pu) % cols
    fu, fv = pu - np.floor(pu), pv - row
    edge = np.minimum(np.minimum(fu, 1 - fu) / cols, np.minimum(fv, 1 - fv) / rows)
    inside = _smoothstep(0.008, 0.022, edge)     # mortar half-width ~1.5 % of the patch
    bump = periodic_noise(res, rng, res / 8, octaves=2) * 0.08
    brick_id = (row * cols + col).astype(int)
    tint = rng.uniform(0.75, 1.15, size=(rows * cols, 1))[brick_id]
    height = _normalise(inside * (0.85 + bump))
    brick = np.array([0.55, 0.22, 0.13]) * tint
    albedo = _mix([0.55, 0.53, 0.50], [0, 0, 0], inside) + brick * inside[..., None]
    albedo *= (0.9 + 0.1 * periodic_noise(res, rng, res / 4)[..., None]).clip(0.6, 1.2)
    return height, albedo


def rocks(res: int, seed: int):
    """Rounded pebbles: a periodic Voronoi diagram (cells = stones), dark gaps."""
    rng = np.random.default_rng(seed)
    u, v = _grid(res)
    n = 12
    sites = rng.random((n, 2))
    d = np.stack([np.hypot(_wrap(u - sx), _wrap(v - sy)) for sx, sy in sites])
    order = np.sort(d, axis=0)
    f1, f2 = order[0], order[1]
    cell = np.argmin(d, axis=0)
    size = np.sqrt(1.0 / n)
    gap = (f2 - f1) / size                       # 0 on the cell border
    dome = np.sqrt(np.clip(1 - (f1 / (0.75 * size)) ** 2, 0, 1))
    height = np.minimum(dome, _smoothstep(0.0, 0.35, gap))
    height = _normalise(height * rng.uniform(0.7, 1.0, n)[cell]
                        + 0.05 * periodic_noise(res, rng, res / 5, octaves=2))
    greys = rng.uniform(0.25, 0.6, (n, 1)) * np.array([1.0, 0.95, 0.85])
    albedo = greys[cell] * (0.6 + 0.4 * height[..., None])
    return height, albedo


def grooves(res: int, seed: int):
    """Brushed/machined metal: parallel V grooves along u with slight wobble."""
    rng = np.random.default_rng(seed)
    u, v = _grid(res)
    n = max(3, res // 8)
    wobble = 0.15 * np.sin(2 * np.pi * u * 2 + rng.uniform(0, 2 * np.pi)) / n
    phase = (v + wobble) * n
    f = phase - np.floor(phase)
    height = np.abs(2 * f - 1)                   # V-shaped profile across v
    height = _normalise(height + 0.05 * periodic_noise(res, rng, res / 3))
    albedo = np.broadcast_to(np.array([0.95, 0.80, 0.55]), height.shape + (3,)).copy()
    albedo *= (0.9 + 0.1 * height)[..., None]
    return height, albedo


def bumps(res: int, seed: int):
    """Hemispherical bumps on a square lattice over a slightly rough base."""
    rng = np.random.default_rng(seed)
    u, v = _grid(res)
    n = 4
    fu, fv = _wrap(u * n), _wrap(v * n)
    r = np.hypot(fu, fv) / 0.4
    height = np.sqrt(np.clip(1 - r * r, 0, 1))
    height = _normalise(height + 0.03 * periodic_noise(res, rng, res / 4))
    albedo = _mix([0.15, 0.30, 0.60], [0.85, 0.85, 0.80], (r < 1).astype(float))
    return height, albedo


def leather(res: int, seed: int):
    """Grained leather: multi-octave noise with crease valleys."""
    rng = np.random.default_rng(seed)
    n = periodic_noise(res, rng, max(2.0, res / 10), octaves=3)
    height = _normalise(1 - np.abs(np.tanh(n)))
    albedo = _mix([0.12, 0.06, 0.03], [0.35, 0.18, 0.08], height)
    return height, albedo


PRESETS: dict[str, Preset] = {p.name: p for p in (
    Preset("weave", weave, 0.04, "roughplastic", 0.4, "plain-weave cloth, two thread colours"),
    Preset("bricks", bricks, 0.06, "diffuse", 0.5, "running-bond bricks, recessed mortar"),
    Preset("rocks", rocks, 0.10, "diffuse", 0.5, "pebbles (periodic Voronoi), deep gaps"),
    Preset("grooves", grooves, 0.03, "roughconductor", 0.25, "V-grooved brushed brass"),
    Preset("bumps", bumps, 0.06, "roughplastic", 0.2, "glossy hemispherical bumps on a grid"),
    Preset("leather", leather, 0.03, "roughplastic", 0.5, "grained leather (noise creases)"),
)}


def get_preset(name: str) -> Preset:
    try:
        return PRESETS[name]
    except KeyError:
        raise ValueError(f"unknown preset {name!r}; choose one of {sorted(PRESETS)} "
                         "or 'all'") from None
