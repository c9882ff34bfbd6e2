"""The micro-geometry of a generated patch: its record in meta.json, and its mesh.

One definition, used by the generator (which renders the BTF of it) and by
``neubtf validate`` (which path-traces it with stock Mitsuba to check a trained
material against it). A dataset made by ``neubtf generate`` stores:

``source_height.npy``   ``[H, W]`` float32 height ``h`` in [0, 1] at the dataset's
                        resolution (row = v, column = u; resampled already)
``source_albedo.npy``   ``[H, W, 3]`` float32 linear-RGB albedo
``meta.json["geometry"]`` the record below (:func:`geometry_record`): how those
                        arrays become a surface, its units, period and base BSDF.

The surface: the patch is the unit square in (u, v) (units: the patch width),
periodic with period 1. One vertex per texel centre ``((x + 0.5)/W, (y + 0.5)/H)``
at ``z = height_scale * (h - mean(h))`` (so the reference plane z = 0 is the mean
height); each texel quad ``a=(x,y) b=(x+1,y) c=(x+1,y+1) d=(x,y+1)`` is the two
triangles ``(a, b, c)`` and ``(a, c, d)``, shaded with face normals. The albedo is
looked up per texel (nearest), periodically, at uv = the vertex's (x, y).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

#: Version of the geometry record (meta.json["geometry"]["version"]).
GEOMETRY_VERSION = 1
HEIGHT_FILE = "source_height.npy"
ALBEDO_FILE = "source_albedo.npy"

#: Which parameter of each base BSDF the albedo texture drives.
ALBEDO_PARAMETER = {"diffuse": "reflectance", "roughplastic": "diffuse_reflectance",
                    "roughconductor": "specular_reflectance"}
BSDFS = tuple(ALBEDO_PARAMETER)
#: Marker standing for the albedo texture in the recorded BSDF dictionary.
ALBEDO_MARKER = "<source_albedo.npy: bitmap, raw, nearest, repeat>"


class GeometryError(ValueError):
    """A dataset does not record (all of) the micro-geometry it was rendered from."""


def base_bsdf(bsdf: str, roughness: float) -> dict:
    """The Mitsuba plugin dictionary of the base BSDF, albedo slot = the marker.

    Parameters not named here are Mitsuba's defaults (roughplastic: int_ior
    polypropylene = 1.49, ext_ior air, specular_reflectance 1, nonlinear false);
    the record stores the Mitsuba version that gave them.
    """
    if bsdf not in ALBEDO_PARAMETER:
        raise ValueError(f"bsdf must be one of {BSDFS}, got {bsdf!r}")
    d = {"type": bsdf}
    if bsdf != "diffuse":
        d.update(distribution="ggx", alpha=float(roughness))
    if bsdf == "roughconductor":
        d["material"] = "none"             # a perfect mirror scaled by specular_reflectance
    d[ALBEDO_PARAMETER[bsdf]] = ALBEDO_MARKER
    return d


def albedo_texture(albedo: np.ndarray) -> dict:
    """The albedo as a Mitsuba ``bitmap`` texture: linear (raw), nearest, periodic."""
    import mitsuba as mi
    return {"type": "bitmap", "data": mi.TensorXf(np.ascontiguousarray(albedo, np.float32)),
            "raw": True, "filter_type": "nearest", "wrap_mode": "repeat"}


def bsdf_dict(record_bsdf: dict, albedo: np.ndarray) -> dict:
    """A recorded base BSDF with its albedo marker replaced by the texture."""
    return {k: albedo_texture(albedo) if v == ALBEDO_MARKER else v
            for k, v in record_bsdf.items()}


def surface_z(height: np.ndarray, height_scale: float) -> np.ndarray:
    """``z = height_scale * (h - mean h)``, float64 [H, W]."""
    height = np.asarray(height, np.float64)
    return height_scale * (height - height.mean())


def geometry_record(height: np.ndarray, *, height_scale: float, bsdf: str,
                    roughness: float) -> dict:
    """``meta.json["geometry"]``: everything needed to rebuild the micro-geometry."""
    import mitsuba as mi
    H, W = np.shape(height)
    return {
        "version": GEOMETRY_VERSION,
        "kind": "periodic height field",
        "height": HEIGHT_FILE, "albedo": ALBEDO_FILE, "resolution": [H, W],
        "height_scale": float(height_scale),
        "mean_height": float(np.asarray(height, np.float64).mean()),
        "z": "height_scale * (h - mean_height); reference plane z = 0",
        "units": "patch width: the patch is the unit square in (u, v)",
        "period": [1.0, 1.0],
        "vertices": "one per texel centre ((x + 0.5) / W, (y + 0.5) / H, z[y, x])",
        "triangles": "per texel quad a=(x,y) b=(x+1,y) c=(x+1,y+1) d=(x,y+1): (a,b,c), (a,c,d)",
        "normals": "face",
        "albedo_lookup": "per texel (nearest), periodic, at uv = vertex (x, y); linear RGB",
        "base_bsdf": base_bsdf(bsdf, roughness),
        "mitsuba": mi.__version__,
    }


def mesh_arrays(z: np.ndarray, margin: int, tiles: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Vertices [n, 3] float32 and triangles [m, 3] of ``tiles x tiles`` patches.

    The texel grid covers ``[0, tiles]^2`` and is extended periodically by
    ``margin`` texels on every side (so the covered square has no seam at its
    border); vertex (x, y) takes the height of texel ``(x mod W, y mod H)``.
    """
    H, W = z.shape
    iy = np.arange(-margin, tiles * H + margin + 1)
    ix = np.arange(-margin, tiles * W + margin + 1)
    gx, gy = np.meshgrid((ix + 0.5) / W, (iy + 0.5) / H)
    gz = z[np.ix_(iy % H, ix % W)]
    verts = np.stack([gx, gy, gz], -1).reshape(-1, 3).astype(np.float32)
    return verts, grid_faces(*gx.shape)


def grid_faces(ny: int, nx: int) -> np.ndarray:
    """Triangles [m, 3] uint32 of a row-major ``ny x nx`` vertex grid (x fastest):
    quad a=(x,y) b=(x+1,y) c=(x+1,y+1) d=(x,y+1) -> (a, b, c), (a, c, d), which
    faces +z when x runs along +u and y along +v."""
    idx = np.arange(ny * nx).reshape(ny, nx)
    a, b = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel()
    c, d = idx[1:, 1:].ravel(), idx[1:, :-1].ravel()
    return np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)]).astype(np.uint32)


def make_mesh(name: str, verts: np.ndarray, faces: np.ndarray, uv: np.ndarray | None = None,
              normals: np.ndarray | None = None):
    """A Mitsuba mesh; uv defaults to the vertices' (x, y), normals to face normals."""
    import mitsuba as mi
    # Face normals: shading follows the true (piecewise-planar) geometry. Smoothed
    # vertex normals would light the steep sides of coarse height fields wrongly.
    mesh = mi.Mesh(name, len(verts), len(faces), has_vertex_normals=normals is not None,
                   has_vertex_texcoords=True)
    params = mi.traverse(mesh)
    params["vertex_positions"] = mi.Float(np.ascontiguousarray(verts, np.float32).ravel())
    params["faces"] = mi.UInt32(np.ascontiguousarray(faces, np.uint32).ravel())
    uv = verts[:, :2] if uv is None else uv
    params["vertex_texcoords"] = mi.Float(np.ascontiguousarray(uv, np.float32).ravel())
    if normals is not None:
        params["vertex_normals"] = mi.Float(np.ascontiguousarray(normals, np.float32).ravel())
    params.update()
    return mesh


class MicroGeometry:
    """The recorded micro-geometry of a dataset (see module doc)."""

    def __init__(self, height: np.ndarray, albedo: np.ndarray, record: dict,
                 meta: dict | None = None):
        self.height, self.albedo, self.record = height, albedo, record
        self.meta = meta or {}      # the dataset's whole meta.json, when read from one

    @property
    def height_scale(self) -> float:
        return float(self.record["height_scale"])

    def z(self) -> np.ndarray:
        return surface_z(self.height, self.height_scale)

    def bsdf_dict(self) -> dict:
        return bsdf_dict(self.record["base_bsdf"], self.albedo)

    @classmethod
    def from_dataset(cls, path) -> "MicroGeometry":
        """Read the geometry of dataset ``path``; :class:`GeometryError` names what is missing."""
        path = Path(path)
        meta_file = path / "meta.json"
        try:
            meta = json.loads(meta_file.read_text())
        except (OSError, ValueError) as exc:
            raise GeometryError(f"{meta_file}: cannot read it ({exc})") from None
        producer = meta.get("producer") or {}
        record = meta.get("geometry")
        if record is None:
            if producer.get("name") != "neubtf generate":
                what = (producer.get("name") or " ".join(
                    str(meta[k]) for k in ("source", "file") if k in meta)
                    or "an unknown producer")
                raise GeometryError(
                    f"{path}: this dataset has no micro-geometry to compare with: it was "
                    f"made by {what!r} (measured or external data, e.g. a UBO2014 "
                    "conversion), not rendered by `neubtf generate` from a height field")
            raise GeometryError(
                f"{meta_file}: no \"geometry\" record (height field, albedo, base BSDF, "
                "scale, period, units) to compare with; regenerate the dataset with the "
                "same `neubtf generate` options")
        missing = [k for k in ("height", "albedo", "height_scale", "base_bsdf", "period")
                   if k not in record]
        if missing:
            raise GeometryError(f"{meta_file}: \"geometry\" lacks {missing}")
        if record.get("version") != GEOMETRY_VERSION:
            raise GeometryError(f"{meta_file}: geometry record version "
                                f"{record.get('version')!r}; this reader knows "
                                f"{GEOMETRY_VERSION}")
        arrays = []
        for key, ndim in (("height", 2), ("albedo", 3)):
            file = path / record[key]
            if not file.is_file():
                raise GeometryError(f"{file}: missing (the {key} of the micro-geometry)")
            a = np.load(file, allow_pickle=False)
            if a.ndim != ndim or not np.isfinite(a).all():
                raise GeometryError(f"{file}: expected a finite {ndim}-D array, got "
                                    f"shape {a.shape}")
            arrays.append(a.astype(np.float32))
        height, albedo = arrays
        if albedo.shape != height.shape + (3,):
            raise GeometryError(f"{path}: albedo {albedo.shape} does not match height "
                                f"{height.shape} (expected [H, W, 3])")
        if list(record["period"]) != [1.0, 1.0]:
            raise GeometryError(f"{meta_file}: geometry period {record['period']} is not "
                                "supported (the patch is the unit square)")
        return cls(height, albedo, record, meta)
