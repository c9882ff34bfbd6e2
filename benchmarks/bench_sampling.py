"""Learned vs cosine sampling: relative MSE at equal spp and at equal time.

    python benchmarks/bench_sampling.py --threads 1            # minutes on 2 cores
    python benchmarks/bench_sampling.py --materials grooves --lights env --ref-spp 512

For each material (a weights file with a learned sampler), each lighting and
each integrator: a plane tiled 3 x 3 with the material, seen at 40 degrees from
grazing, ``max_depth`` 2, ``--res``² pixels, rendered by the wavefront driver
(:func:`neubtf_mi.render.render.render`).

* lighting ``env``: a constant environment of radiance 1 (the issue's baseline);
  ``env+emitter``: a constant environment of 0.2 plus a small bright spherical
  emitter (radius 0.05, radiance 400) above the plane, where MIS between
  emitter and BSDF sampling decides the noise.
* reference: ``--ref-spp`` samples, half cosine and half learned sampling
  (both unbiased; neither strategy is favoured), one reference per
  integrator (``neubtf_path`` picks levels of detail from ray cones, so its
  image differs slightly from ``path``'s).
* relative MSE ``mean((x - ref)^2 / (ref^2 + 0.01))`` over pixels and channels,
  of ``--spp``-sample renders, averaged over ``--seeds`` seeds;
* time: seconds per sample, from renders of ``--time-spp`` samples (the fastest
  of ``--repeats``, interleaved between the strategies, after compiling renders:
  on a shared machine the fastest run is the least disturbed one). ``--clock
  process`` times the CPU seconds of this process instead of the wall clock: with
  other jobs on every core the wall clock measures the other jobs as much as the
  render (measured: learned/cosine wall ratios from 0.92 to 1.21 in one run), CPU
  seconds much less. At equal
  time the learned sampler gets ``t_cosine / t_learned`` times the samples, and
  the MSE of an unbiased estimator falls as 1/spp, so
  ``relMSE_equal_time(learned) = relMSE(learned, spp) * t_learned / t_cosine``.

The oracle (``--oracle``, under ``env`` and ``path``): how far *any* direction
sampler could go. Under a constant environment of radiance 1 and one bounce, a pixel
sample that hits the plane at ``uv`` has expectation ``A(uv) = ∫ f cos dω`` (the
directional albedo there) whatever the sampler, so by the law of total variance

    Var[X] = Var_uv[A(uv)] + E_uv[Var[X | uv]]  >=  Var_uv[A(uv)]:

the first term is the spread of the texture inside a pixel, which only more pixel
samples reduce; a perfect direction sampler removes the second term and nothing
more. The oracle renders exactly ``A(uv)`` per pixel sample (``--oracle-k``
stratified cosine samples of ``bsdf.eval`` per pixel sample, evaluated here, not by
an integrator), so its relative MSE at ``--spp`` is the floor of every unbiased
sampler with the same pixel samples, and ``cosine / oracle`` the largest gain at
equal spp any sampler can reach in this scene. Its own inner noise (``1 / k`` of
the cosine's directional variance, less with the strata) only lowers that bound.

Stock baselines (``--stock``): the same plane with Mitsuba's ``roughplastic``
(alpha 0.2, its own GGX sampling) and ``diffuse``, as in issue 15's table.
Writes ``--json`` and a plot (``--plot``) of the equal-time gain per case.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
LIGHTS = ("env", "env+emitter")
INTEGRATORS = ("path", "neubtf_path")
#: ``--integrators bsdf_only``: Mitsuba's ``direct`` with BSDF samples only (no emitter
#: sampling, no MIS), the sampler's own gain without the environment's uniform-sphere
#: samples that ``path`` combines with it.
BSDF_ONLY = {"type": "direct", "emitter_samples": 0, "bsdf_samples": 1}


def scene_dict(bsdf: dict, light: str, integrator: str, res: int):
    import mitsuba as mi
    T = mi.ScalarTransform4f
    d = {"type": "scene",
         "integrator": (dict(BSDF_ONLY) if integrator == "bsdf_only"
                        else {"type": integrator, "max_depth": 2}),
         "sensor": {"type": "perspective", "fov": 35,
                    "to_world": T().look_at(origin=[0, -2.0, 1.7], target=[0, 0, 0],
                                            up=[0, 0, 1]),
                    "film": {"type": "hdrfilm", "width": res, "height": res,
                             "rfilter": {"type": "box"}},
                    "sampler": {"type": "independent", "sample_count": 1}},
         "plane": {"type": "rectangle", "to_world": T().scale(1.2), "bsdf": bsdf}}
    if light == "env":
        d["env"] = {"type": "constant", "radiance": {"type": "rgb", "value": 1.0}}
    else:
        d["env"] = {"type": "constant", "radiance": {"type": "rgb", "value": 0.2}}
        d["lamp"] = {"type": "sphere", "center": [0.4, 0.6, 0.8], "radius": 0.05,
                     "emitter": {"type": "area", "radiance": {"type": "rgb", "value": 400.0}}}
    return d


def neubtf(path: Path, sampling: str) -> dict:
    import mitsuba as mi
    return {"type": "neubtf", "weights": str(path), "sampling": sampling,
            "to_uv": mi.ScalarTransform4f().scale([3, 3, 1])}


def rel_mse(img, ref) -> float:
    import numpy as np
    return float(np.mean((img - ref) ** 2 / (ref ** 2 + 1e-2)))


def render_np(scene, spp: int, seed: int, clock: str = "wall"):
    """``(image as float64 array, seconds)``: wall-clock seconds of the render, or with
    ``clock="process"`` the CPU seconds of this process (every thread) it took."""
    import time
    import numpy as np
    from neubtf_mi.render.render import render
    cpu = time.process_time()
    image, seconds = render(scene, spp=spp, seed=seed)
    if clock == "process":
        seconds = time.process_time() - cpu
    return np.asarray(image, dtype=np.float64), seconds


def pixel_hits(scene, spp: int, seed: int):
    """``((w, h), si, bsdf, rng)``: ``spp`` uniform pixel samples per pixel, their camera
    rays' hits, and the PCG32 stream per pixel sample (PCG32's default sequence, one
    state per seed) the oracles draw on after the pixel positions."""
    import drjit as dr
    import mitsuba as mi
    sensor = scene.sensors()[0]
    w, h = sensor.film().crop_size()
    n = int(w * h * spp)
    pixel = dr.arange(mi.UInt32, n) // spp
    rng = mi.PCG32(size=n, initstate=mi.UInt64(seed) * 0x5851F42D4C957F2D + 0x14057B7EF767814F)
    pos = mi.Point2f((mi.Float(pixel % w) + rng.next_float32()) / w,
                     (mi.Float(pixel // w) + rng.next_float32()) / h)
    ray, _ = sensor.sample_ray(0.0, 0.5, pos, mi.Point2f(0.5))
    si = scene.ray_intersect(ray)
    return (w, h), si, si.bsdf(ray), rng


def oracle_image(scene, spp: int, seed: int, k: int):
    """Per pixel the mean over ``spp`` pixel samples of the directional albedo ``A(uv)``.

    ``A(uv) = (1/k) sum_j f(wo_j) cos / pdf(wo_j)`` over ``k`` cosine-distributed
    directions on a jittered ``sqrt(k)``² grid (the constant environment has
    radiance 1); a ray that misses sees the environment, 1. Pixel samples are
    uniform in the pixel, as the box filter and ``independent`` sampler of the
    benchmark's renders. Evaluated one direction at a time (``dr.eval`` per step),
    so that no kernel holds ``k`` decoder evaluations.
    """
    import drjit as dr
    import mitsuba as mi
    import numpy as np
    (w, h), si, bsdf, rng = pixel_hits(scene, spp, seed)
    s = max(1, int(round(k ** 0.5)))
    ctx = mi.BSDFContext()
    acc = mi.Color3f(0.0)
    dr.eval(si, acc)
    for j in range(s * s):
        u = mi.Point2f((j % s + rng.next_float32()) / s, (j // s + rng.next_float32()) / s)
        wo = mi.warp.square_to_cosine_hemisphere(u)
        pdf = mi.warp.square_to_cosine_hemisphere_pdf(wo)
        f = bsdf.eval(ctx, si, wo, si.is_valid())
        acc += dr.select(pdf > 0, mi.Color3f(f) / dr.maximum(pdf, 1e-12), 0.0)
        dr.eval(acc, rng)
    value = dr.select(si.is_valid(), acc / (s * s), mi.Color3f(1.0))
    a = np.stack([np.asarray(c, dtype=np.float64) for c in (value.x, value.y, value.z)], -1)
    return a.reshape(h, w, spp, 3).mean(axis=2)


def oracle_mis_image(scene, spp: int, seed: int, grid: int):
    """``path``'s estimator under a constant environment with a near-perfect BSDF sampler.

    Per pixel sample the BTF is tabulated on a ``grid``² jittered grid of the
    cosine-warped square (as the histogram sampler's bins, :mod:`neubtf_mi.model.
    histogram_sampler`, but with each bin's mass taken from the BTF itself and no
    cosine share); one BSDF sample is drawn from that histogram and one environment
    sample uniformly on the sphere (what Mitsuba's ``constant`` emitter draws), and
    the two are combined with the power heuristic, as ``path`` (max depth 2) does.
    Its error, against the cosine's under ``path``, is about the most any BSDF
    sampler can gain under ``path``'s MIS in this scene (the tabulated density
    being close to, not exactly, proportional to the BTF). Evaluated here, not by
    an integrator; the histogram walk in numpy.
    """
    import math
    import drjit as dr
    import mitsuba as mi
    import numpy as np
    (w, h), si, bsdf, rng = pixel_hits(scene, spp, seed)
    n = int(w * h * spp)
    g = int(grid)
    ctx = mi.BSDFContext()
    valid = si.is_valid()
    dr.eval(si)

    def f_cos(wo):
        """``bsdf.eval`` (f cos, RGB) per pixel sample, as numpy ``[n, 3]``."""
        f = mi.Color3f(bsdf.eval(ctx, si, wo, valid))
        dr.eval(f)
        return np.stack([np.asarray(c, dtype=np.float64) for c in (f.x, f.y, f.z)], 1)

    # masses: pi rho ~ f cos / (cos / pi) (mean of RGB) at one jittered point per bin
    mass = np.empty((n, g * g))
    for b in range(g * g):
        u = mi.Point2f((b % g + rng.next_float32()) / g, (b // g + rng.next_float32()) / g)
        wo = mi.warp.square_to_cosine_hemisphere(u)
        mass[:, b] = f_cos(wo).mean(1) / np.maximum(np.asarray(wo.z, np.float64) / math.pi,
                                                   1e-12)
    mass = np.maximum(mass, 0.0)
    total = mass.sum(1)
    flat = total <= 0
    mass[flat] = 1.0                          # nothing to follow: the cosine
    total = mass.sum(1)
    gen = np.random.default_rng(seed)

    def pdf_b(wo_np):
        """The tabulated density of directions (numpy [n, 3], upper hemisphere)."""
        q = mi.warp.cosine_hemisphere_to_square(mi.Vector3f(*wo_np.T.astype(np.float32)))
        ix = np.clip((np.asarray(q.x) * g).astype(int), 0, g - 1)
        iy = np.clip((np.asarray(q.y) * g).astype(int), 0, g - 1)
        rel = mass[np.arange(n), iy * g + ix] / total * g * g
        return np.where(wo_np[:, 2] > 0, wo_np[:, 2] / math.pi * rel, 0.0)

    # the BSDF sample: a bin by its mass, a uniform point in it
    cum = np.cumsum(mass, 1)
    b = np.minimum((cum < (gen.random(n) * total)[:, None]).sum(1), g * g - 1)
    u = np.stack([(b % g + gen.random(n)) / g, (b // g + gen.random(n)) / g], 1)
    wo = mi.warp.square_to_cosine_hemisphere(mi.Point2f(*u.T.astype(np.float32)))
    wo_np = np.stack([np.asarray(c, np.float64) for c in (wo.x, wo.y, wo.z)], 1)
    pb = pdf_b(wo_np)
    pe = 1.0 / (4.0 * math.pi)
    value = f_cos(wo)
    wb = np.where(pb > 0, pb / (pb ** 2 + pe ** 2), 0.0)      # w_b / p_b, power heuristic
    bsdf_part = value * wb[:, None]
    # the environment sample: uniform on the sphere (radiance 1, pdf 1 / 4 pi)
    z = 1.0 - 2.0 * gen.random(n)
    phi = 2.0 * math.pi * gen.random(n)
    r = np.sqrt(np.maximum(0.0, 1.0 - z * z))
    we_np = np.stack([r * np.cos(phi), r * np.sin(phi), z], 1)
    we = mi.Vector3f(*we_np.T.astype(np.float32))
    pbe = pdf_b(we_np)
    we_w = np.where(z > 0, pe / (pe ** 2 + pbe ** 2), 0.0)    # w_e / p_e
    env_part = f_cos(we) * we_w[:, None]
    value = np.where(np.asarray(valid)[:, None], bsdf_part + env_part, 1.0)
    return value.reshape(h, w, spp, 3).mean(axis=2)


def measure(scenes: dict, ref_scenes: list, args, oracle=None) -> dict:
    """``scenes``: strategy -> scene. Reference, rel. MSE per strategy, seconds per render;
    with ``oracle`` (a scene) also the rel. MSE of :func:`oracle_image` of it."""
    import numpy as np
    ref = np.mean([render_np(s, args.ref_spp // len(ref_scenes), 10_000 + i)[0]
                   for i, s in enumerate(ref_scenes)], axis=0)
    out = {}
    for name, scene in scenes.items():
        errors = [rel_mse(render_np(scene, args.spp, seed)[0], ref)
                  for seed in range(args.seeds)]
        out[name] = {"rel_mse": statistics.mean(errors), "rel_mse_seeds": errors}
    if oracle is not None:
        errors = [rel_mse(oracle_image(oracle, args.spp, seed, args.oracle_k), ref)
                  for seed in range(args.seeds)]
        out["oracle"] = {"rel_mse": statistics.mean(errors), "rel_mse_seeds": errors,
                         "k": args.oracle_k}
        if args.oracle_mis:
            # one seed: 256 decoder evaluations per pixel sample take minutes
            errors = [rel_mse(oracle_mis_image(oracle, args.spp, 0, args.oracle_mis_grid), ref)]
            out["oracle_mis"] = {"rel_mse": statistics.mean(errors), "rel_mse_seeds": errors,
                                 "grid": args.oracle_mis_grid}
    for name, scene in scenes.items():     # compile the timing renders' kernels
        render_np(scene, args.time_spp, 776)
        out[name]["seconds_all"] = []
    for _ in range(args.repeats):          # interleaved, so load changes hit both alike
        for name, scene in scenes.items():
            out[name]["seconds_all"].append(render_np(scene, args.time_spp, 777, args.clock)[1])
    for name in scenes:                    # seconds per render of --spp samples
        out[name]["seconds"] = min(out[name]["seconds_all"]) * args.spp / args.time_spp
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--materials", default="bumps,grooves,bricks",
                   help="names in scenes/materials/ (or .npz paths) carrying a sampler")
    p.add_argument("--lights", default=",".join(LIGHTS))
    p.add_argument("--integrators", default=",".join(INTEGRATORS),
                   help="comma-separated: path, neubtf_path, and bsdf_only (BSDF sampling "
                        "alone, no MIS: what the sampler gains by itself)")
    p.add_argument("--res", type=int, default=64)
    p.add_argument("--spp", type=int, default=16)
    p.add_argument("--ref-spp", type=int, default=2048)
    p.add_argument("--seeds", type=int, default=4)
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--time-spp", type=int, default=64, help="samples of a timing render")
    p.add_argument("--clock", choices=("wall", "process"), default="wall",
                   help="time renders by the wall clock or by this process's CPU seconds")
    p.add_argument("--threads", type=int, default=None)
    p.add_argument("--stock", action="store_true",
                   help="also the stock roughplastic (alpha 0.2) and diffuse baselines")
    p.add_argument("--oracle", action="store_true",
                   help="also the oracle bound (env, path): the error of a perfect sampler")
    p.add_argument("--oracle-k", type=int, default=256,
                   help="directions per pixel sample of the oracle (a square number)")
    p.add_argument("--oracle-mis", action="store_true",
                   help="with --oracle: also path's MIS estimator with a BSDF sampler "
                        "tabulated from the BTF itself (oracle_mis_image; one seed)")
    p.add_argument("--oracle-mis-grid", type=int, default=16,
                   help="bins per side of that tabulated sampler")
    p.add_argument("--json", default=str(ROOT / "docs/results/bench_sampling.json"))
    p.add_argument("--plot", default=str(ROOT / "docs/results/bench_sampling.png"))
    args = p.parse_args(argv)
    if args.oracle_mis and not args.oracle:
        p.error("--oracle-mis needs --oracle (both are measured in the env / path case)")

    import neubtf_mi
    neubtf_mi.set_variant()
    import drjit as dr
    import mitsuba as mi
    from neubtf_mi.model import weights
    if args.threads:
        dr.set_thread_count(args.threads)

    rows = []
    for mat in args.materials.split(","):
        path = Path(mat) if mat.endswith(".npz") else ROOT / "scenes/materials" / f"{mat}.npz"
        if weights.read(path)[0]["sampler"] is None:
            raise SystemExit(f"{path}: no learned sampler (neubtf train-sampler {path} -o {path})")
        for light in args.lights.split(","):
            for integ in args.integrators.split(","):
                scenes = {s: mi.load_dict(scene_dict(neubtf(path, s), light, integ, args.res))
                          for s in ("cosine", "learned")}
                oracle = scenes["cosine"] if args.oracle and (light, integ) == ("env", "path") \
                    else None
                r = measure(scenes, list(scenes.values()), args, oracle)
                c, l = r["cosine"], r["learned"]
                eq_time = l["rel_mse"] * l["seconds"] / c["seconds"]
                row = {"material": path.stem, "light": light, "integrator": integ,
                       "cosine": c, "learned": l, "learned_rel_mse_equal_time": eq_time,
                       "gain_equal_spp": c["rel_mse"] / l["rel_mse"],
                       "gain_equal_time": c["rel_mse"] / eq_time}
                if oracle is not None:
                    row["oracle"] = r["oracle"]
                    row["bound_equal_spp"] = c["rel_mse"] / r["oracle"]["rel_mse"]
                if "oracle_mis" in r:
                    row["oracle_mis"] = r["oracle_mis"]
                    row["bound_mis_equal_spp"] = c["rel_mse"] / r["oracle_mis"]["rel_mse"]
                rows.append(row)
                print(f"{path.stem:8s} {light:12s} {integ:12s} rel.MSE cosine {c['rel_mse']:.3e} "
                      f"learned {l['rel_mse']:.3e} (equal time {eq_time:.3e}); gain "
                      f"{row['gain_equal_spp']:.2f}x equal spp, {row['gain_equal_time']:.2f}x "
                      f"equal time; s/render {c['seconds']:.3f} / {l['seconds']:.3f}", flush=True)
                if oracle is not None:
                    print(f"{'':34s} oracle {r['oracle']['rel_mse']:.3e}: no sampler gains more "
                          f"than {row['bound_equal_spp']:.2f}x at equal spp", flush=True)
                if "oracle_mis" in r:
                    print(f"{'':34s} tabulated BSDF sampler under path's MIS "
                          f"{r['oracle_mis']['rel_mse']:.3e}: "
                          f"{row['bound_mis_equal_spp']:.2f}x at equal spp", flush=True)
    if args.stock:
        for name, bsdf in (("stock roughplastic a=0.2", {"type": "roughplastic", "alpha": 0.2,
                                                          "distribution": "ggx"}),
                           ("stock diffuse", {"type": "diffuse"})):
            scene = mi.load_dict(scene_dict(bsdf, "env", "path", args.res))
            r = measure({"own": scene}, [scene], args)["own"]
            rows.append({"material": name, "light": "env", "integrator": "path", "own": r})
            print(f"{name:26s} env path rel.MSE {r['rel_mse']:.3e}; s/render {r['seconds']:.3f}")
    settings = {k: getattr(args, k) for k in ("res", "spp", "ref_spp", "seeds", "repeats",
                                              "clock", "time_spp", "threads")}
    from neubtf_mi.atomic import atomic_target
    with atomic_target(args.json) as tmp:
        Path(tmp).write_text(json.dumps({"settings": settings, "rows": rows}, indent=1))
    if args.plot:
        plot([r for r in rows if "gain_equal_time" in r], args.plot)
    return 0


def plot(rows, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from neubtf_mi.atomic import atomic_savefig
    fig, ax = plt.subplots(figsize=(9, 3.6))
    labels = [f"{r['material']}\n{r['light'].replace('emitter', 'em.')}\n{r['integrator']}"
              for r in rows]
    x = range(len(rows))
    ax.bar([i - 0.2 for i in x], [r["gain_equal_spp"] for r in rows], 0.4, label="equal spp")
    ax.bar([i + 0.2 for i in x], [r["gain_equal_time"] for r in rows], 0.4, label="equal time")
    ax.axhline(1.0, color="k", lw=0.8)
    ax.axhline(3.0, color="k", lw=0.8, ls="--")
    ax.set_xticks(list(x), labels, fontsize=7)
    ax.set_ylabel("rel. MSE cosine / learned")
    ax.set_title("learned vs cosine sampling (higher = learned better; dashed: 3x goal)")
    ax.legend(fontsize=8)
    atomic_savefig(fig, path)
    plt.close(fig)


if __name__ == "__main__":
    sys.exit(main())
