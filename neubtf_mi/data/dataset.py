"""The neubtf BTF dataset format: a directory of ``.npy`` arrays plus ``meta.json``.

Readable with numpy alone (no Mitsuba, no pickle). See ``docs/dataset_format.md``.

Format ``neubtf-dataset`` version 2; a dataset of any other version is refused with
an error naming its ``meta.json``, its version and this one. Layout of a dataset
directory::

    meta.json       format name/version, directions, resolution, producer, effects,
                    convention, split
    rgb.npy         [N, H, W, 3] float16 or float32, linear RGB radiance (>= 0, finite)
    wi.npy          "directions": "per image": [N, 3] float32, unit light direction,
                    local frame, z up (z >= 0); "per texel": [N, H, W, 3] float16 or
                    float32, one direction per texel
    wo.npy          the same for the view direction (same shape as wi.npy)
    lod.npy         [N] float32, level of detail k >= 0 (footprint 2^k finest texels)

Per image, each image has one (wi, wo) pair. Per texel, every texel has its own, as
NeuMIP's data has; the test split is then made of *fixed-pair* images (every texel the
same pair), so held-out PSNR means what it means per image, and models trained on
either kind can be scored on the same images.

Radiometric convention: ``rgb[n]`` is the radiance leaving towards ``wo[n]`` when the
patch is lit by a distant light from ``wi[n]`` of unit irradiance on a plane
perpendicular to ``wi[n]`` (so it includes cos(theta_i), shadowing and
interreflections; a flat Lambertian patch of albedo a gives a cos(theta_i) / pi).
"""

from __future__ import annotations

import json
import os
import shutil
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..atomic import replace_dir, temp_dir

FORMAT_NAME = "neubtf-dataset"
#: The one version read and written.
FORMAT_VERSION = 2
#: ``meta["directions"]`` (required): how ``wi.npy``/``wo.npy`` are laid out.
PER_IMAGE, PER_TEXEL = "per image", "per texel"

#: The arrays of a dataset, their file names and (for the direction arrays) dtypes.
ARRAYS = ("rgb", "wi", "wo", "lod")
RGB_DTYPES = ("float16", "float32")
#: Per-texel directions may be float16 (what the writer uses: half the disk of float32,
#: |error| <= 2.5e-4 per component, about 0.03 degrees); per-image ones are float32.
TEXEL_DIR_DTYPES = ("float16", "float32")
TEXEL_DIR_DTYPE = "float16"

#: Tolerance on |wi| = |wo| = 1.
UNIT_TOLERANCE = 1e-3

RADIOMETRY = {
    "quantity": "radiance towards wo",
    "illumination": "distant light from wi, unit irradiance on a plane perpendicular to wi",
    "includes_cos_theta_i": True,
    "includes": ["cos(theta_i) foreshortening", "masking", "shadowing", "interreflections"],
    "flat_lambertian": "albedo * cos(theta_i) / pi",
    "color": "linear RGB (Rec. 709 / sRGB primaries), not gamma-encoded",
}

FRAME = {
    "wi": "light direction, unit, pointing away from the surface",
    "wo": "view direction, unit, pointing away from the surface",
    "axes": "local patch frame: +x = +u, +y = +v, +z = surface normal of the reference plane",
    "texel": "rgb[n, y, x] covers uv in [x/W, (x+1)/W) x [y/H, (y+1)/H); row index = v",
    "reference_plane": "z = 0 is the texel grid; parallax is measured against it",
    "lod": "lod k = footprint of 2^k x 2^k finest texels centred on each texel centre; "
           "every level is stored at the full H x W resolution",
    "tiling": "the patch is periodic in u and v (period 1)",
}


def max_levels(resolution: int) -> int:
    """Levels from ``resolution`` down to a 1 × 1 texel."""
    return int(resolution).bit_length()


class DatasetError(ValueError):
    """A dataset is malformed; the message names the offending file and the problem."""


# ----------------------------------------------------------------------------- reading

@dataclass
class BTFDataset:
    """A loaded (memory-mapped) dataset. Arrays are read-only views of the files."""

    path: Path
    meta: dict
    rgb: np.ndarray
    wi: np.ndarray
    wo: np.ndarray
    lod: np.ndarray
    train_indices: np.ndarray = field(repr=False)
    test_indices: np.ndarray = field(repr=False)

    @property
    def resolution(self) -> tuple[int, int]:
        return int(self.rgb.shape[1]), int(self.rgb.shape[2])

    @property
    def effects(self) -> dict:
        return dict(self.meta.get("effects", {}))

    @property
    def lods(self) -> list[float]:
        return sorted(set(float(x) for x in np.unique(self.lod)))

    def __len__(self) -> int:
        return int(self.rgb.shape[0])

    @property
    def per_texel(self) -> bool:
        """True when every texel has its own (wi, wo) (``wi`` is [N, H, W, 3])."""
        return self.wi.ndim == 4

    def directions(self, images, texels=None) -> tuple[np.ndarray, np.ndarray]:
        """``(wi, wo)`` [k, 3] of ``images`` (per image) or of the texel-image pairs
        ``(images[i], texels[i])`` (flat texel id ``y * W + x``), whatever the layout.
        Per texel, ``texels`` is required."""
        images = np.asarray(images, np.int64)
        if not self.per_texel:
            return self.wi[images], self.wo[images]
        if texels is None:
            raise ValueError(f"{self.path}: directions are per texel; name the texels")
        y, x = np.divmod(np.asarray(texels, np.int64), self.resolution[1])
        return (np.asarray(self.wi[images, y, x], np.float32),
                np.asarray(self.wo[images, y, x], np.float32))

    def pair_images(self) -> np.ndarray:
        """Indices of the images that hold one (wi, wo) pair: all images of a per-image
        dataset; the test split of a per-texel one (checked when it is loaded)."""
        return np.arange(len(self)) if not self.per_texel else np.sort(self.test_indices)

    def image_pair(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        """The one ``(wi, wo)`` of image ``n`` (an error if its texels differ)."""
        if not self.per_texel:
            return self.wi[n], self.wo[n]
        wi, wo = self.wi[n, 0, 0], self.wo[n, 0, 0]
        if not (np.all(self.wi[n] == wi) and np.all(self.wo[n] == wo)):
            raise DatasetError(f"{self.path / 'wi.npy'}: image {n} has one pair per texel, "
                               "not one pair")
        return np.asarray(wi, np.float32), np.asarray(wo, np.float32)

    def __repr__(self) -> str:
        h, w = self.resolution
        return (f"BTFDataset({str(self.path)!r}, {len(self)} images of {h}x{w}, "
                f"{len(self.train_indices)} train / {len(self.test_indices)} test, "
                f"effects={self.effects})")


def _fail(file: Path, what: str) -> None:
    raise DatasetError(f"{file}: {what}")


def _load_array(path: Path, name: str) -> np.ndarray:
    file = path / f"{name}.npy"
    if not file.is_file():
        _fail(file, "missing (a dataset needs rgb.npy, wi.npy, wo.npy, lod.npy and meta.json)")
    try:
        return np.load(file, mmap_mode="r", allow_pickle=False)
    except (ValueError, OSError) as exc:
        _fail(file, f"not a readable .npy array without pickle ({exc})")


def _check_directions(file: Path, v: np.ndarray, shape: tuple, label: str,
                      chunk: int = 1 << 22) -> None:
    """``v`` has ``shape`` (``(n, 3)`` or ``(n, H, W, 3)``), finite unit vectors, z >= 0.
    Checked ``chunk`` directions at a time (per-texel arrays are memory-mapped)."""
    if v.shape != tuple(shape):
        what = "one direction per image" if len(shape) == 2 else "one direction per texel"
        _fail(file, f"shape {v.shape}, expected {tuple(shape)} ({label}: {what})")
    flat = v.reshape(-1, 3)
    for start in range(0, len(flat), chunk):
        block = np.asarray(flat[start:start + chunk], dtype=np.float64)
        if not np.isfinite(block).all():
            _fail(file, f"contains non-finite values ({label})")
        norm = np.linalg.norm(block, axis=1)
        bad = np.abs(norm - 1) > UNIT_TOLERANCE
        where = lambda i: np.unravel_index(start + i, v.shape[:-1])   # noqa: E731
        if bad.any():
            i = int(np.argmax(bad))
            _fail(file, f"{label}{list(map(int, where(i)))} has length {norm[i]:.6f}; "
                        f"directions must be unit vectors (tolerance {UNIT_TOLERANCE})")
        below = block[:, 2] < -UNIT_TOLERANCE
        if below.any():
            i = int(np.argmax(below))
            _fail(file, f"{label}{list(map(int, where(i)))} = {block[i].tolist()} points "
                        "below the surface (z < 0); directions point away from the surface, "
                        "local frame z up")


def _check_rgb_values(file: Path, rgb: np.ndarray, chunk_bytes: int = 64 << 20) -> None:
    """Finite and non-negative, checked a chunk of images at a time."""
    per_image = max(1, int(np.prod(rgb.shape[1:])) * rgb.dtype.itemsize)
    step = max(1, chunk_bytes // per_image)
    for start in range(0, rgb.shape[0], step):
        block = np.asarray(rgb[start:start + step])
        if not np.isfinite(block).all():
            i = start + int(np.argmax(~np.isfinite(block).reshape(len(block), -1).all(1)))
            _fail(file, f"image {i} contains NaN or infinite values")
        if (block < 0).any():
            i = start + int(np.argmax((block < 0).reshape(len(block), -1).any(1)))
            _fail(file, f"image {i} contains negative radiance")


def _split_indices(meta_file: Path, meta: dict, n: int) -> tuple[np.ndarray, np.ndarray]:
    split = meta.get("split")
    if not isinstance(split, dict) or "train" not in split or "test" not in split:
        _fail(meta_file, 'needs "split": {"train": [...], "test": [...]} (image indices)')
    out = []
    for side in ("train", "test"):
        try:
            idx = np.asarray(split[side], dtype=np.int64).reshape(-1)
        except (TypeError, ValueError):
            _fail(meta_file, f'split["{side}"] must be a list of integer image indices')
        if idx.size and (idx.min() < 0 or idx.max() >= n):
            _fail(meta_file, f'split["{side}"] has indices outside [0, {n}) ')
        if np.unique(idx).size != idx.size:
            _fail(meta_file, f'split["{side}"] lists an image twice')
        out.append(idx)
    if np.intersect1d(out[0], out[1]).size:
        _fail(meta_file, "split: train and test share images (they must be disjoint)")
    return out[0], out[1]


def read_meta(path: str | os.PathLike) -> dict:
    """Parse and check ``meta.json`` (format name and version) of a dataset directory."""
    path = Path(path)
    meta_file = path / "meta.json"
    if not path.is_dir():
        raise DatasetError(f"{path}: not a dataset directory (it does not exist or is a file)")
    if not meta_file.is_file():
        _fail(meta_file, "missing; this directory is not a neubtf dataset")
    try:
        meta = json.loads(meta_file.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        _fail(meta_file, f"not valid JSON ({exc})")
    if not isinstance(meta, dict):
        _fail(meta_file, "must hold a JSON object")
    if meta.get("format") != FORMAT_NAME:
        _fail(meta_file, f'"format" is {meta.get("format")!r}, expected {FORMAT_NAME!r}')
    if meta.get("version") != FORMAT_VERSION:
        _fail(meta_file, f'{FORMAT_NAME} "version" {meta.get("version")!r} is not supported; '
                         f"this reader reads version {FORMAT_VERSION} only")
    if meta.get("directions") not in (PER_IMAGE, PER_TEXEL):
        _fail(meta_file, f'"directions" is {meta.get("directions")!r}; expected '
                         f'"{PER_IMAGE}" or "{PER_TEXEL}"')
    return meta


def _check_fixed_pairs(path: Path, wi: np.ndarray, wo: np.ndarray, test: np.ndarray) -> None:
    """A per-texel dataset's test images must each hold one pair (held-out PSNR
    compares like with like across datasets)."""
    for n in test:
        for name, v in (("wi", wi), ("wo", wo)):
            img = np.asarray(v[n]).reshape(-1, 3)
            if not (img == img[0]).all():
                _fail(path / f"{name}.npy", f"test image {int(n)} has one direction per "
                      "texel; the test split of a per-texel dataset must hold fixed-pair "
                      "images (all texels the same (wi, wo))")


def load_dataset(path: str | os.PathLike, *, check_values: bool = True) -> BTFDataset:
    """Open a dataset directory (memory-mapped) and validate it.

    Raises :class:`DatasetError` naming the file and the problem. ``check_values=False``
    skips the (chunked) scan of ``rgb.npy`` for NaN/negative values.
    """
    path = Path(path)
    meta = read_meta(path)
    meta_file = path / "meta.json"
    rgb, wi, wo, lod = (_load_array(path, name) for name in ARRAYS)

    rgb_file = path / "rgb.npy"
    if rgb.ndim != 4 or rgb.shape[3] != 3:
        _fail(rgb_file, f"shape {rgb.shape}, expected [N, H, W, 3]")
    if rgb.dtype.name not in RGB_DTYPES:
        _fail(rgb_file, f"dtype {rgb.dtype}, expected one of {RGB_DTYPES}")
    n, h, w = rgb.shape[:3]
    res = meta.get("resolution")
    if res is not None and list(res) != [h, w]:
        _fail(meta_file, f'"resolution" {res} does not match rgb.npy images of {h}x{w}')
    dir_shape = (n, 3) if meta["directions"] == PER_IMAGE else (n, h, w, 3)
    for name, v in (("wi", wi), ("wo", wo)):
        _check_directions(path / f"{name}.npy", v, dir_shape, name)
        if len(dir_shape) == 4 and v.dtype.name not in TEXEL_DIR_DTYPES:
            _fail(path / f"{name}.npy", f"dtype {v.dtype}, expected one of {TEXEL_DIR_DTYPES}")
    lod_file = path / "lod.npy"
    if lod.shape != (n,):
        _fail(lod_file, f"shape {lod.shape}, expected ({n},) (one level per image)")
    lod_f = np.asarray(lod, dtype=np.float64)
    if not np.isfinite(lod_f).all() or (lod_f < 0).any():
        _fail(lod_file, "levels of detail must be finite and >= 0")
    if check_values:
        _check_rgb_values(rgb_file, rgb)
    train, test = _split_indices(meta_file, meta, n)
    if len(dir_shape) == 4:
        _check_fixed_pairs(path, wi, wo, test)
    if len(dir_shape) == 2:         # small: float32 in memory; per texel: memmaps, as stored
        wi, wo = np.asarray(wi, dtype=np.float32), np.asarray(wo, dtype=np.float32)
    return BTFDataset(path=path, meta=meta, rgb=rgb, wi=wi, wo=wo,
                      lod=np.asarray(lod, dtype=np.float32),
                      train_indices=train, test_indices=test)


# ----------------------------------------------------------------------------- writing

def split_by_pair(wi: np.ndarray, wo: np.ndarray, test_fraction: float = 0.1,
                  seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Hold out whole direction pairs: every image of one (wi, wo) pair (all its levels)
    lands on the same side. Returns (train, test) image indices, sorted."""
    if not 0 <= test_fraction < 1:
        raise ValueError(f"test_fraction must be in [0, 1), got {test_fraction}")
    key = np.round(np.concatenate([wi, wo], axis=1).astype(np.float64), 5)
    pairs, inverse = np.unique(key, axis=0, return_inverse=True)
    inverse = inverse.reshape(-1)
    n_pairs = len(pairs)
    n_test = int(round(test_fraction * n_pairs))
    if test_fraction > 0 and n_pairs > 1:
        n_test = min(max(n_test, 1), n_pairs - 1)
    rng = np.random.default_rng(seed)
    test_pairs = np.zeros(n_pairs, dtype=bool)
    test_pairs[rng.permutation(n_pairs)[:n_test]] = True
    is_test = test_pairs[inverse]
    return np.flatnonzero(~is_test), np.flatnonzero(is_test)


def _is_dataset_dir(path: Path) -> bool:
    try:
        return json.loads((path / "meta.json").read_text()).get("format") == FORMAT_NAME
    except (OSError, ValueError, AttributeError):
        return False


def _check_target(path: Path, overwrite: bool) -> None:
    if not path.exists():
        return
    if path.is_dir() and not any(path.iterdir()):
        return
    if not overwrite:
        raise FileExistsError(f"{path}: already exists; pass overwrite=True (--overwrite) "
                              "to replace it")
    if not _is_dataset_dir(path):
        raise FileExistsError(f"{path}: exists and is not a neubtf dataset; refusing to "
                              "replace it even with overwrite")


class DatasetWriter:
    """Write a dataset chunk by chunk (for datasets larger than memory).

    Arrays are ``np.lib.format.open_memmap`` files in a temporary sibling directory
    ``<path>.tmp-XXXX``; :meth:`close` computes the split, writes ``meta.json`` and
    moves the directory into place (:func:`~neubtf_mi.atomic.replace_dir`), so a
    dataset is either complete or absent, and one it replaces stays whole until the
    new one is. Use as a context manager: an exception (Ctrl-C included)
    discards the temporary directory.

    ``per_texel=True`` writes one direction per texel (``wi``/``wo`` chunks of
    [k, H, W, 3]); its held-out images must be fixed-pair images, named by
    ``test_images`` (image indices), since pairs cannot be grouped as in
    :func:`split_by_pair`.
    """

    def __init__(self, path: str | os.PathLike, n_images: int, height: int, width: int,
                 dtype: str | np.dtype = "float16", meta: dict | None = None, *,
                 test_fraction: float = 0.1, seed: int = 0, overwrite: bool = False,
                 per_texel: bool = False, test_images=None):
        self.path = Path(path)
        self.dtype = np.dtype(dtype)
        if self.dtype.name not in RGB_DTYPES:
            raise ValueError(f"rgb dtype must be one of {RGB_DTYPES}, got {self.dtype}")
        if n_images < 1 or height < 1 or width < 1:
            raise ValueError(f"bad dataset shape: {n_images} images of {height}x{width}")
        if not 0 <= test_fraction < 1:
            raise ValueError(f"test_fraction must be in [0, 1), got {test_fraction}")
        if per_texel and test_images is None:
            raise ValueError(f"{self.path}: a per-texel dataset needs test_images (the "
                             "indices of its fixed-pair held-out images)")
        _check_target(self.path, overwrite)
        self.overwrite = overwrite
        self.meta = dict(meta or {})
        self.test_fraction, self.seed = test_fraction, seed
        self.n, self.height, self.width = int(n_images), int(height), int(width)
        self.per_texel = bool(per_texel)
        self.test_images = None if test_images is None else np.asarray(test_images, np.int64)
        self.dir_shape = (height, width, 3) if self.per_texel else (3,)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.tmp = temp_dir(self.path)
        mm = np.lib.format.open_memmap
        self.rgb = mm(self.tmp / "rgb.npy", "w+", self.dtype, (self.n, height, width, 3))
        dir_dtype = TEXEL_DIR_DTYPE if self.per_texel else np.float32
        self.wi = mm(self.tmp / "wi.npy", "w+", dir_dtype, (self.n, *self.dir_shape))
        self.wo = mm(self.tmp / "wo.npy", "w+", dir_dtype, (self.n, *self.dir_shape))
        self.lod = mm(self.tmp / "lod.npy", "w+", np.float32, (self.n,))
        self.written = np.zeros(self.n, dtype=bool)

    def write(self, start: int, rgb, wi, wo, lod) -> None:
        """Store images ``start .. start+len(rgb)-1`` with their directions and levels
        (``wi``/``wo`` [k, 3]; per texel [k, H, W, 3], or [k, 3] for fixed-pair images)."""
        rgb = np.asarray(rgb)
        k = rgb.shape[0]
        if rgb.shape[1:] != (self.height, self.width, 3):
            raise ValueError(f"rgb chunk has shape {rgb.shape}, expected "
                             f"[k, {self.height}, {self.width}, 3]")
        if start < 0 or start + k > self.n:
            raise ValueError(f"images {start}..{start + k - 1} outside [0, {self.n})")
        dirs = []
        for name, v in (("wi", wi), ("wo", wo)):
            v = np.asarray(v, self.wi.dtype)
            if self.per_texel and v.shape == (k, 3):          # a fixed-pair image
                v = np.broadcast_to(v[:, None, None, :], (k, *self.dir_shape))
            _check_directions(self.path / f"{name}.npy", v, (k, *self.dir_shape), name)
            dirs.append(v)
        lod = np.broadcast_to(np.asarray(lod, np.float32), (k,))
        if not (np.isfinite(lod).all() and (lod >= 0).all()):
            raise DatasetError(f"{self.path / 'lod.npy'}: levels must be finite and >= 0")
        data = rgb.astype(self.dtype)
        if not np.isfinite(data).all():
            raise ValueError(f"rgb chunk at image {start} has non-finite values "
                             f"(after conversion to {self.dtype})")
        self.rgb[start:start + k] = data
        self.wi[start:start + k], self.wo[start:start + k] = dirs
        self.lod[start:start + k] = lod
        self.written[start:start + k] = True

    def _split(self) -> tuple[np.ndarray, np.ndarray, str]:
        if self.test_images is None:
            train, test = split_by_pair(np.asarray(self.wi), np.asarray(self.wo),
                                        self.test_fraction, self.seed)
            return train, test, "direction pair"
        test = np.unique(self.test_images)
        if test.size and (test.min() < 0 or test.max() >= self.n):
            raise ValueError(f"{self.path}: test_images outside [0, {self.n})")
        return np.setdiff1d(np.arange(self.n), test), test, "fixed-pair images"

    def close(self) -> Path:
        """Finish: check everything was written, write meta.json, move into place."""
        if not self.written.all():
            missing = int(np.argmin(self.written))
            self.abort()
            raise ValueError(f"{self.path}: image {missing} was never written")
        for arr in (self.rgb, self.wi, self.wo, self.lod):
            arr.flush()
        train, test, by = self._split()
        if self.per_texel:
            _check_fixed_pairs(self.path, self.wi, self.wo, test)
        meta = {"format": FORMAT_NAME, "version": FORMAT_VERSION,
                "directions": PER_TEXEL if self.per_texel else PER_IMAGE,
                "resolution": [self.height, self.width], "n_images": self.n,
                "rgb_dtype": self.dtype.name, "lods": sorted(set(float(x) for x in self.lod))}
        for key, value in self.meta.items():
            meta.setdefault(key, value)
        meta.setdefault("radiometry", RADIOMETRY)
        meta.setdefault("frame", FRAME)
        meta.setdefault("effects", {})
        meta["split"] = {"train": train.tolist(), "test": test.tolist(),
                         "by": by, "test_fraction": self.test_fraction, "seed": self.seed}
        del self.rgb, self.wi, self.wo, self.lod
        (self.tmp / "meta.json").write_text(json.dumps(meta, indent=1))
        _check_target(self.path, self.overwrite)       # re-check: someone may have raced us
        replace_dir(self.tmp, self.path)
        return self.path

    def abort(self) -> None:
        """Discard the temporary directory."""
        for name in ARRAYS:
            self.__dict__.pop(name, None)
        shutil.rmtree(self.tmp, ignore_errors=True)

    def __enter__(self) -> "DatasetWriter":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is not None and self.tmp.exists():
            self.abort()


def write_dataset(path: str | os.PathLike, rgb, wi, wo, lod, *, meta: dict,
                  test_fraction: float = 0.1, seed: int = 0, overwrite: bool = False) -> Path:
    """Write a whole dataset held in memory (atomically; see :class:`DatasetWriter`)."""
    rgb = np.asarray(rgb)
    if rgb.ndim != 4 or rgb.shape[3] != 3:
        raise ValueError(f"rgb must have shape [N, H, W, 3], got {rgb.shape}")
    dtype = rgb.dtype if rgb.dtype.name in RGB_DTYPES else np.float32
    n, h, w = rgb.shape[:3]
    with DatasetWriter(path, n, h, w, dtype, meta, test_fraction=test_fraction, seed=seed,
                       overwrite=overwrite) as writer:
        writer.write(0, rgb, wi, wo, lod)
        return writer.close()


def dataset_nbytes(n_images: int, height: int, width: int, dtype: str = "float16") -> int:
    """Size on disk of the arrays (without meta.json): npy headers are 128 bytes each."""
    item = np.dtype(dtype).itemsize
    return (4 * 128 + n_images * height * width * 3 * item
            + 2 * n_images * 3 * 4 + n_images * 4)
