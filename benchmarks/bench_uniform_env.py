"""``neubtf_path``'s ``uniform_env``: BSDF sampling alone against Mitsuba's MIS, on a scene.

    python benchmarks/bench_uniform_env.py --threads 1              # scenes/preview.xml
    python benchmarks/bench_uniform_env.py --scene scenes/gallery.xml -D res=96

For a scene rendered by ``neubtf_path`` (default: the preview, a constant
environment and a sun; ``uniform_env`` is set inside its
``<integrator type="neubtf_path">``): a reference at ``--ref-spp`` (``uniform_env="bsdf"``;
both settings are unbiased), then ``--spp``-sample renders with each setting over
``--seeds`` seeds. Prints relative MSE ``mean((x - ref)^2 / (ref^2 + 0.01))``, the
CPU seconds of a render (the fastest of ``--repeats``, interleaved) and the gain at
equal spp and at equal time (relMSE × seconds, MSE ∝ 1/spp): the measurement of
``benchmarks/bench_sampling.py`` (its ``measure``). ``--image`` writes the two
settings' renders at ``--spp`` beside the reference.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))
SETTINGS = ("mis", "bsdf")
INTEGRATOR = '<integrator type="neubtf_path">'


def with_setting(xml: str, uniform_env: str, scene: Path) -> str:
    """The scene text with ``uniform_env`` set on its ``neubtf_path``."""
    if INTEGRATOR not in xml:
        raise SystemExit(f"--scene {scene}: no {INTEGRATOR} in it")
    return xml.replace(INTEGRATOR, f'{INTEGRATOR}<string name="uniform_env" '
                                   f'value="{uniform_env}"/>', 1)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--scene", type=Path, default=ROOT / "scenes" / "preview.xml")
    p.add_argument("-D", dest="defines", action="append", default=["res=128"],
                   metavar="NAME=VALUE", help="scene parameters (default: res=128)")
    p.add_argument("--spp", type=int, default=16)
    p.add_argument("--ref-spp", type=int, default=1024)
    p.add_argument("--seeds", type=int, default=3)
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--time-spp", type=int, default=16, help="samples of a timing render")
    p.add_argument("--clock", choices=("wall", "process"), default="process",
                   help="time CPU seconds of this process (default) or the wall clock")
    p.add_argument("--threads", type=int, default=None)
    p.add_argument("--json", type=Path, default=None)
    p.add_argument("--image", type=Path, default=None,
                   help="write a strip: uniform_env=mis | bsdf at --spp (seed 0) | the reference")
    args = p.parse_args(argv)
    import drjit as dr
    import mitsuba as mi
    mi.set_variant("llvm_ad_rgb")
    if args.threads:
        dr.set_thread_count(args.threads)
    from bench_sampling import measure
    from neubtf_mi.render.xml import load_string, resolving_from
    defines = dict(d.split("=", 1) for d in args.defines)
    text = args.scene.read_text()
    with resolving_from(args.scene.parent):
        scenes = {u: load_string(with_setting(text, u, args.scene), **defines)
                  for u in SETTINGS}

    # bench_sampling's measurement: the reference, relative MSE over seeds, and the
    # fastest of --repeats interleaved timing renders (seconds per --spp render)
    out = {"scene": str(args.scene), "defines": defines, "spp": args.spp,
           "ref_spp": args.ref_spp, **measure(scenes, [scenes["bsdf"]], args)}
    m, b = out["mis"], out["bsdf"]
    spp_gain = m["rel_mse"] / b["rel_mse"]
    time_gain = spp_gain * m["seconds"] / b["seconds"]
    out["gain_equal_spp"], out["gain_equal_time"] = spp_gain, time_gain
    print(f"{args.scene.name} {defines}: rel.MSE mis {m['rel_mse']:.3e} bsdf {b['rel_mse']:.3e}; "
          f"s/render {m['seconds']:.2f} / {b['seconds']:.2f}; gain {spp_gain:.2f}x equal "
          f"spp, {time_gain:.2f}x equal time")
    if args.json:
        args.json.write_text(json.dumps(out, indent=1))
    if args.image:
        import numpy as np
        from bench_sampling import render_np
        from neubtf_mi.render.driver import write_image
        strip = [render_np(scenes[u], args.spp, 0)[0] for u in SETTINGS]
        strip.append(render_np(scenes["bsdf"], args.ref_spp, 10_000)[0])
        write_image(mi.TensorXf(np.concatenate(strip, axis=1).astype(np.float32)), args.image)
    return 0


if __name__ == "__main__":
    sys.exit(main())
