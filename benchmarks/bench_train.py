"""Training speed: Adam steps of ours vs. the same network and loss in PyTorch.

    python benchmarks/bench_train.py [--quick] [--configs 1,2,3,4]
        [--batches 16384,65536,1048576] [--threads 1,2] [--repeats 5]
        [--no-torch] [--torch-device auto] [--plain] [--json out.json]

The variant is ``$NEUBTF_VARIANT`` (``llvm_ad_rgb`` when unset); in
``cuda_ad_rgb`` the thread count only sizes the host's pools (default: one
entry, all cores) and the peer runs on the GPU when torch has CUDA
(``--torch-device auto``).

For every poster configuration (``poster_config(c, resolution=400,
parallax=True)``), batch size and thread count this measures:

* ``fwd ms``: our forward, ``NeuralBTF.query`` on the batch, evaluated, no
  gradients;
* ``step ms``: one training step, ``neubtf_mi.train.fit.train_step`` (forward,
  ``poster_loss``, backward, Adam, lr 1e-3), and from it ``step/fwd`` (goal:
  <= 4), steps/s and M queries/s;
* ``plain-AD ms`` (``--plain``): the same step with Dr.Jit's own autodiff of
  the same function (no GEMM MLP backward, no expanded scatters): what
  ``neubtf_mi.model.gemm_backward`` saves;
* ``torch ms``: the same network, loss and optimiser in PyTorch eager mode
  (``benchmarks/torch_peer.py``, started from our initial weights,
  ``torch.set_num_threads`` = Dr.Jit's thread count) on the CPU, or on the GPU
  with ``--torch-device cuda`` (``auto``: the GPU when the variant is
  ``cuda_ad_rgb`` and torch has CUDA), when torch is importable
  (``pip install .[bench]``); otherwise the peer is skipped and ours still runs;
* ``ours/torch``: torch's step time divided by ours (goal: >= 2);
* peak RSS: the peak resident memory of the process that made the measurement
  (host memory; on a GPU the JSON adds torch's ``peer_gpu_peak_gb``).

Every time is the *minimum* over ``--repeats`` warm repetitions (after warm-up
calls that compile Dr.Jit's kernels and let PyTorch's allocator settle): on a
shared, noisy machine the minimum is the most reproducible estimate of what
the code costs (noise only adds time). Each Dr.Jit timing waits for the
kernels (``dr.eval`` + ``dr.sync_thread``).

Every (implementation, configuration, batch, threads) cell runs in its own
subprocess, so that its peak RSS is its own (``ru_maxrss`` is a high-water
mark of the whole process), and so that Dr.Jit's and PyTorch's thread pools
never compete within one process. Both kinds of process import Mitsuba and
generate the same queries with ``neubtf_mi.timing.random_queries`` (the peer
gets them as tensors), so both peaks include the imports, torch's the larger
(``rss_base_gb`` in the JSON: the peak before the first timed call, model and
batch included). A check process per configuration
first asserts that the peer has the parameter count of ours
(``model.float_count``) and computes the same values and loss.

At more than one thread the peer is measured twice, with OpenMP's default
wait policy and with ``OMP_WAIT_POLICY=PASSIVE``, and the faster counts
(marked ``P`` when it is PASSIVE; both are in the JSON), unless the caller's
environment sets ``OMP_WAIT_POLICY``, which is then used alone. Neither is
always better on a 2-core VM: idle, PASSIVE slows a 2-thread step down; with
another job on the CPU, the default slows it down many times more, the spinning
worker taking the CPU from the thread that has work (experiments/training-step-layout). The ratio is taken against the
peer's better setting, not its pathological one.

After the table, one line per configuration estimates the wall clock of the
poster's full budget, ``neubtf train --recipe poster`` (15,000 steps of 2^20 = 4 x 512^2
queries), from the step time at 2^20 and the largest thread count measured
(linearly extrapolated from the largest batch when 2^20 is not measured).

``--quick`` measures batches 16,384 and 65,536 at 2 threads only (explicit
``--batches`` / ``--threads`` still win). The report goes to
``docs/results/bench_train.md`` (``--result``); ``--json`` adds every number.
"""

from __future__ import annotations

import argparse
import importlib.metadata
import json
import os
import resource
import shlex
import subprocess
import sys
from pathlib import Path

import _common

HERE = Path(__file__).resolve().parent

FULL_STEPS = 15000          # the poster recipe's (neubtf_mi.train.recipe.BUILTIN)
FULL_BATCH = 1 << 20        # 4 x 512^2
LR = 1e-3
WARMUP_STEPS = 2            # the first step compiles; the second settles Adam's state
DATA_SEED = 1
CHECK_QUERIES = 1 << 14


def _ints(text: str) -> list[int]:
    return [int(x) for x in text.split(",") if x.strip()]


def _peak_rss_gb() -> float:
    """Peak resident set size of this process so far (Linux: ru_maxrss in KiB)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024 / 1e9


# ----------------------------------------------------------------------------
# Measurement processes (one per cell; started with --_cell)
# ----------------------------------------------------------------------------

def _min_time(fn, sync, repeats: int, warmup: int) -> float:
    """Minimum wall time of ``fn()`` over ``repeats`` calls after ``warmup`` calls;
    ``sync()`` waits for all outstanding work."""
    from neubtf_mi.timing import wall_times
    return min(wall_times(fn, repeats, warmup, sync))


def _setup(spec: dict):
    """Dr.Jit in the process, the model, and one batch of random queries."""
    import neubtf_mi
    neubtf_mi.set_variant()             # $NEUBTF_VARIANT, inherited from the driver
    import drjit as dr
    import mitsuba as mi
    from neubtf_mi.model import NeuralBTF, poster_config
    from neubtf_mi.timing import random_queries

    dr.set_thread_count(spec["threads"])
    cfg = poster_config(spec["config"], resolution=spec["resolution"], parallax=True)
    model = NeuralBTF.create(cfg)
    uv, wi, wo, rng = random_queries(spec["batch"], DATA_SEED)
    lod = rng.next_float32() * (cfg.levels - 1)
    rgb = mi.Color3f(rng.next_float32(), rng.next_float32(), rng.next_float32())
    dr.eval(lod, rgb)
    return cfg, model, (uv, wi, wo, lod, rgb)


def _cell_ours(spec: dict, plain: bool) -> dict:
    import drjit as dr
    _, model, (uv, wi, wo, lod, rgb) = _setup(spec)
    from neubtf_mi.train import fit
    from neubtf_mi.train.batches import Batch
    from neubtf_mi.train.loss import poster_loss

    def sync():
        dr.eval()           # anything still scheduled
        dr.sync_thread()

    out = {"rss_base_gb": _peak_rss_gb()}
    if not plain:
        def forward():
            with dr.suspend_grad():
                dr.eval(model.query(uv, wi, wo, lod))
        out["forward_s"] = _min_time(forward, sync, spec["repeats"], warmup=1)

    opt = fit.make_optimizer(model, LR)
    batch = Batch(uv, wi, wo, lod, rgb)

    def step():
        fit.train_step(model, opt, batch, poster_loss)

    def plain_step():       # Dr.Jit's own autodiff of the same function
        model.set_params(opt)
        fit.backpropagate(model, batch, poster_loss, fast=False)
        opt.step()

    out["step_s"] = _min_time(plain_step if plain else step, sync, spec["repeats"],
                              warmup=WARMUP_STEPS)
    out["peak_rss_gb"] = _peak_rss_gb()
    return out


def _torch_inputs(uv, wi, wo, lod, rgb):
    """Dr.Jit arrays -> contiguous ``(N, k)`` float32 torch tensors."""
    import numpy as np
    import torch

    def t(v):
        a = np.asarray(v.numpy() if hasattr(v, "numpy") else v, dtype=np.float32)
        return torch.from_numpy(np.ascontiguousarray(a.T if a.ndim == 2 else a))
    return t(uv), t(wi), t(wo), t(lod), t(rgb)


def _torch_model(cfg, model):
    """The peer, with our model's (initial) weights."""
    sys.path.insert(0, str(HERE))
    import torch_peer
    peer = torch_peer.TorchBTF(cfg).load_numpy(
        {name: (m.pyramid.to_numpy(), m.layers()) for name, m in model.modules().items()})
    assert peer.float_count == model.float_count, \
        f"torch peer has {peer.float_count} parameters, ours {model.float_count}"
    return torch_peer, peer


def _cell_torch(spec: dict) -> dict:
    import torch
    torch.set_num_threads(spec["threads"])
    device = torch.device(spec["torch_device"])
    cfg, model, data = _setup(spec)
    torch_peer, peer = _torch_model(cfg, model)
    peer = peer.to(device)
    uv, wi, wo, lod, rgb = (t.to(device) for t in _torch_inputs(*data))
    del model, data
    opt = torch.optim.Adam(peer.parameters(), lr=LR)
    out = {"rss_base_gb": _peak_rss_gb()}

    def forward():
        with torch.no_grad():
            peer(uv, wi, wo, lod)

    # torch on the CPU is synchronous; on CUDA its kernels are queued and a
    # timing must wait for them, as the Dr.Jit ones do.
    sync = torch.cuda.synchronize if device.type == "cuda" else (lambda: None)
    out["forward_s"] = _min_time(forward, sync, spec["repeats"], warmup=1)
    out["step_s"] = _min_time(lambda: torch_peer.train_step(peer, opt, uv, wi, wo, lod, rgb),
                              sync, spec["repeats"], warmup=WARMUP_STEPS)
    out["peak_rss_gb"] = _peak_rss_gb()
    if device.type == "cuda":
        out["peer_gpu_peak_gb"] = torch.cuda.max_memory_allocated(device) / 1e9
    return out


def _cell_check(spec: dict) -> dict:
    """Same parameter count (asserted), values and loss, ours vs. the peer."""
    import numpy as np
    import torch
    from neubtf_mi.train.loss import poster_loss
    cfg, model, (uv, wi, wo, lod, rgb) = _setup({**spec, "batch": CHECK_QUERIES})
    torch_peer, peer = _torch_model(cfg, model)
    device = torch.device(spec["torch_device"])
    peer = peer.to(device)
    # uv outside the unit tile too: the lookups must be periodic in both
    uv = type(uv)(uv.x * 3 - 1, uv.y * 3 - 1)
    ours = model.query(uv, wi, wo, lod)
    ours_loss = float(poster_loss(ours, rgb)[0])
    tuv, twi, two, tlod, trgb = (t.to(device) for t in _torch_inputs(uv, wi, wo, lod, rgb))
    with torch.no_grad():
        theirs = peer(tuv, twi, two, tlod)
        theirs_loss = float(torch_peer.btf_loss(theirs, trgb))
    ours = np.asarray(ours.numpy()).T
    return {"float_count": model.float_count, "peer_float_count": peer.float_count,
            "max_abs_diff": float(np.abs(ours - theirs.cpu().numpy()).max()),
            "max_abs_value": float(np.abs(ours).max()),
            "loss": ours_loss, "peer_loss": theirs_loss}


def _run_cell(spec: dict) -> dict:
    impl = spec["impl"]
    if impl == "check":
        return _cell_check(spec)
    if impl == "torch":
        return _cell_torch(spec)
    return _cell_ours(spec, plain=(impl == "plain"))


def _wait_policies(threads: int) -> list[str | None]:
    """OpenMP wait policies to time the peer with (``None``: OpenMP's default);
    see the module docstring."""
    if "OMP_WAIT_POLICY" in os.environ:
        return [os.environ["OMP_WAIT_POLICY"]]
    return [None] if threads == 1 else [None, "PASSIVE"]


def _spawn(spec: dict, omp_wait_policy: str | None = None) -> dict:
    """Run one cell in a fresh Python process; its result (or its error)."""
    env = dict(os.environ)
    if omp_wait_policy is not None:
        env["OMP_WAIT_POLICY"] = omp_wait_policy
    proc = subprocess.run([sys.executable, __file__, "--_cell", json.dumps(spec)],
                          capture_output=True, text=True, env=env)
    if proc.returncode == 0:
        try:
            return json.loads(proc.stdout.strip().splitlines()[-1])
        except (IndexError, ValueError):
            pass
    tail = (proc.stderr or proc.stdout).strip().splitlines()[-3:]
    return {"error": f"exit status {proc.returncode}: " + " | ".join(tail)}


def _spawn_torch(spec: dict) -> dict:
    """The peer's cell at each wait policy; the fastest, with all of them in ``tried``."""
    tried = {}
    policies = [None] if spec["torch_device"] == "cuda" else _wait_policies(spec["threads"])
    for policy in policies:
        tried[policy or "default"] = _spawn(spec, policy)
    ok = {k: v for k, v in tried.items() if "step_s" in v}
    if not ok:
        return {**next(iter(tried.values())), "tried": tried}
    best = min(ok, key=lambda k: ok[k]["step_s"])
    return {**ok[best], "omp_wait_policy": best, "tried": tried}


# ----------------------------------------------------------------------------
# The driver
# ----------------------------------------------------------------------------

def _torch_version() -> str | None:
    """torch's version when ``import torch`` works, else ``None``."""
    try:
        import torch
    except Exception:       # ImportError, or a broken install (OSError, ...)
        return None
    return torch.__version__


def _torch_device(choice: str, variant: str) -> str:
    """``cpu`` or ``cuda`` for the peer; ``auto``: the GPU when ours runs there too."""
    if choice != "auto":
        return choice
    import torch
    return "cuda" if variant.startswith("cuda_") and torch.cuda.is_available() else "cpu"


def _version(dist: str) -> str:
    try:
        return importlib.metadata.version(dist)
    except importlib.metadata.PackageNotFoundError:
        return "?"


def _fmt(x, spec: str, missing: str = "—") -> str:
    return missing if x is None else format(x, spec)


def _ms(cell, key="step_s"):
    """A cell's time ``key`` in ms; ``None`` when not measured (or failed)."""
    return None if cell is None or key not in cell else cell[key] * 1e3


def _row_cells(results, c, b, t):
    return {impl: results.get((impl, c, b, t)) for impl in ("ours", "plain", "torch")}


def main(argv=None):
    p = _common.parser(__doc__, "bench_train.md")
    p.add_argument("--configs", type=_ints, default=[1, 2, 3, 4],
                   help="poster configurations, comma-separated (default 1,2,3,4)")
    p.add_argument("--batches", type=_ints, default=None,
                   help="batch sizes (queries per step), comma-separated "
                        "(default 16384,65536,1048576; --quick: 16384,65536)")
    p.add_argument("--threads", type=_ints, default=None,
                   help="CPU thread counts, comma-separated (default 1,2; --quick: 2)")
    p.add_argument("--repeats", type=int, default=5,
                   help="warm repetitions per measurement; the minimum is reported")
    p.add_argument("--resolution", type=int, default=400,
                   help="finest pyramid level, texels per side (default 400)")
    p.add_argument("--quick", action="store_true",
                   help="batches 16384,65536 and 2 threads only")
    p.add_argument("--no-torch", action="store_true", help="skip the PyTorch peer")
    p.add_argument("--torch-device", choices=("auto", "cpu", "cuda"), default="auto",
                   help="where the PyTorch peer runs (auto: cuda when the variant is "
                        "cuda_ad_rgb and torch has CUDA, else cpu)")
    p.add_argument("--plain", action="store_true",
                   help="also time the step with Dr.Jit's plain autodiff")
    p.add_argument("--json", type=Path, default=None,
                   help="also write every number (and each cell's raw times) as JSON here")
    p.add_argument("--_cell", default=None, help=argparse.SUPPRESS)
    args = p.parse_args(argv)

    if args._cell is not None:          # a measurement process
        print(json.dumps(_run_cell(json.loads(args._cell))))
        return 0

    raw = sys.argv[1:] if argv is None else list(argv)
    command = shlex.join(["python", os.path.relpath(__file__)] + raw)
    from neubtf_mi.variant import requested_variant
    variant = requested_variant()       # the cells set it ($NEUBTF_VARIANT)
    batches = args.batches or ([16384, 65536] if args.quick else [16384, 65536, FULL_BATCH])
    if variant.startswith("cuda_"):     # threads do not size the GPU's work
        threads = args.threads or [os.cpu_count()]
    else:
        threads = args.threads or ([2] if args.quick else [1, 2])
    if args.repeats < 1:
        p.error("--repeats must be at least 1")
    for c in args.configs:
        if c not in (1, 2, 3, 4, 5):
            p.error(f"--configs: {c} is not a configuration (1-5)")
        if c == 5 and not args.no_torch:
            p.error("--configs: configuration 5 has no PyTorch peer; add --no-torch")

    with _common.recorded(args, argv):
        _bench(args, command, variant, batches, threads)
    return 0


def _bench(args, command, variant, batches, threads) -> None:
    """Measure every cell in its own process and print the report."""
    torch_version = None if args.no_torch else _torch_version()
    torch_device = _torch_device(args.torch_device, variant) if torch_version else None
    omp = ""
    if torch_version:
        omp = (f" (OMP_WAIT_POLICY={os.environ['OMP_WAIT_POLICY']})"
               if "OMP_WAIT_POLICY" in os.environ else
               " (>1 thread: the faster of OpenMP's default and P = OMP_WAIT_POLICY=PASSIVE)")
    print(f"variant {variant}; drjit {_version('drjit')}, mitsuba {_version('mitsuba')}, "
          f"torch {torch_version or '—'}{omp}"
          f"{f' on {torch_device}' if torch_device else ''}, {os.cpu_count()} CPUs; "
          f"resolution {args.resolution}, parallax on, Adam lr {LR:g}; "
          f"times: minimum of {args.repeats} warm repetitions, each cell in its own process")
    if args.no_torch:
        print("PyTorch peer: skipped (--no-torch)")
    elif torch_version is None:
        print("PyTorch peer: skipped (`import torch` failed; pip install .[bench])")
    print()

    impls = ["ours"] + (["plain"] if args.plain else []) + (["torch"] if torch_version else [])
    base = {"resolution": args.resolution, "repeats": args.repeats,
            "torch_device": torch_device}
    checks, results = {}, {}
    for c in args.configs:
        if torch_version:
            print(f"config {c}: checking the torch peer", file=sys.stderr, flush=True)
            checks[c] = _spawn({**base, "impl": "check", "config": c, "batch": CHECK_QUERIES,
                                "threads": max(threads)})
        for b in batches:
            for t in threads:
                for impl in impls:
                    print(f"config {c}, batch {b:,}, {t} thread(s): {impl}",
                          file=sys.stderr, flush=True)
                    spec = {**base, "impl": impl, "config": c, "batch": b, "threads": t}
                    results[(impl, c, b, t)] = (_spawn_torch if impl == "torch" else _spawn)(spec)

    _report(args, command, batches, threads, impls, checks, results, torch_version,
            variant, torch_device)


def _report(args, command, batches, threads, impls, checks, results, torch_version,
            variant, torch_device):
    from neubtf_mi.model.config import CONFIG_NAMES
    names = {v: k for k, v in CONFIG_NAMES.items()}
    has_torch, has_plain = "torch" in impls, "plain" in impls

    for c, chk in checks.items():
        if "error" in chk:
            print(f"config {c}: peer check FAILED: {chk['error']}")
        else:
            print(f"config {c}: {chk['float_count']:,} parameters in both; "
                  f"max |ours - torch| = {chk['max_abs_diff']:.1e} (values up to "
                  f"{chk['max_abs_value']:.2f}); loss {chk['loss']:.6f} vs "
                  f"{chk['peer_loss']:.6f}")
    if checks:
        print()

    head = ["config", "batch", "threads", "fwd ms", "step ms", "step/fwd", "steps/s",
            "M q/s"]
    if has_plain:
        head += ["plain-AD ms", "plain/step"]
    if has_torch:
        head += ["torch ms", "torch M q/s", "ours/torch"]
    head += ["peak RSS GB" + (" ours / torch" if has_torch else "")]
    print("| " + " | ".join(head) + " |")
    print("|" + "---|" * len(head))

    rows = []
    for c in args.configs:
        for b in batches:
            for t in threads:
                cells = _row_cells(results, c, b, t)
                ours, plain, peer = cells["ours"], cells["plain"], cells["torch"]
                step, fwd = _ms(ours), _ms(ours, "forward_s")
                plain_ms, torch_ms = _ms(plain), _ms(peer)
                row = {
                    "config": c, "batch": b, "threads": t,
                    "forward_ms": fwd, "step_ms": step,
                    "step_over_forward": step / fwd if step and fwd else None,
                    "steps_per_s": 1e3 / step if step else None,
                    "mqueries_per_s": b / step / 1e3 if step else None,
                    "plain_step_ms": plain_ms,
                    "torch_forward_ms": _ms(peer, "forward_s"),
                    "torch_step_ms": torch_ms,
                    "torch_omp_wait_policy": (peer or {}).get("omp_wait_policy"),
                    "torch_mqueries_per_s": b / torch_ms / 1e3 if torch_ms else None,
                    "ours_over_torch": torch_ms / step if torch_ms and step else None,
                    "peak_rss_gb": (ours or {}).get("peak_rss_gb"),
                    "torch_peak_rss_gb": (peer or {}).get("peak_rss_gb"),
                    "errors": {k: v["error"] for k, v in cells.items() if v and "error" in v},
                }
                rows.append(row)
                line = [f"{c} {names[c]}", f"{b:,}", str(t), _fmt(fwd, ".1f"),
                        _fmt(step, ".1f"), _fmt(row["step_over_forward"], ".2f"),
                        _fmt(row["steps_per_s"], ".2f"), _fmt(row["mqueries_per_s"], ".2f")]
                if has_plain:
                    line += [_fmt(plain_ms, ".1f"),
                             _fmt(plain_ms / step if plain_ms and step else None, ".2f")]
                if has_torch:
                    mark = " P" if row["torch_omp_wait_policy"] == "PASSIVE" else ""
                    line += [_fmt(torch_ms, ".1f") + mark, _fmt(row["torch_mqueries_per_s"], ".2f"),
                             _fmt(row["ours_over_torch"], ".2f")]
                rss = _fmt(row["peak_rss_gb"], ".2f")
                if has_torch:
                    rss += " / " + _fmt(row["torch_peak_rss_gb"], ".2f")
                line.append(rss)
                print("| " + " | ".join(line) + " |")
    for row in rows:
        for impl, err in row["errors"].items():
            print(f"config {row['config']}, batch {row['batch']:,}, {row['threads']} "
                  f"thread(s), {impl}: FAILED ({err})")

    # goals, per configuration
    print()
    for c in args.configs:
        mine = [r for r in rows if r["config"] == c]
        sf = [r["step_over_forward"] for r in mine if r["step_over_forward"]]
        ratio = [r["ours_over_torch"] for r in mine if r["ours_over_torch"]]
        parts = []
        if sf:
            parts.append(f"step/fwd max {max(sf):.2f} (goal <= 4: "
                         f"{'met' if max(sf) <= 4 else 'NOT met'})")
        if ratio:
            parts.append(f"ours/torch min {min(ratio):.2f} (goal >= 2: "
                         f"{'met' if min(ratio) >= 2 else 'NOT met'})")
        big = [r for r in mine if r["batch"] == FULL_BATCH and r["peak_rss_gb"]]
        if big:
            peak = max(r["peak_rss_gb"] for r in big)
            parts.append(f"peak RSS at 2^20 {peak:.2f} GB (limit 24 GB: "
                         f"{'fits' if peak <= 24 else 'does NOT fit'})")
        print(f"config {c}: " + ("; ".join(parts) if parts else "no result"))

    # the poster's full budget
    print()
    t_max, b_max = max(threads), max(batches)
    estimates = {}
    for c in args.configs:
        r = next(r for r in rows if (r["config"], r["batch"], r["threads"]) == (c, b_max, t_max))
        how = "" if b_max == FULL_BATCH else f", linearly extrapolated from batch {b_max:,}"
        scale = FULL_STEPS * FULL_BATCH / b_max / 1e3 / 3600     # ms per step -> hours
        est = {k: r[k] * scale for k in ("step_ms", "torch_step_ms") if r[k]}
        estimates[c] = {**est, "threads": t_max, "from_batch": b_max}
        text = _fmt(est.get("step_ms"), ".1f") + " h"
        if "torch_step_ms" in est:
            text += f" (torch: {est['torch_step_ms']:.1f} h)"
        print(f"config {c}: `neubtf train --recipe poster` ({FULL_STEPS:,} steps x {FULL_BATCH:,} "
              f"queries) ~ {text} at {t_max} thread(s){how}")

    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({
            "command": command,
            "variant": variant, "torch_device": torch_device,
            "versions": {"drjit": _version("drjit"), "mitsuba": _version("mitsuba"),
                         "torch": torch_version},
            "omp_wait_policy_env": os.environ.get("OMP_WAIT_POLICY"),
            "cpus": os.cpu_count(), "resolution": args.resolution,
            "repeats": args.repeats, "statistic": "min",
            "checks": {str(c): v for c, v in checks.items()},
            "rows": rows,
            "cells": [{"impl": k[0], "config": k[1], "batch": k[2], "threads": k[3], **v}
                      for k, v in results.items()],
            "full_budget_hours": {str(c): v for c, v in estimates.items()},
        }, indent=1))
        print(f"\nwrote {args.json}", file=sys.stderr)


if __name__ == "__main__":
    sys.exit(main())
