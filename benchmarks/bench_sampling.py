"""Learned vs cosine sampling: relative MSE at equal spp and at equal time.

    python benchmarks/bench_sampling.py --threads 1            # minutes on 2 cores
    python benchmarks/bench_sampling.py --materials grooves --lights env --ref-spp 512

For each material (a weights file with a learned sampler), each lighting and
each integrator: a plane tiled 3 x 3 with the material, seen at 40 degrees from
grazing, ``max_depth`` 2, ``--res``² pixels, rendered by the wavefront driver
(:func:`neubtf_mi.render.driver.render`).

* lighting ``env``: a constant environment of radiance 1;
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
  render (experiments/learned-sampler), CPU seconds much less. At equal
  time the learned sampler gets ``t_cosine / t_learned`` times the samples, and
  the MSE of an unbiased estimator falls as 1/spp, so
  ``relMSE_equal_time(learned) = relMSE(learned, spp) * t_learned / t_cosine``.

The floor (``--oracle``, every light and integrator): how far *any* direction
sampler could go. A pixel sample's camera ray has one expected radiance ``m(ray)``
whatever the estimator (for ``neubtf_path`` the cone's level of detail is part of the
ray, and the same for both samplers), so by the law of total variance

    Var[X] = Var_ray[m(ray)] + E_ray[Var[X | ray]]  >=  Var_ray[m(ray)]:

the first term is the spread of the image inside a pixel (the texture, the lamp's
reflection), which only more pixel samples reduce; a perfect direction sampler
removes the second term and nothing more. The floor render averages ``--oracle-k``
independent estimates of the scene's own integrator per camera ray
(:func:`floor_image`), so its relative MSE at ``--spp`` is that floor plus ``1 / k``
of the second term: no unbiased sampler with the same pixel samples goes below it,
and ``cosine / floor`` is the largest gain at equal spp any sampler (or any
estimator) can reach in this scene. The inner estimates use the learned sampler, so
the ``1 / k`` remainder is the smaller one. Under ``env`` with ``path`` it agrees
with the directional albedo ``A(uv)`` evaluated directly per pixel sample
(experiments/learned-sampler).

Stock baselines (``--stock``): the same plane with Mitsuba's ``roughplastic``
(alpha 0.2, its own GGX sampling) and ``diffuse``.
Writes ``docs/results/bench_sampling.json`` (``--result``) and, with ``--plot``, a
bar chart of the gain per case.
"""

from __future__ import annotations

import json
import statistics
import sys
from pathlib import Path

import _common

ROOT = _common.ROOT
LIGHTS = ("env", "env+emitter")
INTEGRATORS = ("path", "neubtf_path")
#: ``--integrators bsdf_only``: Mitsuba's ``direct`` with BSDF samples only (no emitter
#: sampling, no MIS), the sampler's own gain without the environment's uniform-sphere
#: samples that ``path`` combines with it.
BSDF_ONLY = {"type": "direct", "emitter_samples": 0, "bsdf_samples": 1}


def scene_dict(bsdf: dict, light: str, integrator: str, res: int, env_weight: float = 1.0):
    """The benchmark's scene; ``env_weight`` is the environment's ``sampling_weight``
    under ``env+emitter`` (0: stock integrators leave it to BSDF sampling)."""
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
        d["env"] = {"type": "constant", "radiance": {"type": "rgb", "value": 0.2},
                    "sampling_weight": env_weight}
        d["lamp"] = {"type": "sphere", "center": [0.4, 0.6, 0.8], "radius": 0.05,
                     "emitter": {"type": "area", "radiance": {"type": "rgb", "value": 400.0}}}
    return d


def neubtf(path: Path, sampling: str) -> dict:
    import mitsuba as mi
    return {"type": "neubtf", "weights": str(path), "importance": sampling,
            "to_uv": mi.ScalarTransform4f().scale([3, 3, 1])}


def rel_mse(img, ref) -> float:
    import numpy as np
    return float(np.mean((img - ref) ** 2 / (ref ** 2 + 1e-2)))


def render_np(scene, spp: int, seed: int, clock: str = "wall"):
    """``(image as float64 array, seconds)``: wall-clock seconds of the render, or with
    ``clock="process"`` the CPU seconds of this process (every thread) it took."""
    import time
    import numpy as np
    from neubtf_mi.render.driver import render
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


def floor_image(scene, integrator: str, spp: int, seed: int, k: int):
    """The scene rendered with ``k`` estimates of its own integrator per camera ray.

    ``integrator`` is the scene's (``path`` or ``neubtf_path``); the camera rays,
    their pixel positions and cones, are the driver's. Each estimate is evaluated
    before the next is traced (``dr.eval``), so that memory holds one, not ``k``.
    """
    import drjit as dr
    import mitsuba as mi
    import numpy as np
    from neubtf_mi.render.driver import render
    from neubtf_mi.render.integrator import NeuBTFPath

    def mean_of_k(sample_once, sampler):
        total = None
        for _ in range(k):
            L, *rest = sample_once()
            total = L if total is None else total + L
            sampler.schedule_state()
            dr.eval(total)
        return total / k, rest

    inner = scene.integrator()
    if integrator == "neubtf_path":
        class Repeated(NeuBTFPath):
            def sample(self, mode, scene, sampler, ray, *args, **kwargs):
                L, (valid, aovs, _) = mean_of_k(lambda: NeuBTFPath.sample(
                    self, mode, scene, sampler, ray, *args, **kwargs),
                    sampler)
                return L, valid, aovs, L
        props = mi.Properties()            # the benchmark's settings: all defaults but this
        props["max_depth"] = int(inner.max_depth)
        repeated = Repeated(props)
    else:
        class Repeated(mi.SamplingIntegrator):
            def sample(self, scene, sampler, ray, medium=None, active=True):
                L, (valid, _) = mean_of_k(lambda: inner.sample(scene, sampler, ray, medium,
                                                               active), sampler)
                return L, valid, []

            def aov_names(self):
                return []
        repeated = Repeated(mi.Properties())
    image, _ = render(scene, spp=spp, seed=seed, integrator=repeated)
    return np.asarray(image, dtype=np.float64)


def oracle_mis_image(scene, spp: int, seed: int, grid: int):
    """``path``'s estimator under a constant environment with a near-perfect BSDF sampler.

    Per pixel sample the BTF is tabulated on a ``grid``² jittered grid of the
    cosine-warped square (as the importance sampler's bins, :mod:`neubtf_mi.model.
    importance_sampler`, but with each bin's mass taken from the BTF itself and no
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


def measure(scenes: dict, ref_scenes: list, args, oracle=None, integrator=None,
            oracle_mis=False) -> dict:
    """``scenes``: strategy -> scene. Reference, rel. MSE per strategy, seconds per render;
    with ``oracle`` (a scene rendered by ``integrator``) also the rel. MSE of its
    :func:`floor_image`, and with ``oracle_mis`` of its :func:`oracle_mis_image`."""
    import numpy as np
    ref = np.mean([render_np(s, args.ref_spp // len(ref_scenes), 10_000 + i)[0]
                   for i, s in enumerate(ref_scenes)], axis=0)
    out = {}
    for name, scene in scenes.items():
        errors = [rel_mse(render_np(scene, args.spp, seed)[0], ref)
                  for seed in range(args.seeds)]
        out[name] = {"rel_mse": statistics.mean(errors), "rel_mse_seeds": errors}
    if oracle is not None:
        errors = [rel_mse(floor_image(oracle, integrator, args.spp, seed, args.oracle_k), ref)
                  for seed in range(args.seeds)]
        out["oracle"] = {"rel_mse": statistics.mean(errors), "rel_mse_seeds": errors,
                         "k": args.oracle_k}
        if oracle_mis:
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
    p = _common.parser(__doc__, "bench_sampling.json")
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
    p.add_argument("--env-sampling-weight", type=float, default=1.0,
                   help="env+emitter: the environment's sampling_weight (0: path sends "
                        "every emitter sample to the lamp, as neubtf_path's default "
                        "uniform_env='bsdf' does; Mitsuba refuses 0 without the lamp)")
    p.add_argument("--stock", action="store_true",
                   help="also the stock roughplastic (alpha 0.2) and diffuse baselines")
    p.add_argument("--oracle", action="store_true",
                   help="also the floor of every row (path, neubtf_path): the error of a "
                        "perfect sampler, from --oracle-k estimates per camera ray")
    p.add_argument("--oracle-k", type=int, default=64,
                   help="estimates per camera ray of the floor render")
    p.add_argument("--oracle-mis", action="store_true",
                   help="with --oracle: also path's MIS estimator with a BSDF sampler "
                        "tabulated from the BTF itself (oracle_mis_image; one seed)")
    p.add_argument("--oracle-mis-grid", type=int, default=16,
                   help="bins per side of that tabulated sampler")
    p.add_argument("--plot", default=None, metavar="PNG",
                   help="also draw the gains (docs/results/bench_sampling.png)")
    args = p.parse_args(argv)
    if not (args.env_sampling_weight >= 0 and args.env_sampling_weight < float("inf")):
        p.error(f"--env-sampling-weight must be a finite number >= 0, got "
                f"{args.env_sampling_weight}")
    if args.oracle_mis and not args.oracle:
        p.error("--oracle-mis needs --oracle (it is measured beside the floor, in the "
                "env / path case)")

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
                scenes = {s: mi.load_dict(scene_dict(neubtf(path, s), light, integ, args.res,
                                                     args.env_sampling_weight))
                          for s in ("cosine", "learned")}
                oracle = scenes["learned"] if args.oracle and integ in INTEGRATORS else None
                r = measure(scenes, list(scenes.values()), args, oracle, integ,
                            args.oracle_mis and (light, integ) == ("env", "path"))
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
                    print(f"{'':34s} floor {r['oracle']['rel_mse']:.3e}: no sampler gains more "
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
                                              "clock", "time_spp", "threads",
                                              "env_sampling_weight")}
    from neubtf_mi.atomic import atomic_write_text
    if _common.result_path(args) is not None:
        atomic_write_text(_common.result_path(args), json.dumps(
            {"command": _common.command_line(argv), "settings": settings, "rows": rows},
            indent=1))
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
    bounded = [(i, r["bound_equal_spp"]) for i, r in zip(x, rows) if "bound_equal_spp" in r]
    if bounded:
        ax.scatter(*zip(*bounded), marker="_", s=300, color="k", zorder=3,
                   label="floor: the most any sampler gains (equal spp)")
        ax.set_yscale("log")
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
