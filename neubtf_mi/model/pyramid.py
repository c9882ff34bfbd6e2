"""Neural texture pyramids: learned feature mipmaps sampled at ``(uv, lod)``.

Storage is one flat differentiable ``Float`` buffer per pyramid: level ``k`` is a
``size_k × size_k × C`` block (row-major, channels innermost) starting at
``offset_k``. A flat buffer (rather than one ``dr.Texture`` per level) lets a
query pick its level at run time: ``offset`` and ``size`` are then gathered
from small tables, and one kernel serves every level.

Sampling is bilinear and periodic (the material tiles). Two modes combine
levels (``lod`` = log2 of the footprint in finest-level texels):

``interp`` (NeuMIP)
    ``l = clip(lod, 0, L-1)``; the result is the linear blend of the bilinear
    samples of levels ``floor(l)`` and ``floor(l)+1`` (trilinear filtering).
``cat`` (the poster; Instant-NGP style)
    the bilinear samples of all levels are concatenated (``C × L`` features),
    level ``k`` scaled by ``w_k = clip(k + 1 - l, 0, 1)``: levels at or coarser
    than the query get weight 1, finer ones 0, and the one level just finer
    than ``l`` fades out linearly, so the features are continuous in ``lod``.

When ``lod`` is a Python number (a scene that does not use level of detail),
weights and level choices are resolved while tracing: levels of weight 0 are
not sampled at all, and no per-query level arithmetic is emitted.
"""

from __future__ import annotations

import contextlib
import math
from numbers import Real

import drjit as dr
import mitsuba as mi
import numpy as np


def level_offsets(sizes: list[int], channels: int) -> list[int]:
    """Start of each level in the flat buffer (and the total as last entry)."""
    offsets = [0]
    for s in sizes:
        offsets.append(offsets[-1] + s * s * channels)
    return offsets


@contextlib.contextmanager
def expanded_scatters(pyramids):
    """Compile the pyramids' gradient scatters in ``ReduceMode.Expand`` (LLVM).

    The reverse-mode derivative of every texel gather is a scatter-add into the
    pyramid's gradient. On the CPU, Dr.Jit's default for a buffer above
    ``dr.expand_threshold()`` (2^20 floats) is one atomic add per value, and
    x86 has no atomic float add (a compare-and-swap loop). ``Expand`` gives each
    worker thread its own copy and adds non-atomically: the step's scatter kernel
    is measurably faster (experiments/training-step-layout). Memory: one copy of
    the buffer per thread, during the backward pass only.
    Only Dr.Jit's LLVM backend reads the threshold: on CUDA (hardware atomics)
    this changes nothing.
    """
    previous = dr.expand_threshold()
    largest = max((p.float_count for p in pyramids), default=0)
    dr.set_expand_threshold(max(previous, largest))
    try:
        yield
    finally:
        dr.set_expand_threshold(previous)


def wrap_unit(x):
    """``x mod 1`` in ``[0, 1]``; non-finite values map to 0.

    Taking the fractional part *before* scaling by the level size keeps full
    precision for uv far outside [0, 1] (e.g. uv = 1e6 would otherwise lose
    all sub-texel bits in ``uv * size``).
    """
    f = x - dr.floor(x)
    return dr.select(dr.isfinite(f), f, 0.0)


def _wrap_index(i, size):
    """Periodic texel index for ``i`` in ``[-1, size]``."""
    i = dr.select(i < 0, i + size, i)
    return dr.select(i >= size, i - size, i)


def bilinear(buffer, offset, size, channels: int, u, v, active=True) -> list:
    """Periodic bilinear lookup of one level.

    ``offset`` and ``size`` are Python ints (static level) or ``UInt32`` arrays
    (per-query level). ``u``, ``v`` must already lie in ``[0, 1]``.
    """
    Int = mi.Int32
    size_f = size if isinstance(size, int) else mi.Float(size)
    size_i = size if isinstance(size, int) else Int(size)
    x = u * size_f - 0.5
    y = v * size_f - 0.5
    x0 = dr.floor(x)
    y0 = dr.floor(y)
    fx = x - x0
    fy = y - y0
    ix0 = _wrap_index(Int(x0), size_i)
    iy0 = _wrap_index(Int(y0), size_i)
    ix1 = _wrap_index(ix0 + 1, size_i)
    iy1 = _wrap_index(iy0 + 1, size_i)
    w00 = (1 - fx) * (1 - fy)
    w01 = fx * (1 - fy)
    w10 = (1 - fx) * fy
    w11 = fx * fy
    texels = [iy * size_i + ix for iy in (iy0, iy1) for ix in (ix0, ix1)]
    g = _gather_texels(buffer, texels, offset, channels, active)
    return [dr.fma(g[0][c], w00, dr.fma(g[1][c], w01, dr.fma(g[2][c], w10, g[3][c] * w11)))
            for c in range(channels)]


#: Read 4-channel texels as one packet (see :func:`_gather_texels`). A switch
#: only so that the tests can compare both ways.
PACKET_TEXELS = True


def _gather_texels(buffer, texels: list, offset, channels: int, active) -> list:
    """The ``channels`` values of each texel (level-relative index) of a level.

    A texel of 4 channels is one aligned 16-byte packet: one packet load per
    texel and, in the backward, one packet scatter-add instead of four scalar
    ones: the step's scatter kernels are measurably faster
    (experiments/training-step-layout).
    """
    if channels == 4 and PACKET_TEXELS:
        base = offset // 4 if isinstance(offset, int) else mi.Int32(offset) // 4
        return [dr.gather(mi.Vector4f, buffer, mi.UInt32(t + base), active) for t in texels]
    base = offset if isinstance(offset, int) else mi.Int32(offset)
    out = []
    for t in texels:
        idx = mi.UInt32(t * channels + base)
        out.append([dr.gather(mi.Float, buffer, idx + c, active) for c in range(channels)])
    return out


class NeuralPyramid:
    """A learned ``levels × size_k² × channels`` feature mipmap.

    ``NeuralPyramid(sizes, channels, mode)`` declares the structure;
    ``buffer`` holds the data (set by :meth:`alloc` or from a weights file).
    """

    def __init__(self, sizes: list[int], channels: int, mode: str, buffer=None):
        self.sizes = list(sizes)
        self.channels = int(channels)
        self.mode = mode
        self.offsets = level_offsets(self.sizes, self.channels)
        self.buffer = buffer
        self._tables = None

    def _level_tables(self):
        """Per-level ``(offset, size)`` arrays for per-query level selection."""
        if self._tables is None:      # built on first use: needs a JIT variant
            self._tables = (mi.UInt32(self.offsets[:-1]), mi.UInt32(self.sizes))
        return self._tables

    @property
    def levels(self) -> int:
        return len(self.sizes)

    @property
    def float_count(self) -> int:
        return self.offsets[-1]

    @property
    def features(self) -> int:
        return self.channels * (self.levels if self.mode == "cat" else 1)

    def alloc(self, rng: np.random.Generator, scale: float = 0.1) -> "NeuralPyramid":
        """Fill with ``U(±scale)`` features (small, so the MLP starts near-linear)."""
        data = rng.uniform(-scale, scale, self.float_count).astype(np.float32)
        self.buffer = mi.Float(data)
        return self

    # -- numpy views, for saving and inspection ------------------------------
    def to_numpy(self) -> list[np.ndarray]:
        flat = np.asarray(self.buffer.numpy(), dtype=np.float32)
        return [flat[a:b].reshape(s, s, self.channels)
                for a, b, s in zip(self.offsets[:-1], self.offsets[1:], self.sizes)]

    def from_numpy(self, levels: list[np.ndarray]) -> "NeuralPyramid":
        self.buffer = mi.Float(np.concatenate([np.ravel(l) for l in levels]).astype(np.float32))
        return self

    # -- sampling ------------------------------------------------------------
    def sample(self, uv, lod, active=True) -> list:
        """Features at ``uv`` (any real values: tiles) and level of detail ``lod``.

        ``lod`` is a Python number or a ``Float`` array; it is clamped to
        ``[0, levels-1]`` (NaN counts as 0).
        """
        u, v = wrap_unit(uv.x), wrap_unit(uv.y)
        last = self.levels - 1
        if isinstance(lod, Real):
            lod = 0.0 if math.isnan(lod) else min(max(float(lod), 0.0), float(last))
            return self._sample_static(u, v, lod, active)
        lod = dr.clip(dr.select(dr.isnan(lod), 0.0, lod), 0.0, float(last))
        return self._sample_dynamic(u, v, lod, active)

    def _level(self, k, u, v, active):
        return bilinear(self.buffer, self.offsets[k], self.sizes[k], self.channels, u, v, active)

    def _sample_static(self, u, v, lod: float, active) -> list:
        C = self.channels
        if self.mode == "cat":
            out = []
            for k in range(self.levels):
                w = min(max(k + 1.0 - lod, 0.0), 1.0)
                if w == 0.0:
                    out.extend([mi.Float(0.0)] * C)   # literal zeros: no lookups
                else:
                    f = self._level(k, u, v, active)
                    out.extend(f if w == 1.0 else [x * w for x in f])
            return out
        k0 = int(math.floor(lod))
        t = lod - k0
        f0 = self._level(k0, u, v, active)
        if t == 0.0:
            return f0
        f1 = self._level(k0 + 1, u, v, active)
        return [dr.lerp(a, b, t) for a, b in zip(f0, f1)]

    def _sample_dynamic(self, u, v, lod, active) -> list:
        C = self.channels
        if self.mode == "cat":
            out = []
            for k in range(self.levels):
                w = dr.clip(k + 1.0 - lod, 0.0, 1.0)
                f = self._level(k, u, v, active & (w > 0))
                out.extend([x * w for x in f])
            return out
        k0 = mi.UInt32(dr.floor(lod))
        k1 = dr.minimum(k0 + 1, self.levels - 1)
        t = lod - mi.Float(k0)
        out = []
        samples = []
        offset_table, size_table = self._level_tables()
        for k in (k0, k1):
            off = dr.gather(mi.UInt32, offset_table, k)
            size = dr.gather(mi.UInt32, size_table, k)
            samples.append(bilinear(self.buffer, off, size, C, u, v, active))
        for a, b in zip(*samples):
            out.append(dr.lerp(a, b, t))
        return out
