"""Does training on per-texel directions cost more per step? (issue 13: it must not.)

    python benchmarks/bench_texel_step.py PER_IMAGE_DATA PER_TEXEL_DATA [--steps 40]
        [--batch 16384] [--threads 2] [--config 4]

Both datasets must have the same resolution and levels (e.g. ``neubtf generate`` with
and without ``--per-texel``). One process, one model configuration, the two samplers
alternated step by step (the machine is shared and noisy: alternating puts the same
noise on both); the first steps (kernel compilation) are dropped. Prints the median
time of the batch draw and of the whole step (draw + ``train_step``) for each, and
their ratio per texel / per image.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("per_image")
    ap.add_argument("per_texel")
    ap.add_argument("--steps", type=int, default=40)
    ap.add_argument("--warmup", type=int, default=5)
    ap.add_argument("--batch", type=int, default=1 << 14)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--config", type=int, default=4)
    args = ap.parse_args(argv)

    import neubtf_mi
    neubtf_mi.set_variant("llvm_ad_rgb")
    import drjit as dr
    dr.set_thread_count(args.threads)
    from neubtf_mi.data import load_dataset
    from neubtf_mi.model import NeuralBTF
    from neubtf_mi.train.fit import make_optimizer, train_step
    from neubtf_mi.train.batches import DatasetSampler
    from neubtf_mi.train.trainer import dataset_config

    data = {k: load_dataset(p, check_values=False)
            for k, p in (("per image", args.per_image), ("per texel", args.per_texel))}
    if data["per image"].per_texel or not data["per texel"].per_texel:
        ap.error("give a per-image dataset first and a per-texel one second")
    runs = {}
    for name, ds in data.items():
        model = NeuralBTF.create(dataset_config(ds, args.config))
        runs[name] = (DatasetSampler(ds, args.batch, seed=0), model, make_optimizer(model))
    times = {name: {"draw": [], "step": []} for name in runs}
    for step in range(args.warmup + args.steps):
        for name, (sampler, model, opt) in runs.items():
            t0 = time.perf_counter()
            batch = sampler(step)
            dr.eval(batch.uv, batch.wi, batch.wo, batch.lod, batch.rgb)
            t1 = time.perf_counter()
            train_step(model, opt, batch)
            dr.sync_thread()
            t2 = time.perf_counter()
            if step >= args.warmup:
                times[name]["draw"].append(t1 - t0)
                times[name]["step"].append(t2 - t0)
    med = {n: {k: statistics.median(v) for k, v in t.items()} for n, t in times.items()}
    print(f"config {args.config}, batch {args.batch}, {args.threads} threads, "
          f"{args.steps} alternated steps (median):")
    for name, m in med.items():
        print(f"  {name:10s} draw {1e3 * m['draw']:7.2f} ms   step {1e3 * m['step']:7.2f} ms")
    ratio = {k: med["per texel"][k] / med["per image"][k] for k in ("draw", "step")}
    print(f"  per texel / per image: draw {ratio['draw']:.3f}x, step {ratio['step']:.3f}x")
    return 0


if __name__ == "__main__":
    sys.exit(main())
