"""One (light, view) pair outside any renderer: the model against the generator's own image.

`neubtf validate` shows a material too bright or too dark in a render; this tells
whether the fit is to blame. It evaluates the trained model at the texel centres for
the pair, renders the generator's BTF image of the same pair from the dataset's
recorded micro-geometry (level 0, the dataset's effects), and prints both means.

    python benchmarks/btf_at_pair.py scenes/materials/grooves.npz out/shipped/data/grooves \
        --view 30,60 --light 40,210
"""

from __future__ import annotations

import argparse
import sys

import numpy as np


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("weights")
    ap.add_argument("data")
    ap.add_argument("--view", default="30,60", help="THETA,PHI in degrees")
    ap.add_argument("--light", default="40,210", help="THETA,PHI in degrees")
    ap.add_argument("--spp", type=int, default=64)
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args(argv)

    import neubtf_mi
    neubtf_mi.set_variant()
    import drjit as dr
    dr.set_thread_count(args.threads)
    from neubtf_mi.data.generate import Effects, PatchRenderer
    from neubtf_mi.data.geometry import MicroGeometry
    from neubtf_mi.model import weights
    from neubtf_mi.evaluate.validate import direction
    from neubtf_mi.train.heldout import predict

    g = MicroGeometry.from_dataset(args.data)
    b, e = g.record["base_bsdf"], g.meta["effects"]
    wi = direction(*(float(t) for t in args.light.split(","))).astype(np.float32)
    wo = direction(*(float(t) for t in args.view.split(","))).astype(np.float32)
    renderer = PatchRenderer(g.height, g.albedo, height_scale=g.height_scale, bsdf=b["type"],
                             roughness=b.get("alpha", 0.3))
    btf = renderer.render(wi[None], wo[None], [0], args.spp, 1,
                          Effects(e["parallax"], e["shadows"], e["interreflections"], False))
    H, W = g.height.shape
    u, v = np.meshgrid((np.arange(W) + 0.5) / W, (np.arange(H) + 0.5) / H)
    uv = np.stack([u.ravel(), v.ravel()], 1)
    n = len(uv)
    model = predict(weights.load(args.weights), uv, np.tile(wi, (n, 1)), np.tile(wo, (n, 1)),
                    np.zeros(n))
    print(f"view {args.view}, light {args.light}: generator mean {btf.mean():.4f}, "
          f"model mean {model.mean():.4f} (ratio {model.mean() / btf.mean():.3f})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
