"""How far is configuration 5's lobe, at the glossy facets' own tilt, roughness and
index, from the plastic's specular term in the facet's frame, for a bound ``KAPPA``?

The lobe divides by ``max(wi.z, KAPPA n.wi)`` (neubtf_mi/model/lobe.py): ``KAPPA = 1``
is below the exact value wherever the facet faces the light more than the patch does.
Printed: the residual (the exact specular term minus the lobe) relative to the mean of
the whole BTF (diffuse included), per band of light elevation, on 200,000 random pairs
(light and view up to 80 degrees) of a facet tilted by 20 degrees. No training.

    python experiments/facet-lobe/kappa_residual.py
"""

from __future__ import annotations

import math

import mitsuba as mi
import numpy as np


def main() -> None:
    mi.set_variant("llvm_ad_rgb")
    from neubtf_mi.evaluate.known_answers import BANDS, BY_NAME, FACET_DEGREES, analytic_btf
    from neubtf_mi.model import lobe
    answer = BY_NAME["facets-plastic-0.2-no-parallax"]
    rng = np.random.default_rng(0)
    n = 200_000

    def directions():
        cos = rng.uniform(math.cos(math.radians(BANDS[-1][1])), 1, n)
        phi = rng.uniform(0, 2 * math.pi, n)
        sin = np.sqrt(1 - cos ** 2)
        return np.stack([sin * np.cos(phi), sin * np.sin(phi), cos], 1)

    wi, wo = directions(), directions()
    column = np.full(n, 3)                      # a facet tilted by -FACET_DEGREES about y
    total = analytic_btf(answer, wi, wo, column)
    specular = analytic_btf(answer, wi, wo, column, albedo=0.0)
    a = (answer.roughness - lobe.ALPHA_MIN) / (1 - lobe.ALPHA_MIN)
    eta = 1.49                                  # roughplastic's default int_ior
    e = (eta - 1) / lobe.ETA_SPAN
    # tilt, roughness, no tint, a coat of weight 1 and index eta
    raw = [-math.tan(math.radians(FACET_DEGREES)), 0.0, math.log(a / (1 - a)),
           -30.0, -30.0, -30.0, 30.0, math.log(e / (1 - e))]
    raw = [mi.Float(np.full(n, v, np.float32)) for v in raw]
    theta = np.degrees(np.arccos(wi[:, 2]))
    print("the lobe's residual / mean BTF, light θ "
          + " / ".join(f"{lo}–{hi}°" for lo, hi in BANDS))
    for kappa in (1.0, 0.5, 0.25):
        lobe.KAPPA = kappa
        value = np.asarray(lobe.reflectance(raw, mi.Vector3f(*wi.T), mi.Vector3f(*wo.T))[0]
                           .numpy()) * wi[:, 2]
        cells = []
        for lo, hi in BANDS:
            m = (theta >= lo) & (theta < hi)
            cells.append(f"{np.sqrt(np.mean((specular[m] - value[m]) ** 2)) / total[m].mean():.4f}")
        print(f"  KAPPA {kappa:g}: " + " / ".join(cells))


if __name__ == "__main__":
    main()
