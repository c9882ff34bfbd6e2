"""Held-out PSNR through the BSDF: every test-split texel of a dataset, every level,
evaluated by Mitsuba's ``neubtf`` BSDF (``lod_mode="fixed"`` at each image's level,
``si.wi`` = the view, ``wo`` = the light: ``eval`` is the BTF sample) against the
stored radiance, linear RGB, peak 1 (the PSNR ``neubtf train`` records, but through the
plugin instead of ``model.eval``).

The Lambertian baseline: a per-texel, per-level albedo fitted by least squares to the
training images (``rgb ~ a cos(theta_light) / pi``), evaluated through Mitsuba's stock
``diffuse`` BSDF (a nearest-filtered bitmap of the albedo) on the same test texels.

    python3 experiments/diffuse-loss/bsdf_psnr.py DATA [W.npz ...] [--json OUT.json]
"""

from __future__ import annotations

import argparse
import json
import math
import sys

import drjit as dr
import mitsuba as mi
import numpy as np

import neubtf_mi
from neubtf_mi.data import load_dataset
from neubtf_mi.train.batches import texel_queries

CTX = None


def psnr(pred, ref) -> float:
    return float(10 * np.log10(1.0 / np.mean((np.asarray(pred, np.float64) - ref) ** 2)))


def interaction(uv, view):
    si = dr.zeros(mi.SurfaceInteraction3f, len(uv))
    si.uv = mi.Point2f(*np.asarray(uv, np.float32).T)
    si.wi = mi.Vector3f(*np.asarray(view, np.float32).T)
    si.sh_frame = mi.Frame3f(mi.Normal3f(0, 0, 1))
    si.n = mi.Normal3f(0, 0, 1)
    return si


def through(bsdf, uv, light, view) -> np.ndarray:
    out = bsdf.eval(CTX, interaction(uv, view), mi.Vector3f(*np.asarray(light, np.float32).T))
    return np.asarray(out.numpy(), np.float32).T


def heldout_queries(ds):
    uv, wi, wo, lod, ref = texel_queries(ds, ds.test_indices)
    return uv, wi, wo, lod, ref


def neural(path, ds, queries) -> dict:
    uv, wi, wo, lod, ref = queries
    pred = np.zeros_like(ref)
    for level in np.unique(lod):
        m = lod == level
        bsdf = mi.load_dict({"type": "neubtf", "weights": str(path),
                             "lod_mode": "fixed", "lod": float(level)})
        pred[m] = through(bsdf, uv[m], wi[m], wo[m])
    return {"psnr_bsdf": psnr(pred, ref)}


def lambertian(ds, queries) -> dict:
    """Per-texel per-level least-squares albedo from the training images, through ``diffuse``."""
    h, w = ds.resolution
    uv, wi, wo, lod, ref = queries
    pred = np.zeros_like(ref)
    numpy_pred = np.zeros_like(ref)
    train = np.asarray(ds.train_indices)
    for level in np.unique(lod):
        imgs = train[ds.lod[train] == level]
        tuv, twi, two, _, trgb = texel_queries(ds, imgs)
        c = (np.clip(twi[:, 2], 0, None) / math.pi).reshape(len(imgs), h * w, 1)
        rgb = trgb.reshape(len(imgs), h * w, 3)
        albedo = (rgb * c).sum(0) / np.maximum((c * c).sum(0), 1e-12)   # [h*w, 3]
        bitmap = mi.Bitmap(albedo.reshape(h, w, 3).astype(np.float32))
        bsdf = mi.load_dict({"type": "diffuse", "reflectance": {
            "type": "bitmap", "bitmap": bitmap, "filter_type": "nearest", "raw": True,
            "wrap_mode": "repeat"}})
        m = lod == level
        pred[m] = through(bsdf, uv[m], wi[m], wo[m])
        x = np.minimum((uv[m, 0] * w).astype(int), w - 1)
        y = np.minimum((uv[m, 1] * h).astype(int), h - 1)
        numpy_pred[m] = albedo[y * w + x] * np.clip(wi[m, 2:3], 0, None) / math.pi
    return {"psnr_bsdf": psnr(pred, ref), "psnr_numpy": psnr(numpy_pred, ref),
            "max_abs_bsdf_minus_numpy": float(np.abs(pred - numpy_pred).max())}


def main(argv=None) -> int:
    global CTX
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("data")
    p.add_argument("weights", nargs="*")
    p.add_argument("--json", default=None)
    args = p.parse_args(argv)
    neubtf_mi.set_variant()
    CTX = mi.BSDFContext()
    ds = load_dataset(args.data)
    q = heldout_queries(ds)
    out = {"data": args.data, "test_images": int(len(ds.test_indices)),
           "samples": int(len(q[4])), "lambertian": lambertian(ds, q), "weights": {}}
    print(f"lambertian {out['lambertian']}", flush=True)
    for wpath in args.weights:
        out["weights"][wpath] = r = neural(wpath, ds, q)
        print(f"{wpath}: {r['psnr_bsdf']:.2f} dB", flush=True)
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
