"""The ``neubtf`` BSDF: a trained neural BTF as a Mitsuba 3 material.

.. pluginparameters::

 * - weights
   - |string|
   - Path of the weights file (``.npz``, see ``neubtf_mi.model.weights``),
     resolved like every Mitsuba file path: relative to the scene file's folder,
     then Mitsuba's file resolver. Mitsuba 3's XML accepts no custom
     attributes, so this is a ``<string>`` child, not ``<bsdf weights=...>``.
     (Required unless a model object is passed from Python.)
 * - lod
   - |float|
   - With ``lod_mode="fixed"``: the level of detail of every lookup, log2 of
     the pixel footprint in texels of the finest pyramid level (0 = finest).
     With ``lod_mode="footprint"``: a bias added to the footprint's level
     (+1 = twice as blurry, -1 = twice as sharp). (Default: 0)
 * - lod_mode
   - |string|
   - ``footprint`` (default): a per-query level ``log2(footprint in finest
     texels) + lod`` from the uv footprint an integrator hands over in
     ``si.duv_dx``/``si.duv_dy`` (``neubtf_path`` does;
     :mod:`neubtf_mi.render.lod`). Where those are zero, as under Mitsuba's
     stock integrators, the level is ``lod``: the image is that of ``fixed``,
     at the cost of per-query level code. ``fixed``: ``lod`` for every
     lookup, resolved at trace time: no per-query level arithmetic and, in
     ``cat`` mode, levels finer than ``lod`` are never read.
 * - lod_axis
   - |string|
   - Which axis of the anisotropic footprint sets the level: ``minor``,
     ``mean`` (geometric mean) or ``major`` (default: ``mean``, measured by
     ``benchmarks/bench_lod.py``).
 * - parallax
   - |bool|
   - Run the offset (parallax) network of a material trained with parallax.
     |false| skips it (e.g. a distant wall): the decoder is looked up at the
     surface's uv. Setting |true| on a material without parallax is an error.
     (Default: whether the material has parallax)
 * - importance
   - |string|
   - How ``sample`` draws the light direction: ``learned``, the material's
     own learned density (a weights file with a sampler, ``neubtf train-sampler``;
     bins on the cosine-warped square, :mod:`neubtf_mi.model.importance_sampler`), or
     ``cosine`` (cosine-weighted hemisphere). ``learned`` on a file without a sampler is an error.
     (Default: ``learned`` when the file has a sampler, else ``cosine``)
 * - to_uv
   - |transform|
   - Transform applied to the surface's uv before the lookup, as for Mitsuba's
     ``bitmap`` texture (e.g. ``<transform name="to_uv"><scale x="4" y="4"/>
     </transform>`` tiles the material 4 × 4 times). Default: identity.
 * - weights = ``memory:<n>``
   - |string|
   - An in-memory ``NeuralBTF`` (e.g. one being trained): ``weights`` set to the
     name returned by :func:`in_memory` (Mitsuba properties cannot hold Python
     objects). ``mi.load_dict({"type": "neubtf", "weights": in_memory(model)})``.

Every level of detail, fixed or per query, is clamped to the range the
material was trained on (``lod_range`` in the weights file; ``neubtf info``
shows it): the networks never see a level their data did not cover.

Radiometry: a BTF sample is the radiance leaving toward the viewer when lit by
a distant light of unit irradiance perpendicular to the light direction, so it
already contains ``cos(theta_light)``: ``B(light, view) = rho(light, view) *
cos(theta_light)``, and the model hands over ``rho`` and the cosine separately.

Directions and transport modes: Mitsuba's ``eval(ctx, si, wo)`` returns
``f(si.wi, wo) * |cos(theta_wo)|`` of the BSDF for ``ctx.mode``.

* ``Radiance`` (``path``, ``volpath``, ``prb``, ``direct``, ...): ``si.wi``
  points to the *camera* (the BTF's view direction) and ``wo`` to the *light*,
  so ``eval = rho(wo, si.wi) * cos(theta_wo)`` is the BTF value as it is.
* ``Importance`` (``ptracer``, and any light-tracing integrator): ``si.wi``
  points to the *light* and ``wo`` to the *sensor*; ``eval`` returns the
  adjoint, ``rho(si.wi, wo) * cos(theta_wo)`` (= ``B(si.wi, wo) *
  cos(theta_wo) / cos(theta_si.wi)``, written without the division).

So in both modes ``eval = rho(light, view) * cos(theta_wo)``: only which of
``si.wi``/``wo`` is the light changes. :func:`btf_directions` is the one place
where Mitsuba's naming meets the BTF's; docs/radiometry.md derives it.

Sampling: the direction being sampled is always Mitsuba's ``wo`` (the light in
``Radiance`` mode, the view in ``Importance`` mode). ``cosine`` draws it
cosine-weighted on the upper hemisphere (as NeuMIP and the poster); ``sample``
returns the weight ``eval / pdf = rho cos(theta_wo) / (cos(theta_wo) / pi) = pi *
rho``, computed without the division, so it is bounded at grazing angles in either
mode. ``learned`` draws from the sampler's density (``N x N`` bins on the
cosine-warped square, their probabilities a row's times a column's), which keeps
a fixed share ``c`` of the plain cosine: the weight ``rho * cos / pdf`` is at most
``pi rho / c`` (:func:`~neubtf_mi.model.importance_sampler.cos_over_pdf`). ``pdf`` and ``eval_pdf``
return the density of the sampling in use. The sampler is
conditioned on the view, so it samples the light side: with
``TransportMode.Importance`` (``ptracer``), where the sampled direction is the
sensor side, the material samples the cosine whatever ``importance`` says, and
``pdf`` agrees. ``eval_pdf_sample`` serves ``eval_pdf`` and ``sample`` with one
decoder lookup and one sampler evaluation; ``neubtf_path`` reaches it. Mitsuba's
own integrators call the two, and a ``sample`` right after ``eval_pdf`` on the same
query (Mitsuba's default ``eval_pdf_sample``, under ``path``) reuses its lookup
(:mod:`neubtf_mi.render.last_query`). Both
directions must be above the surface; use Mitsuba's ``twosided`` adapter for
two-sided materials.

``traverse`` exposes ``decoder.pyramid``, ``decoder.mlp`` (and ``offset.*`` when
the material has parallax, ``visibility.*`` when it has the visibility module) as
differentiable parameters.

.. code-block:: xml

    <bsdf type="neubtf">
        <string name="weights" value="materials/bumps.npz"/>
        <float name="lod" value="0"/>          <!-- footprint lod bias -->
        <boolean name="parallax" value="false"/>
        <transform name="to_uv"><scale x="4" y="4"/></transform>
    </bsdf>
"""

from __future__ import annotations

import math
from pathlib import Path

import drjit as dr
import mitsuba as mi

from ..model import mlp
from ..model.importance_sampler import cos_over_pdf
from . import active_packets
from .last_query import LastQuery
from .lod import DEFAULT_AXIS, LOD_AXES, footprint_lod
from .uv_transform import UVTransform

PLUGIN_NAME = "neubtf"
LOD_MODES = ("footprint", "fixed")
IMPORTANCE = ("learned", "cosine")


MEMORY_PREFIX = "memory:"
_IN_MEMORY: dict = {}


def in_memory(model) -> str:
    """A ``weights`` value that makes ``neubtf`` use ``model`` directly."""
    name = f"{MEMORY_PREFIX}{id(model)}"
    _IN_MEMORY[name] = model
    return name


def btf_directions(si, wo, mode=mi.TransportMode.Radiance):
    """Mitsuba's ``(si.wi, wo)`` -> the BTF's ``(light, view)``, local frame.

    ``mode`` is ``ctx.mode``: under ``Radiance`` transport ``si.wi`` is the
    view and ``wo`` the light; under ``Importance`` (light tracing) the other
    way round. ``mode`` is a Python enum, not a traced value: the branch is
    taken once at trace time, so each mode compiles its own kernel.
    """
    if mode == mi.TransportMode.Importance:
        return si.wi, wo
    return wo, si.wi


def resolve_file(path: str, plugin: str, what: str) -> Path:
    """A plugin's file parameter resolved as Mitsuba resolves file paths (the scene file's
    folder, then Mitsuba's file resolver); FileNotFoundError naming ``plugin`` and ``what``."""
    resolved = Path(str(mi.file_resolver().resolve(path)))
    if not resolved.is_file():
        raise FileNotFoundError(
            f"{plugin}: {what} {path!r} not found (looked for {resolved}); the path is "
            "resolved relative to the scene file and Mitsuba's file resolver")
    return resolved



def diffuse_sample(wo, pdf) -> "mi.BSDFSample3f":
    """The BSDFSample3f of a sampled ``wo``: diffuse reflection, component 0, eta 1."""
    bs = dr.zeros(mi.BSDFSample3f)
    bs.wo, bs.pdf, bs.eta = wo, pdf, 1.0
    bs.sampled_type = mi.UInt32(+mi.BSDFFlags.DiffuseReflection)
    bs.sampled_component = mi.UInt32(0)
    return bs

def _zeros_eval(n):
    return dr.zeros(mi.Color3f, n)


def _zeros_pdf(n):
    return dr.zeros(mi.Float, n)


def _zeros_eval_pdf(n):
    return _zeros_eval(n), _zeros_pdf(n)


def _zeros_sample(n):
    return dr.zeros(mi.BSDFSample3f, n), _zeros_eval(n)


def _zeros_eval_pdf_sample(n):
    return _zeros_eval_pdf(n) + _zeros_sample(n)


class NeuBTF(mi.BSDF):
    """Mitsuba BSDF backed by a :class:`neubtf_mi.model.NeuralBTF` (see module doc)."""

    def __init__(self, props: mi.Properties):
        super().__init__(props)
        from ..model import weights as weights_io
        if not "weights" in props:
            raise ValueError("neubtf: the 'weights' parameter (path of a .npz weights file) "
                             "is required: <string name=\"weights\" value=\"material.npz\"/>")
        source = props.get("weights")
        if source.startswith(MEMORY_PREFIX):
            if source not in _IN_MEMORY:
                raise ValueError(f"neubtf: no in-memory model named {source!r}")
            self.model, self.weights_path = _IN_MEMORY[source], None
        else:
            self.weights_path = resolve_file(source, "neubtf", "weights file")
            self.model = weights_io.load(self.weights_path)
        self.lod_mode = str(props.get("lod_mode", "footprint"))
        if self.lod_mode not in LOD_MODES:
            raise ValueError(f"neubtf: 'lod_mode' must be one of {LOD_MODES}, "
                             f"got {self.lod_mode!r}")
        self.lod_axis = str(props.get("lod_axis", DEFAULT_AXIS))
        if self.lod_axis not in LOD_AXES:
            raise ValueError(f"neubtf: 'lod_axis' must be one of {LOD_AXES}, "
                             f"got {self.lod_axis!r}")
        lod = float(props.get("lod", 0.0))
        if not math.isfinite(lod) or (self.lod_mode == "fixed" and lod < 0):
            raise ValueError(f"neubtf: 'lod' must be a finite number"
                             f"{' >= 0 with lod_mode=fixed' if self.lod_mode == 'fixed' else ''}, "
                             f"got {lod}")
        self.lod = lod
        has_parallax = self.model.offset is not None
        self.parallax = bool(props.get("parallax", has_parallax))
        if self.parallax and not has_parallax:
            raise ValueError("neubtf: 'parallax' is true but the material was trained without "
                             "parallax (it has no offset network)")
        self.to_uv = UVTransform.from_properties(props)
        has_sampler = self.model.sampler is not None
        self.importance = str(props.get("importance", "learned" if has_sampler else "cosine"))
        if self.importance not in IMPORTANCE:
            raise ValueError(f"neubtf: 'importance' must be one of {IMPORTANCE}, "
                             f"got {self.importance!r}")
        if self.importance == "learned" and not has_sampler:
            raise ValueError("neubtf: 'importance' is 'learned' but the material has no sampler "
                             "(add one with `neubtf train-sampler`)")
        flags = (mi.BSDFFlags.DiffuseReflection | mi.BSDFFlags.FrontSide
                 | mi.BSDFFlags.SpatiallyVarying)
        self.m_components = [flags]
        self.m_flags = flags
        # eval_pdf's lookup and sampler parameters, for the sample call after it
        # (Mitsuba's default eval_pdf_sample; render/last_query.py)
        self._last = LastQuery()
        self._prepare_literals()

    def _prepare_literals(self):
        """Literal copies of the networks' weights, for Mitsuba's symbolic calls on LLVM
        (:mod:`neubtf_mi.model.mlp`, "literal weights": the same values, one compile per
        weight set, several times faster there)."""
        nets = [m.net for m in self.model.modules().values()]
        if self.model.sampler is not None:
            nets.append(self.model.sampler.net)
        for net in nets:
            mlp.prepare_literals(net)

    # -- the model query, shared by every method -----------------------------
    def _uv(self, si):
        return si.uv if self.to_uv is None else self.to_uv.point(si.uv)

    def _enabled(self, ctx, active):
        return active & ctx.is_enabled(mi.BSDFFlags.DiffuseReflection, 0)

    def _lod(self, si):
        lo, hi = self.model.lod_range
        if self.lod_mode == "fixed":
            return min(max(self.lod, lo), hi)     # a Python float: resolved at trace time
        return footprint_lod(si, self.to_uv, self.model.cfg.resolution, self.lod_axis,
                             self.lod, (lo, hi))

    def _rho(self, ctx, si, wo, active, features=None):
        """``rho(light, view)`` of the mode's directions (0 below either horizon).

        ``rho = B / cos(theta_light)`` is the model's own output (the decoder
        predicts it; the BTF value is ``rho * cos(theta_light)``), so neither
        mode divides by a cosine: at grazing light ``B -> 0`` while ``rho``
        stays the bounded, clamped-at-0 network output. ``features``: the
        decoder lookup of :meth:`_view_features`, shared with the sampler.
        """
        light, view = btf_directions(si, wo, ctx.mode)
        rho, _ = self.model.reflectance(self._uv(si), light, view, self._lod(si),
                                        self._enabled(ctx, active), parallax=self.parallax,
                                        features=features)
        return rho

    def _view_features(self, ctx, si, active):
        """The decoder's features for the view ``si.wi`` (``TransportMode.Radiance``), else None.

        In Radiance mode ``si.wi`` is the BTF's view for every ``wo`` of the call
        (btf_directions), and the features depend on the view only: one lookup
        serves every ``eval`` of the call, and the sampler.
        """
        if ctx.mode != mi.TransportMode.Radiance:
            return None
        ok = self._enabled(ctx, active) & (mi.Frame3f.cos_theta(si.wi) > 0)
        return self.model.lookup(self._uv(si), si.wi, self._lod(si), ok, self.parallax)

    def _weights(self) -> list:
        """The arrays the lookup and the sampler read (their variables change when
        they are updated)."""
        sampler = self.model.sampler
        return list(self.model.params().values()) + ([] if sampler is None
                                                     else [sampler.net["weights"]])

    def _sampler_params(self, features, si):
        """The learned sampler's parameters at this query (``sampler(features, view)``),
        or None: sample the cosine (``importance="cosine"``, or no ``features``).

        The sampler is conditioned on the view, so it samples the light side:
        only in ``TransportMode.Radiance`` (``features`` is None otherwise), where
        the sampled direction ``wo`` is the BTF's light and ``si.wi`` its view.
        """
        if self.importance != "learned" or features is None:
            return None
        # Detached: sampling carries no gradient (render/integrator.py), so a
        # differentiated render records nothing for the sampler's network.
        return self.model.sampler(dr.detach(features), si.wi)

    def _query(self, ctx, si, active):
        """``(features, params)``: the view's decoder features and the sampler's
        parameters, what ``eval_pdf``, ``sample`` and ``eval_pdf_sample`` share."""
        features = self._view_features(ctx, si, active)
        return features, self._sampler_params(features, si)

    def _pdf(self, ctx, si, wo, active, params):
        """Density of ``wo`` given ``si.wi`` (either mode): the cosine's, or with
        ``params`` (Radiance mode only: ``si.wi`` = view, ``wo`` = light) the
        learned sampler's."""
        ok = self._enabled(ctx, active) & (mi.Frame3f.cos_theta(si.wi) > 0)
        pdf = (mi.warp.square_to_cosine_hemisphere_pdf(wo) if params is None else
               self.model.sampler.pdf(params, si.wi, wo))
        return dr.select(ok & (pdf > 0), pdf, 0.0)

    def _in_active_packets(self, work, si, wo, active, zeros):
        """``work()``; inside Mitsuba's symbolic calls on LLVM, only in the packets
        with an active lane (:mod:`neubtf_mi.render.active_packets`)."""
        if not active_packets.applies(si, wo, self._weights()):
            return work()
        return active_packets.where_active(work, active, zeros(dr.width(si)))

    def _zeros_query(self, ctx, n):
        """Zeros shaped as :meth:`_query`'s ``(features, params)`` for this context."""
        if ctx.mode != mi.TransportMode.Radiance:
            return None, None
        features = [dr.zeros(mi.Float, n) for _ in range(self.model.cfg.lookup_features)]
        if self.importance != "learned":
            return features, None
        return features, self.model.sampler.zero_marginals(n)

    # -- BSDF interface ------------------------------------------------------
    def eval(self, ctx, si, wo, active=True):
        # f(si.wi, wo) |cos theta_wo| for ctx.mode: rho(light, view) cos theta_wo
        # in both modes (Radiance: B itself; Importance: the adjoint, B with
        # the light's cosine traded for the sensor side's). The model's rho is
        # 0 wherever either direction is below the horizon.
        # The features as eval_pdf and sample look them up, so that all three
        # give the same bits.
        def work():
            features = self._view_features(ctx, si, active)
            return self._rho(ctx, si, wo, active, features) * mi.Frame3f.cos_theta(wo)
        return self._in_active_packets(work, si, wo, active, _zeros_eval)

    # -- sampling: the direction being sampled is Mitsuba's wo ---------------
    # wo is the light in Radiance mode and the view in Importance mode; the
    # cosine lobe around the normal is the same either way, so pdf and sample
    # need no mode. A sampler that depends on the BTF's roles (conditioned on
    # the view, say) still samples wo given si.wi: it names the roles with
    # btf_directions(si, wo, ctx.mode), and in the mode it was not built for
    # it needs its own lobe or this cosine one.
    def pdf(self, ctx, si, wo, active=True):
        # the cosine's density needs no lookup
        if self.importance != "learned":
            return self._pdf(ctx, si, wo, active, None)
        return self._in_active_packets(
            lambda: self._pdf(ctx, si, wo, active, self._query(ctx, si, active)[1]),
            si, wo, active, _zeros_pdf)

    def eval_pdf(self, ctx, si, wo, active=True):
        def work():
            features, params = self._query(ctx, si, active)
            rho = self._rho(ctx, si, wo, active, features)
            value = rho * mi.Frame3f.cos_theta(wo), self._pdf(ctx, si, wo, active, params)
            return value, (features, params)
        value, shared = self._in_active_packets(
            work, si, wo, active, lambda n: (_zeros_eval_pdf(n), self._zeros_query(ctx, n)))
        # for the sample call right after (Mitsuba's default eval_pdf_sample)
        self._last.store(ctx, si, active, self._weights(), shared)
        return value

    def sample(self, ctx, si, sample1, sample2, active=True):
        # after eval_pdf of the same query, the weights unchanged
        shared = self._last.take(ctx, si, active, self._weights())

        def work():
            features, params = self._query(ctx, si, active) if shared is None else shared
            return self._sample(ctx, si, features, params, sample1, sample2, active)
        return self._in_active_packets(work, si, None, active, _zeros_sample)

    def eval_pdf_sample(self, ctx, si, wo, sample1, sample2, active=True):
        """``eval_pdf(wo)`` and ``sample`` in one call: one decoder lookup, one sampler MLP.

        Mitsuba's own integrators never reach a Python ``eval_pdf_sample`` (their
        vectorised call runs the C++ default, ``eval_pdf`` then ``sample``);
        ``neubtf_path`` does, through ``dr.dispatch``
        (:func:`neubtf_mi.render.integrator.eval_pdf_sample`). The result is the two
        calls' (tests/test_sampler.py). In Radiance mode the view's features serve
        the cosine's two evaluations too.
        """
        def work():
            features, params = self._query(ctx, si, active)
            value = self._rho(ctx, si, wo, active, features) * mi.Frame3f.cos_theta(wo)
            pdf = self._pdf(ctx, si, wo, active, params)
            bs, weight = self._sample(ctx, si, features, params, sample1, sample2, active)
            return value, pdf, bs, weight
        return self._in_active_packets(work, si, wo, active, _zeros_eval_pdf_sample)

    def _sample(self, ctx, si, features, params, sample1, sample2, active):
        """``sample``, given the query's decoder ``features`` (or None) and the sampler's
        ``params`` (None: the cosine)."""
        if params is not None:
            return self._sample_learned(ctx, si, features, params, sample1, sample2, active)
        wo = mi.warp.square_to_cosine_hemisphere(sample2)
        pdf = self._pdf(ctx, si, wo, active, None)
        bs = diffuse_sample(wo, pdf)
        rho = self._rho(ctx, si, wo, active & (pdf > 0), features)
        # eval / pdf = rho cos(theta_wo) / (cos(theta_wo) / pi) = pi rho in
        # either mode, without dividing by a cosine near 0.
        return bs, dr.select(pdf > 0, rho * math.pi, 0.0)

    def _sample_learned(self, ctx, si, features, params, sample1, sample2, active):
        sampler = self.model.sampler
        # Detached: the sampler reads the decoder's features, but a sampled
        # direction and its density carry no gradient (the derivative of the
        # estimate is that of rho alone, as under prb; render/integrator.py).
        wo, pdf = dr.detach(sampler.sample(params, si.wi, sample1, sample2))
        pdf = dr.select(self._enabled(ctx, active) & (mi.Frame3f.cos_theta(si.wi) > 0), pdf, 0.0)
        bs = diffuse_sample(wo, pdf)
        rho = self._rho(ctx, si, wo, active & (pdf > 0), features)
        # eval / pdf = rho cos / pdf <= pi rho / c: bounded, no division by ~0
        # (Radiance mode: wo is the light, cos(theta_wo) the light's cosine).
        ratio = cos_over_pdf(mi.Frame3f.cos_theta(wo), pdf, sampler.cosine_share)
        return bs, rho * ratio

    # -- parameters ----------------------------------------------------------
    def traverse(self, callback):
        for name, value in self.model.params().items():
            callback.put(name, value, mi.ParamFlags.Differentiable)

    def parameters_changed(self, keys=[]):
        # SceneParameters.update() assigns new values into the very arrays
        # traverse() handed out (in place), and the model reads those arrays
        # directly (the pyramid buffers, and the packed MLP buffer its layers'
        # MatrixViews point into). tests/test_inverse_rendering.py renders after
        # such updates. Only the literal copies of the weights are refreshed.
        self._prepare_literals()

    def to_string(self):
        src = str(self.weights_path) if self.weights_path else "<in-memory model>"
        return (f"NeuBTF[\n  weights = {src},\n  model = {self.model!r},\n"
                f"  lod = {self.lod}, lod_mode = {self.lod_mode}, lod_axis = {self.lod_axis},\n"
                f"  lod_range = {self.model.lod_range}, parallax = {self.parallax},\n"
                f"  to_uv = {self.to_uv}, importance = {self.importance}\n]")


def register_plugin() -> None:
    """Register ``neubtf`` for the active variant (idempotent per variant)."""
    from .registry import register_once
    register_once(mi.register_bsdf, PLUGIN_NAME, lambda props: NeuBTF(props))
