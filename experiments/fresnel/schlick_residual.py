"""How far is configuration 5's lobe, at the known answer's own roughness and index,
from Mitsuba's roughplastic specular term, with Schlick's Fresnel and with a dielectric's?

The residual (Mitsuba's specular term minus the lobe) is what the neural term of
configuration 5 has to cancel; it is printed as relative RMSE (RMSE / mean of the whole
BTF, diffuse included) per band of light elevation, on 24 images of a known answer's
pairs (every texel). No training: the lobe's parameters are the exact ones.

    python experiments/fresnel/schlick_residual.py out/known_answers/data/flat-plastic-0.1
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import mitsuba as mi
import numpy as np

BANDS = ((0, 30), (30, 45), (45, 60), (60, 80))


def main(data: str) -> None:
    mi.set_variant("llvm_ad_rgb")
    from neubtf_mi.model import lobe
    data = Path(data)
    meta = json.loads((data / "meta.json").read_text())
    alpha, eta = meta["producer"]["roughness"], 1.49        # roughplastic's default int_ior
    albedo = float(np.load(data / "source_albedo.npy")[0, 0, 0])
    wi, wo = (np.load(data / f"{k}.npy", mmap_mode="r")[:24].reshape(-1, 3).astype(np.float64)
              for k in ("wi", "wo"))
    wi, wo = (a / np.linalg.norm(a, axis=1, keepdims=True) for a in (wi, wo))
    # Mitsuba's own roughplastic (known_answers.analytic_btf: the flat answer's BSDF)
    from neubtf_mi.evaluate.known_answers import BY_NAME, analytic_btf
    answer, column = BY_NAME[data.name], np.zeros(len(wi), int)
    total = analytic_btf(answer, wi, wo, column, albedo)
    specular = analytic_btf(answer, wi, wo, column, 0.0)
    # the lobe with F = 1, then times each Fresnel term
    n = len(wi)
    a = (alpha - lobe.ALPHA_MIN) / (1 - lobe.ALPHA_MIN)
    raw = [mi.Float(np.full(n, v, np.float32)) for v in
           (0.0, 0.0, np.log(a / (1 - a)), 30.0, 30.0, 30.0, 0.0, 0.0)]
    mirror = np.asarray(lobe.reflectance(raw, mi.Vector3f(*wi.T), mi.Vector3f(*wo.T))[0]
                        .numpy()) * wi[:, 2]
    h = (wi + wo) / np.linalg.norm(wi + wo, axis=1, keepdims=True)
    c = np.clip(np.sum(h * wi, 1), 0, 1)
    f0 = ((eta - 1) / (eta + 1)) ** 2
    terms = {"Schlick": f0 + (1 - f0) * (1 - c) ** 5,
             "dielectric": np.asarray(lobe.fresnel_dielectric(mi.Float(c), eta).numpy())}
    theta = np.degrees(np.arccos(wi[:, 2]))
    print(f"{data.name}: residual / mean BTF, light θ " +
          " / ".join(f"{lo}–{hi}°" for lo, hi in BANDS))
    for name, f in terms.items():
        res = specular - mirror * f
        cells = []
        for lo, hi in BANDS:
            m = (theta >= lo) & (theta < hi)
            cells.append(f"{np.sqrt(np.mean(res[m] ** 2)) / np.mean(total[m]):.4f}")
        print(f"  {name}: " + " / ".join(cells))


if __name__ == "__main__":
    main(*sys.argv[1:])
