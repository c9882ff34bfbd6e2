"""``neubtf eval material.npz DATA [--json] [--images OUT.png]``."""

from __future__ import annotations

import json
import sys

import numpy as np

from . import positive_int


def add_arguments(parser) -> None:
    parser.add_argument("weights", help="trained material (.npz from neubtf train)")
    parser.add_argument("data", help="dataset directory to evaluate on")
    parser.add_argument("--split", choices=("test", "train"), default="test",
                        help="held-out directions (test) or the training ones")
    parser.add_argument("--json", action="store_true", help="print the result as JSON")
    parser.add_argument("--speed", action="store_true",
                        help="also time model.eval on 512 x 512 queries (it/s)")
    parser.add_argument("--images", metavar="OUT.png", default=None,
                        help="write reference | reconstruction | error images of a few "
                             "held-out directions side by side")
    parser.add_argument("--n-images", type=positive_int, default=4, help="directions in --images")


def evaluation_report(model, dataset, split="test", speed=False) -> dict:
    """The dict ``neubtf eval --json`` prints."""
    from ..model import config_name
    from ..evaluate.network_speed import inference_speed
    from ..train.heldout import evaluate
    res = evaluate(model, dataset, split)
    out = {"psnr": res["psnr_linear"], "psnr_linear": res["psnr_linear"],
           "psnr_srgb": res["psnr_srgb"], "per_lod": res["per_lod"], "mb": model.megabytes,
           "floats": model.float_count, "config_name": config_name(model.cfg),
           "config": model.cfg.to_dict(), "split": res["split"], "images": res["images"],
           "samples": res["samples"], "dataset": str(dataset.path)}
    if speed:
        out["inference"] = inference_speed(model)
    return out


def comparison_image(model, dataset, path, n: int = 4, split="test") -> None:
    """PNG grid: one row per direction pair (finest level), columns reference,
    reconstruction and 4x absolute error, sRGB with one exposure for all."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..atomic import atomic_savefig
    from ..train.heldout import predict
    from ..metrics import psnr_pair
    from ..color import srgb_encode
    from ..train.batches import single_lod, texel_queries

    if n < 1:
        raise ValueError(f"comparison image {path}: n={n} directions; it needs at least 1")
    idx = np.asarray(dataset.test_indices if split == "test" else dataset.train_indices)
    if len(idx) == 0:
        raise ValueError(f"{dataset.path}: the {split} split is empty; no images to compare")
    finest = idx[dataset.lod[idx] == dataset.lod[idx].min()]
    pick = finest[np.linspace(0, len(finest) - 1, min(n, len(finest))).astype(int)]
    h, w = dataset.resolution
    uv, wi, wo, lod, ref = texel_queries(dataset, pick)
    pred = predict(model, uv, wi, wo, lod, single_lod(dataset))
    ref, pred = ref.reshape(len(pick), h, w, 3), pred.reshape(len(pick), h, w, 3)
    exposure = 0.8 / max(float(np.percentile(ref, 99.5)), 1e-6)
    fig, axes = plt.subplots(len(pick), 3, figsize=(7.5, 2.6 * len(pick)), squeeze=False)
    for r, n_img in enumerate(pick):
        p = psnr_pair(pred[r], ref[r])
        tiles = (ref[r] * exposure, pred[r] * exposure, 4 * np.abs(pred[r] - ref[r]) * exposure)
        if dataset.per_texel and n_img not in set(dataset.pair_images().tolist()):
            angles = "one (wi, wo) per texel"
        else:
            wi_n, wo_n = dataset.image_pair(int(n_img))
            angles = (f"θi {np.degrees(np.arccos(wi_n[2])):.0f}°, "
                      f"θo {np.degrees(np.arccos(wo_n[2])):.0f}°")
        titles = (f"reference #{n_img}\n{angles}",
                  f"neural ({p['psnr_linear']:.1f} dB lin,\n{p['psnr_srgb']:.1f} dB sRGB)",
                  "|error| x 4")
        for c in range(3):
            ax = axes[r][c]
            ax.imshow(srgb_encode(tiles[c]), interpolation="nearest", origin="lower")
            ax.set_title(titles[c], fontsize=8)
            ax.axis("off")
    fig.suptitle(f"{dataset.path.name}: {model.cfg.pyramid_mode}/{model.cfg.activation}, "
                 f"{model.megabytes:.3f} MB", fontsize=9)
    atomic_savefig(fig, path)
    plt.close(fig)


def run(args) -> int:
    from ..data import load_dataset
    from ..model import weights
    model = weights.load(args.weights)
    dataset = load_dataset(args.data)
    report = evaluation_report(model, dataset, args.split, args.speed)
    if args.images:
        comparison_image(model, dataset, args.images, args.n_images, args.split)
        report["images_png"] = args.images
    if args.json:
        print(json.dumps(report, indent=1))
        return 0
    print(f"{args.weights} on {args.data} ({report['split']} split, {report['images']} images, "
          f"{report['samples']} texels): {report['config_name']}, {report['mb']:.3f} MB")
    print(f"  overall     PSNR {report['psnr_linear']:7.2f} dB linear  "
          f"{report['psnr_srgb']:7.2f} dB sRGB")
    for level, r in report["per_lod"].items():
        print(f"  lod {level:<7} PSNR {r['psnr_linear']:7.2f} dB linear  "
              f"{r['psnr_srgb']:7.2f} dB sRGB")
    if args.speed:
        s = report["inference"]
        print(f"  inference   {s['it_per_s']:.1f} it/s of 512x512 ({s['queries_per_s'] / 1e6:.1f} "
              "M queries/s)")
    if args.images:
        print(f"  wrote {args.images}", file=sys.stderr)
    return 0
