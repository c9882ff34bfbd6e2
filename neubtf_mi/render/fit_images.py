"""Fitting a neural BTF to images: inverse rendering through Mitsuba's ``prb``.

    from neubtf_mi.render.fit_images import FitOptions, Target, fit_images
    result = fit_images(model, [Target(scene, image)], FitOptions(steps=200),
                        output="fitted.npz")

Each :class:`Target` is a loaded scene (its first sensor, its lights, a surface
with a ``neubtf`` BSDF; other objects allowed) and the image that sensor should
see (linear RGB radiance, ``[height, width, 3]``, the film's size), optionally
with a mask of the pixels that count. The scenes' ``neubtf`` BSDFs must hold a
material of ``model``'s configuration (``model`` itself through
:func:`~neubtf_mi.render.bsdf.in_memory`, or any file of that configuration);
each step writes the optimiser's values into them (``mi.traverse``), so every
scene renders the one material being fitted.

:class:`ImageFit` is the objective that the one training loop
(:func:`neubtf_mi.train.trainer.optimise`) runs, with its progress bar,
checkpoints, Ctrl-C and exact resumption (at one thread: the backward's
scatter-adds are atomic). Step ``k``:

* draws ``images_per_step`` of the targets, a function of ``(seed, k)``;
* renders each with ``options.integrator`` (``neubtf_path`` by default, with
  ``options.max_depth``; any of Mitsuba's differentiable integrators, e.g.
  ``prb``; ``"scene"``: the scene's own, which must be one of them). Under
  ``neubtf_path`` with at least 2 spp and each half within ``max_paths``
  (:meth:`ImageFit.crossed`), the samples are traced once, in two halves with
  AD, each half's loss derivative paired with the other half's image
  derivative (:meth:`ImageFit.crossed_halves`: unbiased for the squared error,
  as ``mi.render``'s separate image and gradient renders are). Otherwise
  through ``mi.render(scene, params, spp=spp, seed=...)``, in passes of at most
  ``max_paths`` camera paths (the image is the spp-weighted mean of the passes;
  the memory of a pass is bounded, the backward runs pass by pass);
* takes ``options.loss`` (:data:`neubtf_mi.train.loss.LOSSES`: the poster's
  ``MAE + 10 MSE`` or ``mse``, in linear radiance) over the masked pixels,
  plus the *hinge* (:func:`hinge_loss`): the renderer clamps the network's
  output at 0 (``NeuralBTF.reflectance``), which has no gradient below 0, so an
  output that starts or falls negative would stay black whatever the image
  says. The hinge pushes negative raw outputs up to 0 at random queries; it is
  0 wherever the output is >= 0 and never changes a render (a negative output
  and 0 render alike), so it costs the image loss nothing;
* one Adam step on the parameters ``options.fit`` selects: ``all``, the
  ``pyramids`` (``<module>.pyramid``) or the ``mlps`` (``<module>.mlp``).

The weights stay in buffers with gradients enabled, so under ``prb`` the BSDF
keeps the matvec inside Mitsuba's symbolic calls (:mod:`neubtf_mi.model.mlp`,
"literal weights"): one kernel serves every step. Every write marks the BSDF's
parameters dirty, so its literal copies follow (symbolic renders after the fit
show the fitted weights). The evaluation (``image_loss``) is
the image loss of every target at a fixed seed; the output is the material's
weights file, without a learned sampler (it was trained for the BTF before
the fit: ``neubtf train-sampler`` trains one for the fitted BTF).
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path

import drjit as dr
import mitsuba as mi
import numpy as np

from ..model import config_name
from ..seeds import SEED_STRIDE
from ..train.batches import batch_rng
from ..train.loss import LOSSES
from ..train.sampler_fit import material_digest
from ..train.options import FIT_CHOICES, FitOptions
from ..train.trainer import Objective, Run, TrainResult, optimise
from .integrator import PLUGIN_NAME, NeuBTFPath
from .passes import film_pixels

#: The evaluation's seed (fixed: the same renders at every evaluation).
EVAL_SEED = 1_000_003


class FitError(ValueError):
    """A scene or image cannot be fitted (one line, naming the file or parameter)."""


def neubtf_prefixes(scene) -> list[str]:
    """The ``mi.traverse`` key prefixes of every ``neubtf`` BSDF of ``scene``
    (``"plane.bsdf."``, ``"mat."``, ...), in key order."""
    out = []
    for key in mi.traverse(scene).keys():
        if key.endswith("decoder.mlp"):
            out.append(key[:-len("decoder.mlp")])
    return out


def bsdf_names(prefixes) -> list[str]:
    """What ``--bsdf-id`` names: each prefix without its trailing dot."""
    return [p[:-1] for p in prefixes]


def choose_bsdf(scene, where: str, bsdf_id: str | None = None) -> str:
    """The traverse prefix of the ``neubtf`` BSDF of ``scene`` to fit (``where`` names
    the scene in errors): the only one, or the one ``bsdf_id`` names."""
    prefixes = neubtf_prefixes(scene)
    names = bsdf_names(prefixes)
    if not prefixes:
        raise FitError(f"{where}: the scene has no neubtf BSDF to fit")
    if bsdf_id is None:
        if len(prefixes) > 1:
            raise FitError(f"{where}: the scene has {len(prefixes)} neubtf BSDFs "
                           f"({', '.join(names)}); name the one to fit with --bsdf-id")
        return prefixes[0]
    for p, name in zip(prefixes, names):
        if bsdf_id in (name, name.split(".")[0]):
            return p
    raise FitError(f"{where}: --bsdf-id {bsdf_id!r} names no neubtf BSDF of the scene "
                   f"(it has {', '.join(names)})")


@dataclass
class Target:
    """A scene, the image its first sensor should see (linear RGB ``[h, w, 3]``),
    and optionally a mask (``[h, w]``, True where a pixel counts). ``name`` is used
    in errors (e.g. the image's file). ``bsdf``: the traverse prefix of the
    ``neubtf`` BSDF to fit (None: :func:`choose_bsdf`, which requires exactly one)."""
    scene: object
    image: np.ndarray
    mask: np.ndarray | None = None
    name: str = "image"
    bsdf: str | None = None

    def check(self) -> None:
        """Raise :class:`FitError` on a bad image or mask (one line, naming it)."""
        img = np.asarray(self.image)
        if img.ndim != 3 or img.shape[2] != 3:
            raise FitError(f"{self.name}: expected an RGB image [height, width, 3], "
                           f"got shape {img.shape}")
        if not np.isfinite(img).all():
            bad = int((~np.isfinite(img)).any(axis=2).sum())
            raise FitError(f"{self.name}: {bad} pixels are NaN or infinite")
        sensors = self.scene.sensors()
        if not sensors:
            raise FitError(f"{self.name}: its scene has no sensor")
        w, h = (int(x) for x in sensors[0].film().crop_size())
        if img.shape[:2] != (h, w):
            raise FitError(f"{self.name}: image is {img.shape[1]} x {img.shape[0]} pixels, "
                           f"its scene's film {w} x {h}")
        if self.mask is not None:
            mask = np.asarray(self.mask)
            if mask.shape != (h, w):
                raise FitError(f"{self.name}: mask has shape {mask.shape}, the image "
                               f"{(h, w)}")
            if not mask.any():
                raise FitError(f"{self.name}: the mask selects no pixel")
        if self.bsdf is None:
            self.bsdf = choose_bsdf(self.scene, self.name)

    def check_integrator(self) -> None:
        """Raise :class:`FitError` if the scene's own integrator is not differentiable."""
        if not is_differentiable(self.scene.integrator()):
            raise FitError(f"{self.name}: its scene's integrator is not differentiable "
                           "(fit with a differentiable one instead of the scene's)")


def hinge_loss(model, seed: int, step: int, queries: int):
    """``mean(|n| + 10 n^2)`` of ``n = min(raw output, 0)`` at ``queries`` random
    ``(uv, light, view, lod)`` of step ``step``: 0 wherever the network's output
    is >= 0 (module doc)."""
    nxt = batch_rng(seed + 2 * SEED_STRIDE, step, queries).next_float32
    uv = mi.Point2f(nxt(), nxt())
    light = mi.warp.square_to_cosine_hemisphere(mi.Point2f(nxt(), nxt()))
    view = mi.warp.square_to_uniform_hemisphere(mi.Point2f(nxt(), nxt()))
    lo, hi = model.lod_range
    lod = lo if hi == lo else dr.fma(hi - lo, nxt(), lo)
    raw = model.query(uv, light, view, lod) / dr.maximum(light.z, 1e-3)
    neg = dr.minimum(raw, 0.0)
    return dr.mean(dr.sum(-neg + 10.0 * dr.square(neg)) / 3.0)


def is_differentiable(integrator) -> bool:
    """Whether ``integrator`` is one of Mitsuba's differentiable (Python AD) integrators."""
    from mitsuba.python.ad.integrators.common import ADIntegrator
    return isinstance(integrator, ADIntegrator)


def differentiable_integrator(name: str, max_depth: int, max_paths: int = 1 << 20):
    """The integrator plugin ``name`` with ``max_depth`` (``neubtf_path``: and
    ``max_paths``); :class:`FitError` if it does not load or is not differentiable."""
    props = {"type": name, "max_depth": max_depth}
    if name == PLUGIN_NAME:
        props["max_paths"] = max_paths
    try:
        integrator = mi.load_dict(props)
    except Exception as exc:  # Mitsuba's own message, first line
        raise FitError(f"--integrator {name!r}: {str(exc).splitlines()[0]}") from None
    if not is_differentiable(integrator):
        raise FitError(f"--integrator {name!r} is not differentiable (use prb, "
                       "prb_projective, direct_projective, ...)")
    return integrator


class ImageFit(Objective):
    """The objective of fitting ``model`` (a :class:`NeuralBTF`) to ``targets``
    (:class:`Target`), module doc. ``info``: the output's ``info`` besides
    ``info["image_fit"]`` (default: the model's own)."""

    name = "fit images"
    metrics = ("image_loss",)

    def __init__(self, model, targets: list, options: FitOptions, info: dict | None = None):
        if not targets:
            raise FitError("no images to fit")
        self.model, self.targets, self.options = model, list(targets), options
        self.steps = options.steps
        self.base_info = {k: v for k, v in (info if info is not None else
                                             getattr(model, "info", {}) or {}).items()
                          if k not in ("sampler", "sampler_refused", "image_fit")}
        self.loss_fn = LOSSES[options.loss]
        suffixes = FIT_CHOICES[options.fit]
        self.keys = [k for k in model.params() if k.endswith(suffixes)]
        self.arrays = model.params()
        self.opt = dr.opt.Adam(lr=options.lr)
        for key in self.keys:
            self.opt[key] = model.params()[key]
        self.scene_params = []
        self.integrator = (None if options.integrator == "scene" else
                           differentiable_integrator(options.integrator, options.max_depth,
                                                     options.max_paths))
        digest = hashlib.sha256()
        for t in self.targets:
            t.check()
            if self.integrator is None:
                t.check_integrator()
            params = mi.traverse(t.scene)
            for key, value in model.params().items():
                theirs = params[t.bsdf + key]
                if dr.width(theirs) != dr.width(value):
                    raise FitError(f"{t.name}: its scene's neubtf BSDF {t.bsdf[:-1]!r} holds "
                                   f"a material of another configuration than the one fitted "
                                   f"({key}: {dr.width(theirs)} values, not {dr.width(value)})")
            self.scene_params.append(params)
            img = np.ascontiguousarray(t.image, np.float32)
            digest.update(img.tobytes())
            pixels = np.arange(img.shape[0] * img.shape[1], dtype=np.uint32)
            if t.mask is not None:
                pixels = pixels[np.asarray(t.mask).reshape(-1).astype(bool)]
                digest.update(pixels.tobytes())
            t._pixels = mi.UInt32(pixels)
            t._target = dr.gather(mi.Color3f, dr.unravel(mi.Color3f, mi.Float(img.reshape(-1))),
                                  t._pixels)
        self.identity = {"objective": "images", "config": model.cfg.to_dict(),
                         "run": {"options": options.to_dict(),
                                 "material": material_digest(model),
                                 "images": digest.hexdigest()}}
        self.write_scenes()

    # -- the step ---------------------------------------------------------------
    def learning_rate(self, step: int) -> float:
        return self.options.learning_rate(step)

    def chosen(self, step: int) -> list[int]:
        """The targets step ``step`` renders: a function of ``(seed, step)`` only."""
        n = len(self.targets)
        m = min(self.options.images_per_step, n)
        if m == n:
            return list(range(n))
        rng = np.random.default_rng([self.options.seed, step])
        return sorted(int(i) for i in rng.choice(n, m, replace=False))

    def write_scenes(self, only=None) -> None:
        """The optimiser's current values into the model and the scenes' BSDFs
        (``only``: those targets' scenes), in place: the arrays ``traverse`` handed
        out stay the ones the BSDFs read (a scene holding ``model`` itself is
        written with it)."""
        self.sync()
        for i in (range(len(self.targets)) if only is None else only):
            self.write_scene(i, self.opt)

    def write_scene(self, i: int, values) -> None:
        """``values[key]`` into target ``i``'s BSDF, for every fitted key."""
        t, params = self.targets[i], self.scene_params[i]
        for key in self.keys:
            params[t.bsdf + key] = values[key]
            # Dirty even where the values are there already (a scene holding the
            # model itself: the assignment is then a no-op): update() must reach
            # parameters_changed, which refreshes the BSDF's literal weights
            # (model/mlp.py), or a symbolic render would use old ones.
            params.set_dirty(t.bsdf + key)
        params.update()

    def render(self, i: int, seed: int):
        """Target ``i`` rendered at ``seed`` in passes of at most ``max_paths`` paths."""
        t, params, o = self.targets[i], self.scene_params[i], self.options
        w, h = (int(x) for x in t.scene.sensors()[0].film().crop_size())
        per_pass = max(1, min(o.spp, o.max_paths // (w * h)))
        image, left, k = None, o.spp, 0
        while left > 0:
            spp = min(per_pass, left)
            img = mi.render(t.scene, params, spp=spp, seed=seed + k * SEED_STRIDE,
                            integrator=self.integrator)
            part = img * (spp / o.spp)
            image = part if image is None else image + part
            dr.eval(image)
            left, k = left - spp, k + 1
        return image

    def image_loss(self, i: int, image):
        t = self.targets[i]
        pred = dr.gather(mi.Color3f, dr.unravel(mi.Color3f, image.array), t._pixels)
        return self.loss_fn(pred, t._target)

    def integrator_of(self, i: int):
        return self.integrator or self.targets[i].scene.integrator()

    def crossed(self, i: int) -> bool:
        """Whether target ``i``'s step traces its samples once, in two halves that
        estimate each other's loss gradient (module doc): under ``neubtf_path``,
        with at least 2 spp and each half within ``max_paths``."""
        o, sensor = self.options, self.targets[i].scene.sensors()[0]
        return (isinstance(self.integrator_of(i), NeuBTFPath) and o.spp >= 2
                and film_pixels(sensor) * ((o.spp + 1) // 2) <= o.max_paths)

    def loss_gradient(self, i: int, image):
        """``d loss / d image`` at ``image`` (detached): the loss's own derivative."""
        x = dr.detach(image)
        dr.enable_grad(x)
        dr.backward(self.image_loss(i, x))
        return dr.grad(x)

    def crossed_halves(self, i: int, seed: int):
        """``(loss of the step's image, surrogate)`` of target ``i`` (:meth:`crossed`):
        the gradient of ``surrogate`` is ``(g(I_a) . dI_b + g(I_b) . dI_a) / 2``,
        ``g`` the loss's derivative, ``I_a``, ``I_b`` the two halves' images."""
        t, n = self.targets[i], self.options.spp
        integrator, sensor = self.integrator_of(i), t.scene.sensors()[0]
        counts = (n // 2, n - n // 2)
        halves = [integrator.trace(t.scene, sensor, seed, k, m, n)
                  for k, m in enumerate(counts)]
        g = [self.loss_gradient(i, img) for img in halves]
        surrogate = 0.5 * (dr.sum(g[0].array * halves[1].array)
                           + dr.sum(g[1].array * halves[0].array))
        image = sum(dr.detach(img) * (m / n) for img, m in zip(halves, counts))
        return self.image_loss(i, image), surrogate

    def step(self, step: int):
        picks = self.chosen(step)
        self.write_scenes(picks)
        seed = (self.options.seed * 1_000_003 + step) % (1 << 31)
        loss, total = 0.0, 0.0
        for i in picks:
            s = (seed * len(self.targets) + i) % (1 << 31)
            if self.crossed(i):
                value, surrogate = self.crossed_halves(i, s)
            else:
                value = surrogate = self.image_loss(i, self.render(i, s))
            loss = loss + value / len(picks)
            total = total + surrogate / len(picks)
        if self.options.hinge_queries:
            total = total + hinge_loss(self.model, self.options.seed, step,
                                       self.options.hinge_queries)
        dr.backward(total)
        self.opt.step()
        return dr.detach(loss)

    def evaluate(self) -> dict:
        self.write_scenes()
        with dr.suspend_grad():
            loss = sum(float(self.image_loss(i, self.render(i, EVAL_SEED + i))[0])
                       for i in range(len(self.targets)))
        return {"image_loss": loss / len(self.targets)}

    def sync(self) -> None:
        # In place (not NeuralBTF.set_params, which points the pyramids at new
        # arrays): scenes that render ``model`` itself hold its arrays.
        for key in self.keys:
            mi.set_property(self.arrays[key], self.opt[key])

    def finish(self, run: Run) -> dict:
        # the fitted values, detached: renders of the model use its literal weights
        # again, refreshed in every scene's BSDF (as in write_scenes)
        for key in self.keys:
            mi.set_property(self.arrays[key], dr.detach(self.opt[key]))
        for i in range(len(self.targets)):
            self.write_scene(i, self.arrays)
        dropped = self.model.sampler is not None
        self.model.sampler = None
        loss, ev = run.history["loss"], run.history.get("image_loss")
        record = {"fitted_by": "neubtf fit-images", "options": self.options.to_dict(),
                  "images": [t.name for t in self.targets],
                  "config_name": config_name(self.model.cfg),
                  "final_loss": loss[-1][1] if loss else None,
                  "image_loss": ev[-1][1] if ev else None,
                  "sampler_dropped": dropped,
                  "seconds": round(run.elapsed, 3),
                  "steps_per_s": round(self.steps / max(run.elapsed, 1e-9), 3),
                  "resumed_from": run.start or None}
        self.model.info = {**self.base_info, "image_fit": record}
        return self.model.info


def fit_images(model, targets: list, options: FitOptions | None = None, *, output=None,
               resume="auto", eval_every: int = 50, checkpoint_every: int = 50,
               progress: bool = False, callback=None, info: dict | None = None) -> TrainResult:
    """Fit ``model`` (a :class:`NeuralBTF`, changed in place) to ``targets``
    (:class:`Target`): :class:`ImageFit` run by :func:`~neubtf_mi.train.trainer.optimise`.

    output
        weights file to write at the end (atomic; no sampler; ``info["image_fit"]``
        records the fit); its checkpoint is ``<stem>.ckpt.npz``.
    resume, eval_every, checkpoint_every, progress, callback
        as for :func:`~neubtf_mi.train.trainer.optimise`.
    """
    objective = ImageFit(model, targets, options or FitOptions(), info)
    return optimise(objective, output=output, resume=resume, eval_every=eval_every,
                    checkpoint_every=checkpoint_every, progress=progress, callback=callback)


def load_target_image(path, srgb: bool = False) -> tuple[np.ndarray, np.ndarray | None]:
    """An image file as linear RGB float32 ``[h, w, 3]`` and its alpha ``[h, w]``
    (None without one): EXR/HDR/PFM as stored (linear), PNG/JPEG only with
    ``srgb`` (decoded from sRGB); a grey image is repeated into RGB."""
    from ..color import srgb_to_linear
    from ..data.images import LINEAR_SUFFIXES, read_image
    path = Path(path)
    if not path.is_file():
        raise FitError(f"{path}: no such image file")
    linear = path.suffix.lower() in LINEAR_SUFFIXES
    if not linear and not srgb:
        raise FitError(f"{path}: not a linear image (EXR, HDR, PFM); pass --srgb to "
                       "decode an sRGB-encoded PNG/JPEG to linear radiance")
    try:
        data, alpha, _ = read_image(path)
    except ValueError as exc:
        raise FitError(str(exc)) from None
    if data.shape[2] == 1:
        data = np.repeat(data, 3, axis=2)
    if data.shape[2] != 3:
        raise FitError(f"{path}: expected an RGB image, got {data.shape[2]} channels")
    return (srgb_to_linear(data) if (srgb and not linear) else data), alpha
