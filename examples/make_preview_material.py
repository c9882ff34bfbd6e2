"""Reproduce the shipped preview material ``scenes/materials/bumps.npz``.

    python examples/make_preview_material.py            # ~2-3 minutes on 2 cores

1. renders the ``bumps`` preset with the project's generator (64², 256 direction
   pairs, levels 0-2, parallax + shadows + one interreflection bounce);
2. fits configuration 4 (sine + cat) with the fitting routine
   (:func:`neubtf_mi.train.fit.fit`, Adam, MAE + 10 MSE) on all texels of the
   training split, with a step-decayed learning rate;
3. saves the weights, with what they were trained on, atomically.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

import neubtf_mi

ROOT = Path(__file__).resolve().parents[1]


def flatten(ds, indices):
    """Texel-centre samples ``(uv, wi, wo, lod, rgb)`` of the given images."""
    H, W = ds.resolution
    y, x = np.meshgrid(np.arange(H), np.arange(W), indexing="ij")
    uv_img = np.stack([(x.ravel() + 0.5) / W, (y.ravel() + 0.5) / H], 1).astype(np.float32)
    n = len(indices)
    uv = np.tile(uv_img, (n, 1))
    rep = lambda a: np.repeat(np.asarray(a, np.float32)[indices], H * W, axis=0)
    rgb = np.asarray(ds.rgb[indices], np.float32).reshape(-1, 3)
    return uv, rep(ds.wi), rep(ds.wo), rep(ds.lod), rgb


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[1])
    p.add_argument("-o", "--out", type=Path, default=ROOT / "scenes/materials/bumps.npz")
    p.add_argument("--steps", type=int, default=1500)
    p.add_argument("--batch", type=int, default=32768)
    p.add_argument("--resolution", type=int, default=64)
    p.add_argument("--threads", type=int, default=None, help="Dr.Jit threads (default: all)")
    args = p.parse_args(argv)

    neubtf_mi.set_variant()
    if args.threads:
        import drjit as dr
        dr.set_thread_count(args.threads)
    from neubtf_mi.data import load_dataset
    from neubtf_mi.data.generate import generate_preset
    from neubtf_mi.model import poster_config, NeuralBTF
    from neubtf_mi.model import weights
    from neubtf_mi.train.fit import ArraySampler, fit, make_optimizer

    with tempfile.TemporaryDirectory() as tmp:
        data = generate_preset("bumps", Path(tmp) / "bumps", resolution=args.resolution)
        ds = load_dataset(data)
        cfg = poster_config(4, resolution=args.resolution, levels=3)
        model = NeuralBTF.create(cfg)
        sampler = ArraySampler(*flatten(ds, ds.train_indices), batch_size=args.batch, seed=0)
        opt = make_optimizer(model, lr=5e-3)
        t0 = time.perf_counter()
        for start, stop, lr in ((0, args.steps // 2, 5e-3),
                                (args.steps // 2, 4 * args.steps // 5, 2e-3),
                                (4 * args.steps // 5, args.steps, 5e-4)):
            opt.set_learning_rate(lr)
            fit(model, sampler, stop, opt=opt, start=start, progress=True)
        seconds = time.perf_counter() - t0
        uv, wi, wo, lod, rgb = flatten(ds, ds.test_indices)
        import mitsuba as mi
        pred = model.eval(mi.Point2f(*uv.T), mi.Vector3f(*wi.T), mi.Vector3f(*wo.T),
                          mi.Float(lod)).numpy().T
        psnr = float(10 * np.log10(rgb.max() ** 2 / np.mean((pred - rgb) ** 2)))
        info = {"trained_on": {"preset": "bumps", "meta": ds.meta.get("producer"),
                               "effects": ds.effects},
                "training": {"steps": args.steps, "batch": args.batch, "seconds": seconds,
                             "script": "examples/make_preview_material.py"},
                "test_psnr_linear": psnr}
        weights.save(model, args.out, info=info)
    print(f"{args.out}: {model}, held-out PSNR {psnr:.2f} dB (linear, peak = max), "
          f"{seconds:.0f} s")


if __name__ == "__main__":
    main()
