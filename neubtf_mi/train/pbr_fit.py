"""A normal-mapped PBR material fitted to a BTF dataset (``neubtf fit-pbr``).

What a user would pick instead of a neural BTF: per-texel maps under a stock
Mitsuba BSDF, ``normalmap`` around ``roughplastic`` (default), ``principled`` or
``roughconductor``.
The maps are fitted by Dr.Jit autodiff through the stock BSDF itself
(``mi.load_dict`` of the material, ``bsdf.eval`` on the dataset's ``(uv, wi, wo)``
queries): in ``TransportMode.Radiance``, ``eval(si.wi = view, wo = light)`` is
``f * cos(theta_light)``, the dataset's value ``B(light, view)`` itself
(docs/radiometry.md). It runs in the project's one training loop
(:func:`neubtf_mi.train.trainer.optimise`: checkpoints, Ctrl-C, exact resumption)
as the objective :class:`PBRFit`.

Parameters, per texel unless said (``H x W`` the dataset's texels; :data:`PARAMS`
holds the table):

========================  ========================  ========================  ========================
map (file in DIR)         ``roughplastic``          ``principled``            ``roughconductor``
========================  ========================  ========================  ========================
``albedo.exr`` (RGB)      ``diffuse_reflectance``   ``base_color``            ``specular_reflectance``
                                                                              (the mirror's tint)
``normal.exr`` (RGB)      ``normalmap``:            the same                  the same
                          ``(n + 1) / 2``, ``n``
                          the tangent-space normal
``specular.exr`` (grey)   ``specular_reflectance``  (none: one ``specular``   (none)
                                                    float, principled
                                                    takes no texture there)
``roughness_principled``  (none)                    ``roughness`` (its GGX    (none)
``.exr`` (grey)                                     alpha is
                                                    ``roughness ** 2``)
``roughness_alpha.exr``   (none: one GGX ``alpha``  (none)                    GGX ``alpha``
(grey)                    float, roughplastic
                          takes no texture there)
========================  ========================  ========================  ========================

Fixed parameters: ``roughplastic`` ``distribution="ggx"`` (the rest Mitsuba's
defaults); ``principled`` ``metallic=0``; ``roughconductor`` ``distribution="ggx"``,
``material="none"`` (a perfect mirror scaled by ``specular_reflectance``: the
generator's conductor, :func:`neubtf_mi.data.geometry.base_bsdf`).

The normal of a texel is ``normalize(-sx, -sy, 1)`` of two fitted slopes. Values are
clipped to their ranges in the forward pass (albedo and specular ``[0, 1]``, GGX
alpha and principled roughness ``[0.01, 1]``); the optimiser sees the raw values,
the logarithm of GGX alpha (roughplastic's and roughconductor's).
Only the finest level of detail of the data is fitted (a map is one level).

:func:`write_material` writes ``DIR/material.xml`` (the ``<bsdf>``, loadable on its
own with ``mi.load_file``) and ``DIR/scene.xml`` (the material on a unit plane under
a point light and a dim constant environment, the maps by relative path) that stock
Mitsuba renders without this package.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import drjit as dr
import mitsuba as mi
import numpy as np

from ..atomic import replace_dir, temp_dir
from ..metrics import scale_free
from ..bitmap_threads import bitmap_threads
from .batches import DatasetBatches, texel_queries
from .loss import LOSSES
from .options import SCHEDULES, Checked, learning_rate
from .trainer import Objective, Run, optimise

BSDFS = ("roughplastic", "principled", "roughconductor")
MAPS = {"albedo": "albedo.exr", "normal": "normal.exr", "specular": "specular.exr",
        "roughness": "roughness_principled.exr", "alpha": "roughness_alpha.exr"}
#: Ranges the fitted values are clipped to in the forward pass.
ALPHA_RANGE = (0.01, 1.0)


@dataclass(frozen=True)
class Param:
    """A fitted parameter of a BSDF: ``raw`` the optimiser's name for it, ``map`` the
    name of the value (and of its file in :data:`MAPS` when ``texel``), ``plugin`` the
    BSDF's parameter it drives; ``log``: fitted as the logarithm of the value."""
    raw: str
    map: str
    plugin: str
    texel: bool = True
    channels: int = 1
    init: float = 0.5
    log: bool = False
    range: tuple[float, float] = (0.0, 1.0)


_ALBEDO = dict(raw="albedo", map="albedo", channels=3)
_LOG_ALPHA = dict(raw="roughness", map="alpha", plugin="alpha", init=0.3, log=True,
                  range=ALPHA_RANGE)
#: The fitted parameters of each BSDF (the module's table).
PARAMS = {
    "roughplastic": (Param(plugin="diffuse_reflectance", **_ALBEDO),
                     Param("specular", "specular", "specular_reflectance", init=1.0),
                     Param(texel=False, **_LOG_ALPHA)),
    "principled": (Param(plugin="base_color", **_ALBEDO),
                   Param("roughness", "roughness", "roughness", range=ALPHA_RANGE),
                   Param("specular", "specular", "specular", texel=False)),
    "roughconductor": (Param(plugin="specular_reflectance", **_ALBEDO),
                       Param(**_LOG_ALPHA)),
}
#: The parameters each BSDF is given, not fitted.
FIXED = {"roughplastic": {"distribution": "ggx"},
         "principled": {"metallic": 0.0},
         "roughconductor": {"distribution": "ggx", "material": "none"}}
#: ``PBRFit.finish``'s summary of each BSDF: a map's value (one for the material) or
#: its median over the texels (``<map>_median``).
SUMMARY = {"roughplastic": ("alpha",), "principled": ("specular",),
           "roughconductor": ("alpha",)}
#: Held-out texel-image pairs of the evaluation (fixed).
EVAL_SAMPLES = 1 << 14
EVAL_SEED = 99


class PBRFitError(ValueError):
    """Bad input of ``fit-pbr``; the message names it."""


@dataclass(frozen=True)
class PBROptions(Checked):
    """How to fit: the BSDF, the budget and the schedule (the loop's)."""
    bsdf: str = "roughplastic"
    steps: int = 600
    batch_size: int = 1 << 14
    lr: float = 0.02
    lr_final: float = 0.05
    schedule: str = "cosine"
    seed: int = 0
    loss: str = "mse"
    normals: bool = True

    WHAT = "fit-pbr option"
    ERROR = PBRFitError

    def __post_init__(self):
        self.one_of("bsdf", BSDFS)
        self.positive_ints("steps", "batch_size")
        self.positive("lr")
        self.fraction("lr_final")
        self.one_of("schedule", SCHEDULES)
        self.one_of("loss", LOSSES)

    def learning_rate(self, step: int) -> float:
        return learning_rate(step, self.steps, self.lr, self.lr_final, self.schedule)


def _bitmap(data: np.ndarray, filter_type: str = "bilinear") -> dict:
    return {"type": "bitmap", "data": mi.TensorXf(np.ascontiguousarray(data, np.float32)),
            "raw": True, "filter_type": filter_type, "wrap_mode": "repeat"}


class PBRMaterial:
    """The fitted parameters (raw, as the optimiser holds them) and the stock Mitsuba
    BSDF they drive. ``values`` maps a :attr:`Param.raw` name to a flat ``mi.Float``
    of ``H*W*channels`` values (per texel) or one (:data:`PARAMS`), and ``slopes``
    [H*W*2] (with normals)."""

    def __init__(self, bsdf: str, resolution: tuple[int, int], normals: bool = True):
        self.kind, self.resolution, self.normals = bsdf, tuple(resolution), normals
        self.fitted = PARAMS[bsdf]
        n = self.resolution[0] * self.resolution[1]
        values = {p.raw: np.full(n * p.channels if p.texel else 1,
                                 math.log(p.init) if p.log else p.init)
                  for p in self.fitted}
        if normals:
            values["slopes"] = np.zeros(2 * n)
        self.values = {k: mi.Float(v.astype(np.float32)) for k, v in values.items()}
        self.bsdf = mi.load_dict(self.plugin_dict(self.maps(self.values)))
        self.params = mi.traverse(self.bsdf)

    # -- raw values -> the BSDF's parameters ----------------------------------------
    def maps(self, values) -> dict:
        """``{map name: array}`` of the BSDF's parameters from raw ``values`` (Dr.Jit
        arrays stay Dr.Jit, differentiable; numpy in, numpy out)."""
        h, w = self.resolution
        is_np = isinstance(values["albedo"], np.ndarray)
        clip, exp = (np.clip, np.exp) if is_np else (dr.clip, dr.exp)
        out = {p.map: clip(exp(values[p.raw]) if p.log else values[p.raw], *p.range)
               for p in self.fitted}
        if self.normals:
            s = values["slopes"]
            if is_np:
                s = s.reshape(-1, 2)
                n = np.stack([-s[:, 0], -s[:, 1], np.ones(len(s))], 1)
                n /= np.linalg.norm(n, axis=1, keepdims=True)
                out["normal"] = (0.5 * n + 0.5).reshape(-1)
            else:
                idx = dr.arange(mi.UInt32, h * w)
                sx = dr.gather(mi.Float, s, 2 * idx)
                sy = dr.gather(mi.Float, s, 2 * idx + 1)
                n = dr.normalize(mi.Vector3f(-sx, -sy, 1.0))
                out["normal"] = dr.ravel(0.5 * n + 0.5)
        return out

    def plugin_dict(self, maps) -> dict:
        """The ``mi.load_dict`` dictionary of the material (maps as numpy)."""
        h, w = self.resolution
        m = {k: np.asarray(v, np.float32) for k, v in maps.items()}
        inner = {"type": self.kind, **FIXED[self.kind]}
        for p in self.fitted:
            inner[p.plugin] = (_bitmap(m[p.map].reshape(h, w, p.channels)) if p.texel
                               else float(m[p.map].reshape(-1)[0]))
        if not self.normals:
            return inner
        return {"type": "normalmap", "normalmap": _bitmap(m["normal"].reshape(h, w, 3)),
                "bsdf": inner}

    def _keys(self) -> dict:
        """``{map name: mi.traverse key}`` of the fitted parameters."""
        pre = "nested_bsdf." if self.normals else ""
        keys = {p.map: pre + p.plugin + (".data" if p.texel else "") for p in self.fitted}
        if self.normals:
            keys["normal"] = "normalmap.data"
        return keys

    def write(self, values) -> None:
        """The BSDF's parameters from raw ``values`` (differentiable), then update."""
        maps = self.maps(values)
        for name, key in self._keys().items():
            current = self.params[key]
            v = maps[name]
            self.params[key] = type(current)(v, current.shape) if isinstance(
                current, mi.TensorXf) else v
        self.params.update()

    def eval(self, uv, wi, wo):
        """The material's ``B(light = wi, view = wo)`` at ``uv`` (Radiance mode:
        ``eval(si.wi = view, wo = light)``)."""
        si = dr.zeros(mi.SurfaceInteraction3f, dr.width(uv))
        si.uv = uv
        si.wi = wo
        si.n = mi.Normal3f(0, 0, 1)
        si.sh_frame = mi.Frame3f(mi.Vector3f(1, 0, 0), mi.Vector3f(0, 1, 0),
                                 mi.Normal3f(0, 0, 1))
        si.dp_du, si.dp_dv = mi.Vector3f(1, 0, 0), mi.Vector3f(0, 1, 0)
        return self.bsdf.eval(mi.BSDFContext(), si, wi)

    def numpy_maps(self) -> dict:
        """The fitted maps as numpy (the BSDF's parameter values)."""
        return {k: np.asarray(dr.detach(v).numpy() if hasattr(v, "numpy") else v, np.float32)
                for k, v in self.maps(self.values).items()}


class PBRFit(Objective):
    """The objective: ``material`` (a :class:`PBRMaterial`) fitted to ``dataset``'s
    training images of the finest level; evaluation: the scale-free relative RMSE
    on held-out texels (:func:`neubtf_mi.metrics.scale_free`)."""

    name = "fit pbr"
    checkpoint_tag = "pbr"
    metrics = ("rel_rmse",)

    def __init__(self, dataset, options: PBROptions):
        self.dataset, self.options = dataset, options
        self.steps = options.steps
        finest = min(dataset.lods)
        lod = np.asarray(dataset.lod)
        train = np.asarray(dataset.train_indices)
        train = train[lod[train] == finest]
        if len(train) == 0:
            raise PBRFitError(f"{dataset.path}: no training images at its finest level")
        self.material = self.model = PBRMaterial(options.bsdf, dataset.resolution,
                                                 options.normals)
        self.batches = DatasetBatches(dataset, options.batch_size, options.seed,
                                      indices=train)
        self.loss_fn = LOSSES[options.loss]
        self.opt = dr.opt.Adam(lr=options.lr)
        for key, value in self.material.values.items():
            self.opt[key] = value
        test = np.asarray(dataset.test_indices)
        test = test[lod[test] == finest] if len(test) else train
        rng = np.random.default_rng(EVAL_SEED)
        h, w = dataset.resolution
        pick = rng.integers(len(test) * h * w, size=min(EVAL_SAMPLES, len(test) * h * w))
        img, tex = np.divmod(pick, h * w)
        uv, wi, wo, _, rgb = texel_queries(dataset, test[img], tex)
        self.held = (mi.Point2f(*uv.T), mi.Vector3f(*np.asarray(wi, np.float32).T),
                     mi.Vector3f(*np.asarray(wo, np.float32).T), rgb)
        self.identity = {"objective": "pbr", "config": {"bsdf": options.bsdf,
                                                        "normals": options.normals,
                                                        "resolution": list(dataset.resolution)},
                         "run": {"options": options.to_dict(),
                                 "dataset": Path(dataset.path).resolve().name}}

    def learning_rate(self, step: int) -> float:
        return self.options.learning_rate(step)

    def step(self, step: int):
        batch = self.batches(step)
        self.material.write(self.opt)
        pred = self.material.eval(batch.uv, batch.wi, batch.wo)
        loss = self.loss_fn(pred, batch.rgb, batch.wi)
        dr.backward(loss)
        self.opt.step()
        return loss

    def sync(self) -> None:
        for key in self.material.values:
            self.material.values[key] = mi.Float(dr.detach(self.opt[key]))
        with dr.suspend_grad():
            self.material.write(self.material.values)

    def evaluate(self) -> dict:
        self.sync()
        uv, wi, wo, rgb = self.held
        with dr.suspend_grad():
            pred = np.array(self.material.eval(uv, wi, wo)).T
        return {"rel_rmse": scale_free(pred, rgb)["rel_rmse"]}

    def postfix(self, history: dict) -> dict:
        e = history.get("rel_rmse")
        return {"held-out rel. RMSE": f"{e[-1][1]:.4f}" if e else "-"}

    def finish(self, run: Run) -> dict:
        e = run.history.get("rel_rmse")
        maps = self.material.numpy_maps()
        summary = {"bsdf": self.options.bsdf}
        texel = {p.map: p.texel for p in self.material.fitted}
        for name in SUMMARY[self.options.bsdf]:
            if texel[name]:
                summary[name + "_median"] = float(np.median(maps[name]))
            else:
                summary[name] = float(maps[name][0])
        return {"fitted_by": "neubtf fit-pbr", "options": self.options.to_dict(),
                "dataset": Path(self.dataset.path).resolve().name,
                "material": self.dataset.meta.get("material"),
                "heldout_rel_rmse": e[-1][1] if e else None, **summary,
                "seconds": round(run.elapsed, 3), "resumed_from": run.start or None}

    def save(self, output, info: dict) -> None:
        write_material(self.material, output, info)


# ----------------------------------------------------------------------------- export

def _texture(name: str, filename: str, pad: str) -> str:
    return (f'{pad}<texture type="bitmap" name="{name}">\n'
            f'{pad}    <string name="filename" value="{filename}"/>\n'
            f'{pad}    <boolean name="raw" value="true"/>\n'
            f'{pad}    <string name="filter_type" value="bilinear"/>\n'
            f'{pad}</texture>\n')


def _value(name: str, value, pad: str) -> str:
    kind = "string" if isinstance(value, str) else "float"
    text = value if isinstance(value, str) else f"{float(value):.6g}"
    return f'{pad}<{kind} name="{name}" value="{text}"/>\n'


def material_xml(material: PBRMaterial, maps: dict, pad: str = "", root: bool = True) -> str:
    """The ``<bsdf>`` element of the fitted material, the maps by the names of
    :data:`MAPS` relative to the XML file."""
    version = ' version="3.0.0"' if root else ""
    inner_pad = pad + ("    " if material.normals else "")
    body = f'{inner_pad}<bsdf type="{material.kind}"{"" if material.normals else version}>\n'
    body += "".join(_value(k, v, inner_pad + "    ") for k, v in FIXED[material.kind].items())
    for p in material.fitted:
        body += (_texture(p.plugin, MAPS[p.map], inner_pad + "    ") if p.texel
                 else _value(p.plugin, maps[p.map][0], inner_pad + "    "))
    body += f"{inner_pad}</bsdf>\n"
    if not material.normals:
        return body
    return (f'{pad}<bsdf type="normalmap"{version}>\n'
            + _texture("normalmap", MAPS["normal"], pad + "    ") + body + f"{pad}</bsdf>\n")


SCENE = """<scene version="3.0.0">
    <!-- fitted by neubtf fit-pbr; stock Mitsuba only: mitsuba scene.xml -->
    <default name="spp" value="64"/>
    <default name="res" value="256"/>
    <integrator type="path"><integer name="max_depth" value="3"/></integrator>
    <sensor type="perspective">
        <float name="fov" value="35"/>
        <transform name="to_world"><lookat origin="0, -2.6, 2.2" target="0, 0, 0" up="0, 0, 1"/></transform>
        <sampler type="independent"><integer name="sample_count" value="$spp"/></sampler>
        <film type="hdrfilm"><integer name="width" value="$res"/><integer name="height" value="$res"/></film>
    </sensor>
    <emitter type="point">
        <point name="position" x="1.2" y="-0.6" z="1.6"/>
        <rgb name="intensity" value="3"/>
    </emitter>
    <emitter type="constant"><rgb name="radiance" value="0.1"/></emitter>
    <shape type="rectangle">
        <transform name="to_world"><scale x="1" y="1"/></transform>
{bsdf}    </shape>
</scene>
"""


def write_material(material: PBRMaterial, out_dir, info: dict | None = None) -> Path:
    """``out_dir`` with the maps (EXR), ``material.xml``, ``scene.xml`` and
    ``fit.json`` (``info``), atomically (a temporary folder moved into place)."""
    out_dir = Path(out_dir)
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    h, w = material.resolution
    maps = material.numpy_maps()
    tmp = temp_dir(out_dir)
    try:
        def exr(name, array, channels):
            bitmap = mi.Bitmap(np.ascontiguousarray(array.reshape(h, w, channels), np.float32),
                               mi.Bitmap.PixelFormat.RGB if channels == 3 else
                               mi.Bitmap.PixelFormat.Y)
            with bitmap_threads():
                bitmap.write(str(tmp / MAPS[name]))
        for p in material.fitted:
            if p.texel:
                exr(p.map, maps[p.map], p.channels)
        if material.normals:
            exr("normal", maps["normal"], 3)
        (tmp / "material.xml").write_text(material_xml(material, maps))
        (tmp / "scene.xml").write_text(
            SCENE.replace("{bsdf}", material_xml(material, maps, pad="        ", root=False)))
        (tmp / "fit.json").write_text(json.dumps(info or {}, indent=1))
    except BaseException:
        import shutil
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return replace_dir(tmp, out_dir)


def fit_pbr(dataset, options: PBROptions | None = None, *, output=None, resume="auto",
            eval_every: int = 100, checkpoint_every: int = 100, progress: bool = False,
            callback=None):
    """Fit a :class:`PBRMaterial` to ``dataset``: :class:`PBRFit` run by
    :func:`~neubtf_mi.train.trainer.optimise`; ``output`` the folder
    :func:`write_material` writes (its checkpoint ``<output>.pbr.ckpt.npz``)."""
    from ..variant import ensure_variant
    ensure_variant()
    return optimise(PBRFit(dataset, options or PBROptions()), output=output, resume=resume,
                    eval_every=eval_every, checkpoint_every=checkpoint_every,
                    progress=progress, callback=callback)
