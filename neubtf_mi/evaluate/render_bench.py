"""Render-speed benchmarks, as ratios to ``diffuse`` measured in the same run (the
machine is shared and noisy).

:func:`bench_render`, a scene with ``neubtf`` vs. the same scene with ``diffuse``:

* ``neubtf / diffuse``: what the neural material costs over Mitsuba's cheapest BSDF;
* ``neubtf / (diffuse + network alone)``: the network evaluated outside Mitsuba on
  exactly as many queries as the BSDF received during the render. A ratio near 1
  means the integration adds nothing beyond the network itself.

:func:`bench_materials`, any materials side by side (a ``neubtf`` weights file, a
``btftable`` file, a ``fit-pbr`` folder: :func:`material_bsdf`) on the validation
plane of :mod:`neubtf_mi.evaluate.validate` (orthographic camera, sun, direct light),
each as seconds and as a ratio to a grey ``diffuse`` on the same plane.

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


# ----------------------------------------------------------------------------- materials

def material_kind(path) -> str:
    """``"neural"`` (a ``neubtf`` weights file), ``"table"`` (a ``btftable`` file) or
    ``"pbr"`` (a ``fit-pbr`` folder, or its ``material.xml``); anything else raises
    ``ValueError`` naming the file."""
    from ..data.btf_table import is_table_file
    path = Path(path)
    if (path / "material.xml").is_file() or path.suffix == ".xml" and path.is_file():
        return "pbr"
    if path.suffix == ".npz" and path.is_file():
        return "table" if is_table_file(path) else "neural"
    raise ValueError(f"{path}: not a material (a neubtf weights .npz, a btftable .npz, or "
                     "a fit-pbr folder with material.xml)")


def material_bsdf(path, kind: str | None = None) -> dict:
    """The plane's BSDF dict of the material at ``path`` (``kind``: as
    :func:`material_kind`'s, found when None); ``fit-pbr``'s through its own XML."""
    import mitsuba as mi
    path = Path(path)
    kind = kind or material_kind(path)
    if kind == "neural":
        return {"type": "neubtf", "weights": str(path), "lod": 0.0}
    if kind == "table":
        return {"type": "btftable", "filename": str(path)}
    # The plane takes a dict; a loaded BSDF goes in as a nested object (twosided: the
    # same values on the plane's front, the only side the camera sees).
    from ..bitmap_threads import bitmap_threads
    xml = path if path.suffix == ".xml" else path / "material.xml"
    with bitmap_threads():                      # the maps are EXR files
        bsdf = mi.load_file(str(xml))
    return {"type": "twosided", "material": bsdf}


#: The plane's view and light (theta, phi in degrees) of :func:`bench_materials`: those
#: of the fidelity suite's ``default`` configuration.
BENCH_VIEW, BENCH_LIGHT = (30.0, 60.0), (40.0, 210.0)


def bench_materials(materials: dict, spp: int = 16, res: int = 128, repeats: int = 3,
                    modes=("wavefront", "symbolic"), tiles: int = 4) -> dict:
    """Render time of each of ``materials`` (``{label: BSDF dict}``, e.g. from
    :func:`material_bsdf`) on the validation plane at ``res`` pixels and ``spp``, and of
    a grey diffuse on the same plane, per mode: the median of ``repeats`` renders after
    one warm-up (the kernels' compilation is not timed)."""
    import numpy as np

    from .validate import Setup, _scene, _surface, render_image
    setup = Setup(view=BENCH_VIEW, light=BENCH_LIGHT, tiles=tiles, resolution=res, spp=spp)

    def seconds(bsdf, mode):
        scene = _scene(setup, _surface(setup, bsdf, np.zeros((1, 1)), False), 0)
        return median_time(lambda: render_image(scene, setup, 1, mode), repeats)
    diffuse = {"type": "diffuse", "reflectance": {"type": "rgb", "value": [0.5] * 3}}
    results = {"spp": spp, "res": res, "view": list(BENCH_VIEW), "light": list(BENCH_LIGHT),
               "modes": {}}
    for mode in modes:
        t_diffuse = seconds(diffuse, mode)
        results["modes"][mode] = {"diffuse_s": t_diffuse, "materials": {
            label: {"seconds": (t := seconds(bsdf, mode)), "over_diffuse": t / t_diffuse}
            for label, bsdf in materials.items()}}
    return results


def format_materials(r: dict) -> str:
    modes = list(r["modes"])
    lines = [f"the validation plane at {r['res']}² and {r['spp']} spp, view {r['view']}, "
             f"light {r['light']}; seconds (ratio to diffuse on the same plane)",
             "| material | " + " | ".join(modes) + " |", "|---|" + "---|" * len(modes),
             "| diffuse | " + " | ".join(f"{r['modes'][m]['diffuse_s']:.3f} (1.00)"
                                        for m in modes) + " |"]
    for label in r["modes"][modes[0]]["materials"]:
        cells = [r["modes"][m]["materials"][label] for m in modes]
        lines.append(f"| {label} | " + " | ".join(
            f"{c['seconds']:.3f} ({c['over_diffuse']:.2f})" for c in cells) + " |")
    return "\n".join(lines)
