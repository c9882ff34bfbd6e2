"""The viewer page: one self-contained HTML file, weights and code embedded.

The page makes no request: the materials (the generated GLSL and its arrays,
:mod:`.shader`), the viewer's JavaScript (``app.js``) and the view's GLSL
(``view.glsl``) are inlined; there is no font, image, script or style from
anywhere else. Arrays travel as base64 of little-endian float32 (float16 for
the held-out images of ``--data``).
"""

from __future__ import annotations

import base64
import html
import json
from pathlib import Path

import numpy as np

from ...atomic import atomic_write_text
from ...model.weights import read
from . import shader

HERE = Path(__file__).resolve().parent
#: The canvas size a page opens with (pixels).
DEFAULT_SIZE = (640, 480)


def _b64(a: np.ndarray, dtype=np.float32) -> str:
    return base64.b64encode(np.ascontiguousarray(a, dtype=np.dtype(dtype).newbyteorder("<"))
                            .tobytes()).decode("ascii")


def _summary(name: str, config: dict, floats: int) -> str:
    mode = shader.pyramid_mode(config)
    effects = [e for e, on in (("parallax", config["parallax"]),
                               ("visibility module", shader.visibility_module(config)),
                               ("analytic lobe", config.get("lobe"))) if on]
    return (f"{name}: {config['activation']} + {mode}, {config['levels']} levels of "
            f"{config['channels']} channels from {config['resolution']}², MLPs "
            f"{config['depth']} × {config['hidden']}, angular {config['angular']}"
            f"{', ' + ', '.join(effects) if effects else ''}; {floats * 4 / 1e6:.3f} MB")


def material_record(path) -> dict:
    """One material of the page: its shader and arrays, from a weights file.

    Raises :class:`~neubtf_mi.model.weights.WeightsError` (one line, naming the
    file) for anything that is not a readable weights file of this version, and
    :class:`~.shader.ShaderError` for one the viewer cannot hold.
    """
    path = Path(path)
    header, arrays = read(path)
    config = header["config"].to_dict()
    try:
        layout = shader.Layout(config)
    except shader.ShaderError as exc:
        raise shader.ShaderError(f"{path}: {exc}") from None
    data = shader.network_arrays(layout, arrays)
    width, height = data["texture_size"]
    btf_floats = sum(a.size for k, a in arrays.items() if not k.startswith("sampler."))
    return {
        "name": path.stem,
        "config": {**config, "pyramid_mode": shader.pyramid_mode(config),
                   "visibility": bool(shader.visibility_module(config)),
                   "lobe": bool(config.get("lobe"))},
        "lod_range": [float(x) for x in header["lod_range"]],
        "summary": _summary(path.stem, config, btf_floats),
        "shader": shader.network_glsl(layout),
        "texture": {"width": width, "height": height, "data": _b64(data["texture"])},
        "blocks": [_b64(b) for b in data["blocks"]],
        "bias": _b64(data["bias"]),
    }


def build_page(weights: list, heldout: dict | None = None,
               size: tuple[int, int] = DEFAULT_SIZE) -> str:
    """The HTML of a viewer of the weights files ``weights`` (one or more).

    ``heldout``: :func:`neubtf_mi.render.viewer.heldout.heldout_record` of a dataset,
    shown beside the network; None for none.
    """
    if not weights:
        raise ValueError("no weights file given")
    data = {"materials": [material_record(p) for p in weights],
            "view": (HERE / "view.glsl").read_text(), "heldout": heldout}
    # "</" may not appear inside a <script> element: JSON allows "<\/".
    blob = json.dumps(data, separators=(",", ":")).replace("</", "<\\/")
    names = ", ".join(Path(p).stem for p in weights)
    template = (HERE / "page.html").read_text()
    return (template.replace("{{TITLE}}", html.escape(f"neubtf view: {names}"))
            .replace("{{WIDTH}}", str(int(size[0]))).replace("{{HEIGHT}}", str(int(size[1])))
            .replace("{{DATA}}", blob).replace("{{APP}}", (HERE / "app.js").read_text()))


def write_page(out, weights: list, heldout: dict | None = None,
               size: tuple[int, int] = DEFAULT_SIZE) -> Path:
    """Build the page and write it to ``out`` atomically."""
    text = build_page(weights, heldout, size)
    return atomic_write_text(Path(out), text)
