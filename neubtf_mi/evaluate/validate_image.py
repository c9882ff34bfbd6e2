"""The side-by-side PNG of ``neubtf validate``: reference, neural, oracle, textured plane,
error map."""

from __future__ import annotations

import numpy as np

from ..atomic import atomic_savefig
from ..color import srgb_encode


def write_comparison(report: dict, path) -> None:
    """PNG (atomic): micro-geometry | neural | oracle | textured plane, one exposure for all, and
    the neural render's per-pixel error at the PSNR's resolution (box-downsampled)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .validate import box_downsample

    images, setup = report["images"], report["setup"]
    ref = images["reference"]
    exposure = 0.8 / max(float(np.percentile(ref, 99.5)), 1e-6)
    k = setup["downsample"]
    # Error of the neural render where the PSNR looks: |difference| of the
    # box-downsampled images, averaged over RGB, outside the comparison mask greyed out.
    err = np.abs(box_downsample(images["neural"], k) - box_downsample(ref, k)).mean(-1)
    mask = report.get("mask")
    err = np.ma.masked_array(err, mask=None if mask is None else ~mask)

    panels = [("reference", "micro-geometry (path traced)", report["noise_floor"], "2nd seed"),
              ("neural", "neural material", report["neural"], "")]
    if "oracle" in report:          # evaluate.oracle.add_oracle, the plane only
        panels.append(("oracle", "oracle: the data's own BTF", report["oracle"], ""))
    if "textured" in report:        # validate(..., textured=False) leaves it out
        panels.append(("textured", "textured plane, no geometry", report["textured"], ""))
    fig, axes = plt.subplots(1, len(panels) + 1, figsize=(3.3 * (len(panels) + 1), 3.6))
    for ax, (key, title, p, extra) in zip(axes, panels):
        ax.imshow(srgb_encode(np.clip(images[key] * exposure, 0, None)),
                  interpolation="nearest")
        ax.set_title(f"{title}\n{p['psnr_linear']:.1f} dB lin / {p['psnr_srgb']:.1f} dB sRGB"
                     + (f" ({extra})" if extra else ""), fontsize=8)
        ax.axis("off")
    im = axes[-1].imshow(err, cmap="magma", interpolation="nearest",
                        vmin=0, vmax=max(float(err.max()), 1e-6))
    axes[-1].set_title(f"|neural - reference|, {k}x{k} box\n(linear radiance)", fontsize=8)
    axes[-1].axis("off")
    fig.colorbar(im, ax=axes[-1], fraction=0.046, pad=0.04)
    v, l = setup["view"], setup["light"]
    shape = "sphere" if setup.get("sphere") else f"{setup['tiles']}x{setup['tiles']} tiles"
    fig.suptitle(f"{report['material']} vs {report['data']} ({report['base_bsdf']['type']}): "
                 f"view {v[0]:g},{v[1]:g}  light {l[0]:g},{l[1]:g}  {setup['spp']} spp  "
                 f"{shape}", fontsize=9)
    atomic_savefig(fig, path, dpi=80, rect=(0, 0, 1, 0.93))     # room for the suptitle
    plt.close(fig)
