"""Render-speed benchmark: a scene with ``neubtf`` vs. the same scene with ``diffuse``.

Everything is measured in one run, as ratios (the machine is shared and noisy):

* ``neubtf / diffuse``: what the neural material costs over Mitsuba's cheapest BSDF;
* ``neubtf / (diffuse + network alone)``: the network evaluated outside Mitsuba on
  exactly as many queries as the BSDF received during the render. A ratio near 1
  means the integration adds nothing beyond the network itself.

Each timing is the median of ``repeats`` renders after one warm-up render (which
compiles the kernels; Dr.Jit caches them, so later renders measure execution).
"""

from __future__ import annotations

import re
from pathlib import Path

import drjit as dr

from ..timing import median_time, random_queries
from ..render.driver import render
from ..render.passes import execution_mode
from ..render.xml import load_file, load_string, resolving_from, rewrite

_NEUBTF_BLOCK = re.compile(r'<bsdf type="neubtf"(.*?)</bsdf>', re.S)


def load_scene(path: Path, diffuse: bool = False, **params):
    """Load ``path``; with ``diffuse=True`` every neubtf BSDF becomes a grey diffuse."""
    path = Path(path)
    if not diffuse:
        return load_file(path, **params)
    text = rewrite(path.read_text())

    def repl(m):
        ident = re.search(r'\bid="([^"]+)"', m.group(1))
        ident = f' id="{ident.group(1)}"' if ident else ""
        return f'<bsdf type="diffuse"{ident}><rgb name="reflectance" value="0.5"/></bsdf>'
    text = _NEUBTF_BLOCK.sub(repl, text)
    # Mitsuba refuses a parameter the scene does not use: the neubtf blocks' own
    # (e.g. $material) are gone with them.
    params = {k: v for k, v in params.items() if f"${k}" in text}
    with resolving_from(path.parent):        # relative paths as for the file
        return load_string(text, **params)


class QueryCounter:
    """Counts the queries every ``NeuBTF`` sends to its network during a render."""

    def __init__(self):
        from ..render.bsdf import NeuBTF
        self.cls = NeuBTF
        self.widths = []

    def __enter__(self):
        original = self.cls._rho
        self.original = original
        counter = self

        def counting(bsdf, ctx, si, wo, active, features=None):
            counter.widths.append((bsdf, dr.width(si.uv)))
            return original(bsdf, ctx, si, wo, active, features)
        self.cls._rho = counting
        return self

    def __exit__(self, *exc):
        self.cls._rho = self.original


def network_alone(models_and_widths, mode: str):
    """A function evaluating each model on as many random queries as it received."""
    batches = [(model, *random_queries(n, seed=7)[:3]) for model, n in models_and_widths]

    def run():
        with execution_mode(mode):
            return [model.eval(uv, wi, wo, 0.0) for model, uv, wi, wo in batches]
    return run


def bench_render(scene_path, spp: int = 16, repeats: int = 3, modes=("wavefront", "symbolic"),
                 **params) -> dict:
    """Times of the scene with neubtf / diffuse / the network alone, per mode."""
    scene = load_scene(scene_path, **params)
    scene_diffuse = load_scene(scene_path, diffuse=True, **params)
    results = {"scene": str(scene_path), "spp": spp, "params": params, "modes": {}}
    # Count the network queries once, in wavefront mode, where every BSDF call
    # sees the real (not symbolic) array width. Symbolic mode evaluates the
    # same number of active queries.
    with QueryCounter() as counter:
        render(scene, spp=spp, mode="wavefront")
    per_model = {}
    for bsdf, width in counter.widths:
        per_model.setdefault(id(bsdf.model), [bsdf.model, 0])[1] += width
    queries = [(m, n) for m, n in per_model.values()]
    n_queries = sum(n for _, n in queries)
    for mode in modes:
        t_diffuse = median_time(lambda: render(scene_diffuse, spp=spp, mode=mode), repeats)
        t_neubtf = median_time(lambda: render(scene, spp=spp, mode=mode), repeats)
        t_net = median_time(network_alone(queries, mode), repeats)
        results["modes"][mode] = {
            "neubtf_s": t_neubtf, "diffuse_s": t_diffuse, "network_alone_s": t_net,
            "queries": n_queries,
            "neubtf_over_diffuse": t_neubtf / t_diffuse,
            "neubtf_over_diffuse_plus_network": t_neubtf / (t_diffuse + t_net),
            "network_queries_per_s": n_queries / t_net,
        }
    return results


def format_results(r: dict) -> str:
    lines = [f"scene {r['scene']} {r['params']} at {r['spp']} spp",
             "| mode | neubtf (s) | diffuse (s) | network alone (s) | queries | "
             "neubtf / diffuse | neubtf / (diffuse + network) |",
             "|---|---|---|---|---|---|---|"]
    for mode, m in r["modes"].items():
        lines.append(f"| {mode} | {m['neubtf_s']:.3f} | {m['diffuse_s']:.3f} | "
                     f"{m['network_alone_s']:.3f} | {m['queries']:,} | "
                     f"{m['neubtf_over_diffuse']:.2f} | "
                     f"{m['neubtf_over_diffuse_plus_network']:.2f} |")
    return "\n".join(lines)
