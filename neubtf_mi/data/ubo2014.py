"""Reader for the University of Bonn's factorised ``.btf`` files (UBO2014).

numpy only: no mitsuba, drjit, pickle or compiled extension. The layout follows
Bonn's own reference reader ``cgbonn/btflib`` (MATLAB, ``matlab/@btf/private/*.m``)
and the independent C++ reader ``zeroeffects/btf`` (``btf.hh``, used by the PyPI
package ``btf-extractor``); ``docs/ubo2014.md`` lists the sources and what could
and could not be verified without a real file.

File layout (all little endian, no padding)::

    signature    "!DFMF08FC" | "!FMF06FC" | "!FMF12FCE", optionally followed by "R"
    meta data    u32 size (bytes of this block, size field included), u32 version,
                 char[80] measurement setup, char[80] image sensor, char[80] light source,
                 f32 ppmm, f32[3] rgb scale factor,
                 version > 1: u32 cosine flag (1: cos(theta_light) is multiplied into the data)
                 version > 2: u32 n + char[n] measurement XML
                 version > 3: u32 n_channels + n_channels * (u32 n + char[n] channel name)
    sampling     u32 n_views, then per view: f32 theta, f32 phi (radians), u32 n_lights,
                 n_lights * (f32 theta, f32 phi)  (the same light list repeated per view)
    extent       u32 width, u32 height
    rotations    only with the "R" suffix: u32 n + n * f32[3][3]
    -- DFMF (decorrelated full matrix factorisation) --
    u32 max components, i32 colour model, f32[3] colour mean, f32[3][3] colour matrix (row major)
    per channel: u8 scalar size (2 = half, 4 = float, 8 = double), u32 n_components,
                 u32 n_rows, u32 n_cols, S[n_components], U[n_rows][n_components],
                 SxV[n_cols][n_components]           (row major)
    -- FMF (full matrix factorisation, channels stacked in the rows) --
    "!FMF12FCE" only: u8 header version; >= 1: u32 dynamic-range-reduction method;
                      >= 2: u32 w, u32 h + u16 (half) height map [h][w]
    u32 n_components, u8 scalar size, u32 n_components, u32 n_rows, u32 n_cols,
    S[n_components], U[n_rows][n_components], SxV[n_cols][n_components]

Matrix rows and columns (``btflib`` ``decode_*_texture.m``, ``btf.hh``):

* angular index ``lv = view * n_lights + light``; texel index ``xy = y * width + x``;
* DFMF: ``value[c](lv, xy) = U[c][lv] . SxV[c][xy]``;
* FMF:  ``value[c](lv, xy) = U[lv * n_channels + c] . SxV[xy]``;
* both readers also accept the transposed arrangement (texels in U, directions in SxV);
  so does this one.

Decoding order (``btflib`` ``btf.m``): matrix product -> undo the colour decorrelation
(:func:`undecorrelate`) -> undo the dynamic-range reduction (``exp(x) - 1e-5``) ->
``btflib`` then *divides out* cos(theta_light) when the cosine flag is set. The channels
come out in R, G, B order (``btflib`` YUV->RGB matrix; ``btf-extractor`` swaps them to
BGR only for OpenCV).
"""

from __future__ import annotations

import math
import os
import struct
from dataclasses import dataclass, field

import numpy as np

from .directions import spherical

__all__ = [
    "BTFFormatError",
    "UBOBTF",
    "read_btf",
    "undecorrelate",
    "angles_to_vectors",
    "ubo_dome1_angles",
    "DRR_EPS",
    "YUV_TO_RGB",
    "EFFECTS",
]

#: Offset used by Bonn's log-domain encodings (``btflib``: ``drr_eps = 1e-5``).
DRR_EPS = 1e-5

#: ``btflib`` ``undecorrelate.m`` / ``btf.hh`` ``YUVToRGB``: rgb = YUV_TO_RGB @ yuv.
YUV_TO_RGB = np.array([[1.0, 0.0, 1.13983],
                       [1.0, -0.39465, -0.5806],
                       [1.0, 2.03211, 0.0]], dtype=np.float64)
#: ``btflib``: rgb = YCOCG_TO_RGB @ (Y, Co, Cg).
YCOCG_TO_RGB = np.array([[1.0, 1.0, -1.0],
                         [1.0, 0.0, 1.0],
                         [1.0, -1.0, -1.0]], dtype=np.float64)

#: Colour models of the DFMF header (``btflib`` ``undecorrelate.m``).
COLOR_MODELS = {
    0: "RGB", 1: "YUV", 2: "LAB", 3: "PCA", 4: "YCoCg", 5: "SPECTRAL",
    6: "SPECTRAL_LINEAR", 9: "Ylog_UV", 10: "Ylog_Ulog_Vlog", 11: "Ylog_UdivY_VdivY",
    12: "log_RGB",
}
_SUPPORTED_COLOR_MODELS = (0, 1, 3, 4, 9, 10, 11, 12)

#: What a measured BTF contains, for the dataset's meta data.
EFFECTS = {"parallax": True, "shadows": True, "interreflections": True, "prefilter": False}

# (signature, format, extended FMF header). The longest match wins; an "R" after the
# signature means that a list of local-frame rotations follows the pixel extent.
_SIGNATURES = (
    (b"!DFMF08FC", "DFMF", False),
    (b"!FMF12FCE", "FMF", True),
    (b"!FMF06FC", "FMF", False),
)
_SCALAR_DTYPES = {2: np.dtype("<f2"), 4: np.dtype("<f4"), 8: np.dtype("<f8")}
_META_FIXED = 4 + 4 + 3 * 80 + 4 + 12


class BTFFormatError(ValueError):
    """A ``.btf`` file that cannot be read; the message names the file."""


# --------------------------------------------------------------------------- helpers

def angles_to_vectors(angles) -> np.ndarray:
    """(theta, phi) in radians, theta from the zenith -> unit vectors [N, 3], z up.

    ``btflib`` ``sph2cart2.m``: (sin t cos p, sin t sin p, cos t).
    """
    a = np.asarray(angles, dtype=np.float64).reshape(-1, 2)
    return spherical(a[:, 0], a[:, 1])


def ubo_dome1_angles() -> np.ndarray:
    """The 151 directions of Bonn's Dome 1 (UBO2014) as (theta, phi) radians [151, 2].

    From ``btflib`` ``create_ubo_dome1_sampling.m``: ten rings at 0, 11, 23.5, 30, 37.5,
    45, 52.5, 60, 67.5, 75 degrees with 1, 6, 12, 12, 12, 18, 18, 24, 24, 24 samples and
    azimuth offsets 0, 15, 0, 15, 0, 0, 7.5, 0, 7.5, 0 degrees (azimuths in (-180, 180]).
    The real files carry their own list, which :func:`read_btf` uses; this one is only a
    reference (tests, synthetic files).
    """
    incl = [0, 11, 23.5, 30, 37.5, 45, 52.5, 60, 67.5, 75]
    count = [1, 6, 12, 12, 12, 18, 18, 24, 24, 24]
    offset = [0, 15, 0, 15, 0, 0, 7.5, 0, 7.5, 0]
    out = []
    for t, n, o in zip(incl, count, offset):
        az = np.linspace(0.0, 360.0 * (1 - 1 / n), n) + o
        az = np.where(az >= 180.0, np.mod(az, 180.0) - 180.0, az)
        out += [(t, a) for a in az]
    return np.deg2rad(np.array(out, dtype=np.float64))


def undecorrelate(values, color_model: int, *, color_mean=None, color_matrix=None,
                  eps: float = DRR_EPS) -> np.ndarray:
    """Decorrelated channels [..., 3] -> RGB [..., 3] (``btflib`` ``undecorrelate.m``)."""
    x = np.asarray(values, dtype=np.float32)
    m = int(color_model)
    if m == 0:
        return x
    if m == 12:
        return np.exp(x) - np.float32(eps)
    if m == 1:
        return x @ YUV_TO_RGB.T.astype(np.float32)
    if m == 4:
        return x @ YCOCG_TO_RGB.T.astype(np.float32)
    if m == 3:
        mat = np.asarray(color_matrix, dtype=np.float32).reshape(3, 3)
        mean = np.asarray(color_mean, dtype=np.float32).reshape(3)
        return x @ mat + mean
    if m in (9, 10, 11):
        y = np.exp(x[..., 0]) - np.float32(eps)
        if m == 9:
            u, v = x[..., 1], x[..., 2]
        elif m == 10:
            u = np.sign(x[..., 1]) * np.exp(np.abs(x[..., 1]) + np.float32(math.log(eps)))
            v = np.sign(x[..., 2]) * np.exp(np.abs(x[..., 2]) + np.float32(math.log(eps)))
        else:
            u = x[..., 1] * (y + np.float32(eps))
            v = x[..., 2] * (y + np.float32(eps))
        return np.stack([y, u, v], axis=-1) @ YUV_TO_RGB.T.astype(np.float32)
    name = COLOR_MODELS.get(m, "unknown")
    raise NotImplementedError(f"colour model {m} ({name}) is not supported "
                              f"(supported: {list(_SUPPORTED_COLOR_MODELS)})")


# --------------------------------------------------------------------------- reader

class _Cursor:
    """Bounds-checked little-endian reads from a memory map; errors name the file."""

    def __init__(self, buf: np.ndarray, path: str):
        self.buf, self.path, self.pos, self.size = buf, path, 0, int(buf.shape[0])

    def need(self, n: int, what: str) -> None:
        if n < 0 or self.pos + n > self.size:
            raise BTFFormatError(
                f"{self.path}: truncated file: {what} needs {n} bytes at offset {self.pos}, "
                f"but the file has {self.size} bytes")

    def take(self, n: int, what: str) -> np.ndarray:
        self.need(n, what)
        out = self.buf[self.pos:self.pos + n]
        self.pos += n
        return out

    def unpack(self, fmt: str, what: str):
        n = struct.calcsize("<" + fmt)
        vals = struct.unpack("<" + fmt, self.take(n, what).tobytes())
        return vals[0] if len(vals) == 1 else vals

    def array(self, dtype, count: int, what: str) -> np.ndarray:
        dt = np.dtype(dtype)
        return self.take(dt.itemsize * int(count), what).view(dt)

    def string(self, n: int, what: str) -> str:
        raw = self.take(n, what).tobytes()
        return raw.split(b"\0", 1)[0].decode("latin-1")


@dataclass
class _Factor:
    """One matrix factorisation: ``M ~= U @ SxV.T`` (arrays may be read-only memmaps)."""
    S: np.ndarray
    U: np.ndarray
    SxV: np.ndarray
    _cache: dict = field(default_factory=dict, repr=False)

    def f32(self, name: str) -> np.ndarray:
        if name not in self._cache:
            self._cache[name] = np.ascontiguousarray(getattr(self, name), dtype=np.float32)
        return self._cache[name]


class UBOBTF:
    """A factorised Bonn BTF (``!DFMF08FC``, ``!FMF06FC``, ``!FMF12FCE``).

    Attributes: ``views`` / ``lights`` (unit vectors [n, 3], patch frame, z up, pointing
    away from the surface), ``view_angles`` / ``light_angles`` ((theta, phi) radians as
    stored), ``height``, ``width``, ``num_views``, ``num_lights``, ``cosine_flag``,
    ``color_model``, ``meta`` (the header strings, XML, channel names, ...).

    :meth:`image` / :meth:`texels` return the values as Bonn's ``btflib`` decodes them
    *before* its cosine step, i.e. exactly what is stored (cos(theta_light) included iff
    ``cosine_flag``). :meth:`radiance` returns our convention (see ``docs/ubo2014.md``).
    """

    def __init__(self, path: str, *, angle_unit: str = "rad"):
        self.path = os.fspath(path)
        if not os.path.isfile(self.path):
            raise FileNotFoundError(f"{self.path}: no such file")
        if os.path.getsize(self.path) == 0:
            raise BTFFormatError(f"{self.path}: empty file (not a UBO .btf file)")
        self._mm = np.memmap(self.path, dtype=np.uint8, mode="r")
        head = self._mm[:16].tobytes()
        matches = [s for s in _SIGNATURES if head.startswith(s[0])]
        if not matches:
            raise BTFFormatError(
                f"{self.path}: unknown signature {head[:10]!r}; expected one of "
                + ", ".join(repr(s[0].decode()) for s in _SIGNATURES) + " (optionally + 'R')")
        sig, self.format, ext = max(matches, key=lambda s: len(s[0]))
        # "R" = rotations follow. Like btf.hh we peek at the next byte; should the meta
        # data size then not match, we retry without (the size's low byte may be 0x52).
        has_r = self._mm.shape[0] > len(sig) and head[len(sig):len(sig) + 1] == b"R"
        attempts = [True, False] if has_r else [False]
        first_error = None
        for rot in attempts:
            try:
                self._parse(sig, ext, rot, angle_unit)
                break
            except BTFFormatError as exc:
                first_error = first_error or exc
        else:
            raise first_error
        self.signature = (sig + (b"R" if self._has_rotations else b"")).decode()

    # -- parsing -----------------------------------------------------------------
    def _parse(self, sig: bytes, ext: bool, rot: bool, angle_unit: str) -> None:
        c = _Cursor(self._mm, self.path)
        c.pos = len(sig) + (1 if rot else 0)
        self._has_rotations = rot
        self._read_meta(c)
        self._read_sampling(c, angle_unit)
        self.width, self.height = c.unpack("II", "pixel extent")
        if self.width == 0 or self.height == 0:
            raise BTFFormatError(f"{self.path}: inconsistent sizes: texture extent "
                                 f"{self.width} x {self.height}")
        self.rotations = np.zeros((0, 3, 3), np.float32)
        if rot:
            n = c.unpack("I", "rotation count")
            self.rotations = c.array("<f4", 9 * n, "rotations").reshape(n, 3, 3).copy()
        self.dynamic_range_reduction = 0
        self.height_map = None
        self.color_model, self.color_mean, self.color_matrix = 0, np.zeros(3), np.eye(3)
        if self.format == "DFMF":
            self._read_dfmf(c)
        else:
            self._read_fmf(c, ext)
        if c.pos != c.size:
            raise BTFFormatError(f"{self.path}: inconsistent sizes: {c.size - c.pos} unexpected "
                                 f"bytes after the factors (read {c.pos} of {c.size})")

    def _read_meta(self, c: _Cursor) -> None:
        start = c.pos
        size, version = c.unpack("II", "meta data header")
        m = {"version": version}
        m["measurement_setup"] = c.string(80, "meta data")
        m["image_sensor"] = c.string(80, "meta data")
        m["light_source"] = c.string(80, "meta data")
        m["ppmm"] = float(c.unpack("f", "meta data"))
        m["rgb_scale_factor"] = [float(v) for v in c.unpack("3f", "meta data")]
        self.cosine_flag = bool(c.unpack("I", "cosine flag")) if version > 1 else False
        m["xml"] = ""
        if version > 2:
            n = c.unpack("I", "XML length")
            m["xml"] = c.string(n, "measurement XML")
        self.num_channels = 3
        names = ["R", "G", "B"]
        if version > 3:
            self.num_channels = c.unpack("I", "channel count")
            if not 1 <= self.num_channels <= 64:
                raise BTFFormatError(f"{self.path}: inconsistent sizes: {self.num_channels} "
                                     "colour channels")
            names = []
            for _ in range(self.num_channels):
                n = c.unpack("I", "channel name length")
                names.append(c.string(n, "channel name"))
        m["channel_names"] = names
        if c.pos - start != size:
            raise BTFFormatError(f"{self.path}: inconsistent sizes: meta data block says {size} "
                                 f"bytes but version {version} has {c.pos - start}")
        m["cosine_flag"] = self.cosine_flag
        self.meta = m

    def _read_sampling(self, c: _Cursor, angle_unit: str) -> None:
        n_views = c.unpack("I", "view count")
        if n_views == 0:
            raise BTFFormatError(f"{self.path}: inconsistent sizes: no view directions")
        c.need(n_views * 12, f"{n_views} view directions")
        views, lights = np.empty((n_views, 2), np.float64), None
        for v in range(n_views):
            views[v] = c.unpack("2f", "view direction")
            n_l = c.unpack("I", "light count")
            la = c.array("<f4", 2 * n_l, f"light directions of view {v}").reshape(n_l, 2)
            if lights is None:
                if n_l == 0:
                    raise BTFFormatError(f"{self.path}: inconsistent sizes: no light directions")
                lights = la.astype(np.float64)
            elif n_l != lights.shape[0]:
                raise BTFFormatError(f"{self.path}: inconsistent sizes: view {v} has {n_l} light "
                                     f"directions, view 0 has {lights.shape[0]}")
        scale = {"rad": 1.0, "deg": math.pi / 180.0}.get(angle_unit)
        if scale is None:
            raise ValueError(f"angle_unit must be 'rad' or 'deg', not {angle_unit!r}")
        self.view_angles, self.light_angles = views * scale, lights * scale
        for name, a in (("view", self.view_angles), ("light", self.light_angles)):
            if not np.all(np.isfinite(a)) or np.any(np.abs(a[:, 0]) > math.pi / 2 + 1e-3):
                raise BTFFormatError(
                    f"{self.path}: {name} polar angles outside [0, pi/2] (max "
                    f"{np.nanmax(np.abs(a[:, 0])):.3f}); the format stores radians - "
                    f"is this a UBO .btf file (or pass angle_unit='deg')?")
        self.views = angles_to_vectors(self.view_angles).astype(np.float32)
        self.lights = angles_to_vectors(self.light_angles).astype(np.float32)
        self.num_views, self.num_lights = n_views, lights.shape[0]

    def _read_factor(self, c: _Cursor, dtype, k_file: int, rows: int, cols: int, what: str):
        s = c.array(dtype, k_file, f"{what} singular values")
        u = c.array(dtype, rows * k_file, f"{what} U ({rows} x {k_file})").reshape(rows, k_file)
        v = c.array(dtype, cols * k_file, f"{what} SxV ({cols} x {k_file})").reshape(cols, k_file)
        return _Factor(s, u, v)

    def _check_shape(self, rows: int, cols: int, per_channel: int, what: str) -> str:
        nlv, nxy = self.num_views * self.num_lights, self.width * self.height
        if (rows, cols) == (per_channel * nlv, nxy):
            return "abrdf"          # directions in U (UBO2014)
        if (rows, cols) == (per_channel * nxy, nlv):
            return "image"          # texels in U (transposed)
        raise BTFFormatError(
            f"{self.path}: inconsistent sizes: {what} is {rows} x {cols}, expected "
            f"{per_channel * nlv} x {nxy} ({per_channel} x {self.num_views} views x "
            f"{self.num_lights} lights by {self.width} x {self.height} texels) or transposed")

    def _scalar(self, size: int, what: str):
        if size not in _SCALAR_DTYPES:
            raise BTFFormatError(f"{self.path}: inconsistent sizes: {what} scalar size {size} "
                                 "(expected 2, 4 or 8 bytes)")
        return _SCALAR_DTYPES[size]

    def _read_dfmf(self, c: _Cursor) -> None:
        self.max_components = c.unpack("I", "DFMF header")
        self.color_model = int(c.unpack("i", "DFMF header"))
        self.color_mean = np.array(c.unpack("3f", "DFMF colour mean"), np.float32)
        self.color_matrix = np.array(c.unpack("9f", "DFMF colour matrix"), np.float32).reshape(3, 3)
        if self.num_channels != 3:
            raise BTFFormatError(f"{self.path}: {self.num_channels}-channel DFMF is not supported")
        self.factors, self.orientation = [], None
        for ch in range(self.num_channels):
            what = f"DFMF channel {ch}"
            dt = self._scalar(c.unpack("B", what), what)
            k, rows, cols = c.unpack("III", what + " header")
            orient = self._check_shape(rows, cols, 1, what)
            if self.orientation not in (None, orient):
                raise BTFFormatError(f"{self.path}: inconsistent sizes: channels disagree "
                                     "on the matrix orientation")
            self.orientation = orient
            self.factors.append(self._read_factor(c, dt, k, rows, cols, what))
        self.dtype = self.factors[0].U.dtype

    def _read_fmf(self, c: _Cursor, ext: bool) -> None:
        if ext:
            hv = c.unpack("B", "FMF header version")
            if hv >= 3:
                raise BTFFormatError(f"{self.path}: unknown FMF header version {hv}")
            if hv >= 1:
                self.dynamic_range_reduction = c.unpack("I", "FMF header")
            if hv >= 2:
                hw, hh = c.unpack("II", "height map extent")
                if hw * hh:
                    self.height_map = c.array("<f2", hw * hh, "height map").reshape(hh, hw) \
                        .astype(np.float32)
        k_file = c.unpack("I", "FMF header")
        dt = self._scalar(c.unpack("B", "FMF header"), "FMF")
        k, rows, cols = c.unpack("III", "FMF header")
        if k != k_file:
            raise BTFFormatError(f"{self.path}: inconsistent sizes: FMF component counts "
                                 f"{k_file} and {k} differ")
        self.orientation = self._check_shape(rows, cols, self.num_channels, "FMF U/SxV")
        self.factors = [self._read_factor(c, dt, k, rows, cols, "FMF")]
        self.max_components = k
        self.dtype = dt

    # -- decoding ----------------------------------------------------------------
    def _indices(self, view_idx, light_idx):
        v = np.atleast_1d(np.asarray(view_idx, dtype=np.int64))
        l = np.atleast_1d(np.asarray(light_idx, dtype=np.int64))
        v, l = np.broadcast_arrays(v, l)
        for name, a, n in (("view", v, self.num_views), ("light", l, self.num_lights)):
            if a.size and (a.min() < 0 or a.max() >= n):
                raise IndexError(f"{self.path}: {name} index out of range [0, {n}): "
                                 f"{a.min()}..{a.max()}")
        return v.ravel(), l.ravel()

    def _raw(self, lv: np.ndarray) -> np.ndarray:
        """Stored channels, before any colour/range decoding: [N, H*W, C] float32.

        ``lv``: angular indices ``view * n_lights + light``, one per image ([N]) or one
        per texel ([N, H*W]). Per image a value is a row of ``A[lv] @ T.T`` (A the
        angular factor, T the spatial one); per texel it is the dot product
        ``A[lv[n, xy]] . T[xy]`` of that texel's own angular row.
        """
        n, nxy, nc = lv.shape[0], self.width * self.height, self.num_channels
        per_texel = lv.ndim == 2
        out = np.empty((n, nxy, nc), np.float32)

        def product(angular, rows, spatial):
            a = np.asarray(angular[rows], np.float32)
            return np.einsum("nxk,xk->nx", a, spatial) if per_texel else a @ spatial.T

        if self.format == "DFMF":
            for ch, f in enumerate(self.factors):
                if self.orientation == "abrdf":
                    out[:, :, ch] = product(f.U, lv, f.f32("SxV"))
                else:
                    out[:, :, ch] = product(f.SxV, lv, f.f32("U"))
        else:
            f = self.factors[0]
            for ch in range(nc):
                if self.orientation == "abrdf":
                    out[:, :, ch] = product(f.U, lv * nc + ch, f.f32("SxV"))
                else:
                    out[:, :, ch] = product(f.SxV, lv, f.f32("U")[ch::nc])
        return out

    def _decode(self, raw: np.ndarray) -> np.ndarray:
        try:
            rgb = undecorrelate(raw, self.color_model, color_mean=self.color_mean,
                                color_matrix=self.color_matrix)
        except NotImplementedError as exc:
            raise BTFFormatError(f"{self.path}: {exc}") from None
        if self.dynamic_range_reduction:
            rgb = np.exp(rgb) - np.float32(DRR_EPS)
        if self.color_model in (0, 12):       # stored as R, G, B unless named otherwise
            names = [s.strip().upper() for s in self.meta["channel_names"]]
            if sorted(names) == ["B", "G", "R"] and names != ["R", "G", "B"]:
                rgb = rgb[..., [names.index("R"), names.index("G"), names.index("B")]]
        return rgb.astype(np.float32, copy=False)

    def texels(self, view_idx, light_idx) -> np.ndarray:
        """Stored values for many (view, light) pairs: float32 [N, H, W, 3] linear RGB.

        Exactly what the file encodes (``btflib`` decoding before its cosine step): if
        ``cosine_flag`` is set the values include cos(theta_light), otherwise they don't.
        """
        v, l = self._indices(view_idx, light_idx)
        rgb = self._decode(self._raw(v * self.num_lights + l))
        return rgb.reshape(v.shape[0], self.height, self.width, 3)

    def image(self, view_index: int, light_index: int) -> np.ndarray:
        """Stored values of one (view, light) pair: float32 [H, W, 3] linear RGB."""
        return self.texels([int(view_index)], [int(light_index)])[0]

    def abrdf(self, view_idx, light_idx) -> np.ndarray:
        """``btflib``'s decoded value: the stored value with cos(theta_light) divided out."""
        v, l = self._indices(view_idx, light_idx)
        out = self.texels(v, l)
        if self.cosine_flag:
            out = out / np.maximum(self.lights[l, 2], 1e-6)[:, None, None, None]
        return out

    def radiance(self, view_idx, light_idx, *, scale: float = 1.0) -> np.ndarray:
        """Our convention: radiance toward ``wo`` = view for unit irradiance from ``wi`` = light.

        ``scale * ABRDF * cos(theta_light)``: cos(theta_light) is applied only when the
        file does not already contain it. ``scale`` = 1 reads the ABRDF as a BRDF in 1/sr;
        see ``docs/ubo2014.md`` for why this is an assumption.
        """
        v, l = self._indices(view_idx, light_idx)
        out = self.texels(v, l)
        if not self.cosine_flag:
            out = out * np.maximum(self.lights[l, 2], 0.0)[:, None, None, None]
        return (out * np.float32(scale)).astype(np.float32, copy=False)

    def texel_radiance(self, view_map, light_map, *, scale: float = 1.0) -> np.ndarray:
        """:meth:`radiance` with one (view, light) pair per texel: ``view_map`` and
        ``light_map`` are [N, H, W] indices; returns float32 [N, H, W, 3]."""
        v = np.asarray(view_map, np.int64)
        l = np.asarray(light_map, np.int64)
        if v.shape != l.shape or v.ndim != 3 or v.shape[1:] != (self.height, self.width):
            raise ValueError(f"{self.path}: per-texel view/light maps must both be "
                             f"[N, {self.height}, {self.width}], got {v.shape} and {l.shape}")
        self._indices(v, l)                                   # range check
        lv = (v * self.num_lights + l).reshape(len(v), -1)
        out = self._decode(self._raw(lv)).reshape(*v.shape, 3)
        if not self.cosine_flag:
            out = out * np.maximum(self.lights[l, 2], 0.0)[..., None]
        return (out * np.float32(scale)).astype(np.float32, copy=False)

    def __repr__(self) -> str:
        return (f"UBOBTF({os.path.basename(self.path)!r}, {self.signature}, "
                f"{self.num_views} views x {self.num_lights} lights, {self.width} x "
                f"{self.height} texels, colour model {self.color_model}, "
                f"cosine_flag={self.cosine_flag})")


def read_btf(path, *, angle_unit: str = "rad") -> UBOBTF:
    """Open a factorised UBO ``.btf`` file (memory-mapped; factors are not copied)."""
    return UBOBTF(path, angle_unit=angle_unit)
