"""Tabulated BTFs: a full-table dataset, its truncated factorisation, and the table file.

numpy only. A **full table** is a dataset of one level of detail, one (light, view)
pair per image, whose pairs are every pair of a direction set: ``L`` lights times
``V`` views, each exactly once (``neubtf generate --distribution ubo2003 --directions
6561 --test-fraction 0``; ``neubtf convert-ubo`` with all pairs). Train and test
images together make the table. :func:`full_table` reads one and refuses anything
else in one line saying what is missing.

The table holds ``rho = B / cos(theta_light)`` (the ABRDF, what Bonn's ``btflib``
decodes; ``B`` is the dataset's value, docs/radiometry.md), so that the renderer
needs no division: ``eval = rho * cos(theta_wo)`` in either transport mode.

**Factorisation** (:func:`factorise`), DFMF-style as UBO2014 distributes its
materials: the RGB values are decorrelated into YUV (``btflib``'s colour model 1,
the inverse of :data:`~neubtf_mi.data.ubo2014.YUV_TO_RGB`), and each of the three
channels, a matrix ``M_c`` of ``L * V`` direction pairs by ``H * W`` texels, is cut
to its ``k`` leading singular components (an SVD, through the eigenvectors of the
smaller Gram matrix): ``M_c ~= A_c T_c^T`` with ``A_c`` [L*V, k] the angular
coefficients (singular values included) and ``T_c`` [H*W, k] orthonormal
eigen-textures. ``energy`` is the fraction of each channel's squared Frobenius norm
kept, ``sum of the k largest sigma^2 / sum of all``. ``k`` goes up to the rank bound
``min(L * V, H * W)``; at it the factorisation reproduces the table to float noise.

**The table file** (``.npz``, no pickle; :func:`save` / :func:`load`), read by the
``btftable`` BSDF (:mod:`neubtf_mi.render.btftable`):

* ``header``: JSON (uint8): ``format`` ``"neubtf-btftable"``, ``version`` 1, ``kind``
  (``"full"`` or ``"factorised"``), ``resolution`` ``[H, W]``, ``lights``/``views``
  counts, ``k``, ``energy``, ``colour``, ``value``, ``info`` (provenance);
* ``lights`` [L, 3], ``views`` [V, 3] float32 unit vectors (z up); both must be rings
  (:mod:`neubtf_mi.data.direction_rings`);
* full: ``rho`` [L * V, H * W, 3] float32 linear RGB, row ``l * V + v``, texel
  ``y * W + x``;
* factorised: ``angular`` [L * V, k, 3] and ``spatial`` [H * W, k, 3] float32, the
  last axis the Y, U, V channels: ``yuv[lv, xy] = sum_k angular[lv, k] *
  spatial[xy, k]``, ``rgb = YUV_TO_RGB @ yuv``.

Storage (:func:`nbytes`): the file's bytes, and the bytes of the arrays the
renderer holds in memory (float32, the direction sets included).
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..atomic import atomic_savez, read_format_npz, read_npz
from .direction_rings import RingError, direction_rings
from .ubo2014 import YUV_TO_RGB

FORMAT_NAME = "neubtf-btftable"
FORMAT_VERSION = 1
KINDS = ("full", "factorised")
RGB_TO_YUV = np.linalg.inv(YUV_TO_RGB)
COLOUR = "YUV (btflib colour model 1): rgb = YUV_TO_RGB @ yuv"
VALUE = "rho = B / cos(theta_light), linear RGB (B: docs/radiometry.md)"

#: Two directions closer than this (per component) are the same table direction.
SAME_DIRECTION = 1e-4
#: Images read at once when a table is gathered from a dataset.
CHUNK_IMAGES = 256


class TableError(ValueError):
    """A dataset that is not a full table, or an unreadable table file; the message
    names the file and what is missing."""


@dataclass
class Table:
    """A tabulated BTF: ``lights`` [L, 3], ``views`` [V, 3] and either the full
    ``rho`` [L*V, H*W, 3] or the factors ``angular`` [L*V, k, 3] and ``spatial``
    [H*W, k, 3] (module doc)."""
    lights: np.ndarray
    views: np.ndarray
    resolution: tuple[int, int]
    rho: np.ndarray | None = None
    angular: np.ndarray | None = None
    spatial: np.ndarray | None = None
    energy: dict | None = None      # kept share per channel "Y", "U", "V" and "all"
    info: dict = field(default_factory=dict)
    _eigen: dict = field(default_factory=dict, repr=False, compare=False)

    @property
    def kind(self) -> str:
        return "full" if self.rho is not None else "factorised"

    @property
    def k(self) -> int | None:
        return None if self.angular is None else int(self.angular.shape[1])

    @property
    def rank_bound(self) -> int:
        h, w = self.resolution
        return min(len(self.lights) * len(self.views), h * w)

    def arrays(self) -> dict[str, np.ndarray]:
        """The arrays the renderer reads (float32)."""
        out = {"lights": self.lights, "views": self.views}
        if self.rho is not None:
            out["rho"] = self.rho
        else:
            out["angular"], out["spatial"] = self.angular, self.spatial
        return {k: np.ascontiguousarray(v, np.float32) for k, v in out.items()}

    def memory_bytes(self) -> int:
        """Bytes of the arrays the renderer holds in memory (float32)."""
        return int(sum(a.nbytes for a in self.arrays().values()))

    def rgb(self, lv=None) -> np.ndarray:
        """``rho`` in linear RGB [n, H*W, 3] of the table rows ``lv`` (all if None);
        a factorised table is expanded (YUV -> RGB, not clipped)."""
        rows = slice(None) if lv is None else np.asarray(lv, np.int64)
        if self.rho is not None:
            return np.asarray(self.rho[rows], np.float32)
        a = np.asarray(self.angular[rows], np.float64)           # [n, k, 3]
        yuv = np.einsum("nkc,xkc->nxc", a, np.asarray(self.spatial, np.float64))
        return (yuv @ YUV_TO_RGB.T).astype(np.float32)


# ----------------------------------------------------------------------------- from data

def _direction_set(v: np.ndarray, what: str, path) -> tuple[np.ndarray, np.ndarray]:
    """(distinct directions [D, 3], index of each input row into them)."""
    key = np.round(np.asarray(v, np.float64) / SAME_DIRECTION).astype(np.int64)
    _, first, inverse = np.unique(key, axis=0, return_index=True, return_inverse=True)
    return np.asarray(v[first], np.float32), inverse.reshape(-1)


def full_table(path, *, info: dict | None = None) -> Table:
    """The full table of the dataset at ``path`` (module doc); :class:`TableError`
    saying what is missing for any other dataset."""
    from .dataset import load_dataset
    ds = load_dataset(path)
    where = f"{ds.path}: not a full table"
    if ds.per_texel:
        raise TableError(f"{where}: its training images have one (light, view) pair per texel; "
                         "a table holds one pair per image")
    if len(ds.lods) != 1:
        raise TableError(f"{where}: it has {len(ds.lods)} levels of detail "
                         f"({', '.join(f'{x:g}' for x in ds.lods)}); a table has one "
                         "(generate with --lods 1)")
    lights, li = _direction_set(np.asarray(ds.wi), "light", ds.path)
    views, vi = _direction_set(np.asarray(ds.wo), "view", ds.path)
    L, V = len(lights), len(views)
    pair = li * V + vi
    counts = np.bincount(pair, minlength=L * V)
    if np.any(counts > 1):
        raise TableError(f"{where}: {int(np.sum(counts > 1))} (light, view) pairs appear in "
                         "more than one image")
    if np.any(counts == 0):
        raise TableError(
            f"{where}: it holds {len(ds)} of the {L * V} pairs of its {L} lights x {V} views "
            f"({L * V - len(ds)} missing; generate with --distribution ubo2003 --directions "
            "6561 --test-fraction 0, or convert-ubo with every pair)")
    if np.any(lights[:, 2] <= 0):
        raise TableError(f"{where}: a light direction at or below the horizon "
                         "(rho = B / cos(theta_light) is undefined there)")
    for name, dirs in (("light", lights), ("view", views)):
        try:
            direction_rings(dirs, f"{ds.path}: its {name} directions")
        except RingError as exc:
            raise TableError(str(exc)) from None
    h, w = ds.resolution
    rho = np.empty((L * V, h * w, 3), np.float32)
    for s in range(0, len(ds), CHUNK_IMAGES):
        rgb = np.asarray(ds.rgb[s:s + CHUNK_IMAGES], np.float32).reshape(-1, h * w, 3)
        cos = lights[li[s:s + CHUNK_IMAGES], 2].astype(np.float32)
        rho[pair[s:s + CHUNK_IMAGES]] = rgb / cos[:, None, None]
    record = {"dataset": ds.path.name, "material": ds.meta.get("material"),
              "producer": ds.meta.get("producer") or ds.meta.get("source")}
    return Table(lights, views, (h, w), rho=rho, info={**record, **(info or {})})


# ----------------------------------------------------------------------------- factorising

def _gram_eigen(table: Table, c: int, m: np.ndarray):
    """Eigenvalues (ascending) and eigenvectors of channel ``c``'s smaller Gram
    matrix, kept on ``table`` so that several ``k`` of one table cost one eigh."""
    if c not in table._eigen:
        gram = m.T @ m if m.shape[1] <= m.shape[0] else m @ m.T
        table._eigen[c] = np.linalg.eigh(gram)
    return table._eigen[c]


def factorise(table: Table, k: int) -> Table:
    """The ``k``-component DFMF of a full table (module doc), with ``energy`` kept
    per channel (``"Y"``, ``"U"``, ``"V"``) and of the three (``"all"``). ``k`` from 1
    to :attr:`Table.rank_bound`."""
    if table.rho is None:
        raise TableError("factorise: the table is already factorised")
    bound = table.rank_bound
    if not isinstance(k, (int, np.integer)) or not 1 <= k <= bound:
        raise TableError(f"-k {k}: the table's rank is at most {bound} (min of "
                         f"{len(table.lights) * len(table.views)} direction pairs and "
                         f"{table.resolution[0] * table.resolution[1]} texels); k must be "
                         f"in 1..{bound}")
    n_lv, n_xy = table.rho.shape[:2]
    angular = np.empty((n_lv, k, 3), np.float32)
    spatial = np.empty((n_xy, k, 3), np.float32)
    kept, totals = [], []
    for c in range(3):
        m = (table.rho @ RGB_TO_YUV[c].astype(np.float32)).astype(np.float64)  # [LV, HW]
        vals, vecs = _gram_eigen(table, c, m)
        if n_xy <= n_lv:                                             # texel side
            t = vecs[:, ::-1][:, :k]
            a = m @ t
        else:                                                        # direction side
            u = vecs[:, ::-1][:, :k]
            t = m.T @ u
            norms = np.linalg.norm(t, axis=0)
            keep = norms > 0
            t[:, keep] /= norms[keep]
            a = u * np.where(keep, norms, 0.0)
        vals = np.clip(vals[::-1], 0.0, None)
        kept.append(float(vals[:k].sum()))
        totals.append(float(vals.sum()))
        angular[:, :, c], spatial[:, :, c] = a, t

    def share(a, b):
        return min(a / b, 1.0) if b > 0 else 1.0
    energy = {name: share(a, b) for name, a, b in zip("YUV", kept, totals)}
    energy["all"] = share(sum(kept), sum(totals))
    return Table(table.lights, table.views, table.resolution, angular=angular,
                 spatial=spatial, energy=energy, info=dict(table.info))


# ----------------------------------------------------------------------------- the file

def save(table: Table, path) -> Path:
    """Write ``table`` to ``path`` (``.npz``) atomically."""
    header = {"format": FORMAT_NAME, "version": FORMAT_VERSION, "kind": table.kind,
              "resolution": list(table.resolution), "lights": len(table.lights),
              "views": len(table.views), "k": table.k, "energy": table.energy,
              "colour": COLOUR if table.kind == "factorised" else "linear RGB",
              "value": VALUE, "info": table.info}
    arrays = table.arrays()
    arrays["header"] = np.frombuffer(json.dumps(header, indent=1).encode(), np.uint8)
    return atomic_savez(path, arrays)


def _shape_error(path, name, shape, want) -> None:
    raise TableError(f"{path}: '{name}' has shape {tuple(shape)}, expected {tuple(want)} "
                     "(a truncated or inconsistent table file)")


def load(path) -> Table:
    """Read and check a table file; :class:`TableError` naming the file otherwise."""
    path = Path(path)
    header, arrays = read_format_npz(path, TableError, FORMAT_NAME, FORMAT_VERSION,
                                     "table file", "neubtf factorise")
    kind = header.get("kind")
    if kind not in KINDS:
        raise TableError(f"{path}: kind {kind!r} is not one of {KINDS}")
    need = ("lights", "views") + (("rho",) if kind == "full" else ("angular", "spatial"))
    missing = [n for n in need if n not in arrays]
    if missing:
        raise TableError(f"{path}: missing arrays {missing} of a {kind} table")
    try:
        h, w = (int(x) for x in header["resolution"])
    except (KeyError, TypeError, ValueError):
        raise TableError(f"{path}: header 'resolution' is not [H, W]") from None
    lights, views = arrays["lights"], arrays["views"]
    for name, d in (("lights", lights), ("views", views)):
        if d.ndim != 2 or d.shape[1] != 3 or len(d) == 0:
            _shape_error(path, name, d.shape, ("n", 3))
        if not np.all(np.isfinite(d)) or np.any(np.abs(np.linalg.norm(d, axis=1) - 1) > 1e-3) \
                or np.any(d[:, 2] < -1e-3):
            raise TableError(f"{path}: '{name}' are not unit directions above the surface")
    n_lv, n_xy = len(lights) * len(views), h * w
    t = Table(lights.astype(np.float32), views.astype(np.float32), (h, w),
              energy=header.get("energy"), info=header.get("info") or {})
    if kind == "full":
        if arrays["rho"].shape != (n_lv, n_xy, 3):
            _shape_error(path, "rho", arrays["rho"].shape, (n_lv, n_xy, 3))
        t.rho = arrays["rho"].astype(np.float32, copy=False)
        values = [t.rho]
    else:
        a, s = arrays["angular"], arrays["spatial"]
        if a.ndim != 3 or a.shape[0] != n_lv or a.shape[2] != 3 or a.shape[1] < 1:
            _shape_error(path, "angular", a.shape, (n_lv, "k", 3))
        if s.shape != (n_xy, a.shape[1], 3):
            _shape_error(path, "spatial", s.shape, (n_xy, a.shape[1], 3))
        t.angular, t.spatial = a.astype(np.float32, copy=False), s.astype(np.float32, copy=False)
        values = [t.angular, t.spatial]
    if not all(np.all(np.isfinite(v)) for v in values):
        raise TableError(f"{path}: the table holds non-finite values")
    for name, d in (("light", lights), ("view", views)):
        try:
            direction_rings(d, f"{path}: its {name} directions")
        except RingError as exc:
            raise TableError(str(exc)) from None
    return t


def is_table_file(path) -> bool:
    """Whether ``path`` is an ``.npz`` whose header names this format (no checks)."""
    try:
        arrays = read_npz(path)
        return json.loads(arrays["header"].tobytes().decode()).get("format") == FORMAT_NAME
    except Exception:       # noqa: BLE001 - any unreadable file is not a table file
        return False


def nbytes(path) -> dict:
    """``{"file": bytes of the file, "memory": bytes of the arrays the renderer holds}``."""
    table = load(path)
    return {"file": int(os.path.getsize(path)), "memory": table.memory_bytes()}
