"""The ``neubtf_path`` integrator: Mitsuba's path tracer with ray cones.

.. _integrator-neubtf_path:

Footprint-aware path tracer (:monosp:`neubtf_path`)
----------------------------------------------------

.. pluginparameters::

 * - max_depth
   - |int|
   - Longest path depth in the output image (-1 = infinite). 1 renders only
     directly visible emitters, 2 direct illumination, and so on. (Default: 6)
 * - rr_depth
   - |int|
   - Path depth at which Russian roulette starts. (Default: 5)
 * - hide_emitters
   - |bool|
   - Hide directly visible emitters. (Default: |false|)
 * - cone_scale
   - |float|
   - Scale of the ray cone: the primary cone's width and spread are the
     pixel's size times ``cone_scale / sqrt(spp)`` (each of a pixel's ``spp``
     samples covers that share of it, as Mitsuba scales ray differentials).
     0 turns footprints off (every BSDF sees zero uv partials, as under
     ``path``). (Default: 1)
 * - max_paths
   - |int|
   - Paths (pixels × samples) per wavefront pass of ``render()``: the samples
     of a pixel are split into passes of at most this many paths, which bounds
     memory. (Default: 2^18)
 * - uniform_env
   - |string|
   - How a uniform environment (Mitsuba's ``constant``) is sampled. ``bsdf``:
     by BSDF sampling alone; emitter samples go to the other emitters (MIS
     compensation, :mod:`neubtf_mi.render.emitter_choice`), and a scene lit by
     a uniform environment alone costs one BSDF evaluation per bounce, not two.
     ``mis``: as Mitsuba's ``path``, emitter samples on it too, combined with
     the BSDF's by MIS. (Default: ``bsdf``)
 * - wavefront
   - |bool|
   - Run ``render()`` with Dr.Jit's symbolic loops and calls off, scoped to
     the call (each bounce its own kernels over all paths: much faster with a
     neural BSDF). |false| records Dr.Jit's default symbolic megakernel,
     in one pass. (Default: |true|)

The estimator is that of Mitsuba's ``path`` (emitter sampling, BSDF sampling,
multiple importance sampling with the power heuristic, Russian roulette; the
loop follows Mitsuba's ``prb`` in primal mode), so it agrees with ``path`` in
expectation for any material; by default a uniform environment is left to BSDF
sampling (``uniform_env``). On top of it every path carries a ray cone
(:mod:`neubtf_mi.render.ray_cone`, Akenine-Möller et al., JCGT 2021):

* it starts with the pixel's width and angular size, from the sensor's ray
  differentials, times ``cone_scale / sqrt(spp)``;
* its width grows by ``spread × distance`` along every segment;
* at every hit it is projected onto the tangent plane and, through ``dp/du``,
  ``dp/dv``, into a uv ellipse whose conjugate diameters are handed to the
  BSDF in ``si.duv_dx`` and ``si.duv_dy`` (anisotropic: at grazing view the
  major one is ``1/cos`` times the minor one). ``neubtf`` picks its level of
  detail from them; Mitsuba's own BSDFs ignore them;
* at a bounce, the spread grows: unchanged after a delta (specular) bounce;
  after any other one (``diffuse``, ``neubtf``, glossy) by ``2 / sqrt(pi pdf)``
  for the sampled direction's density ``pdf``, at most pi
  (:func:`~neubtf_mi.render.ray_cone.bounce_spread`). For ``neubtf``'s cosine
  sampling that is about 2 rad, so indirect light looks up coarse levels.

Differentiable in reverse mode, with respect to the materials' parameters
(``mi.render(scene, params, integrator=...)`` then ``dr.backward``): the
backward re-traces the paths wavefront with Dr.Jit's AD recording (plain
reverse-mode AD through the evaluated loop, not path replay) and propagates
the image's gradient through them, pass by pass (:meth:`NeuBTFPath.render_backward`).
The footprint level of detail is the primal's. Sampling is detached (the
sampled directions, their densities, MIS weights and Russian roulette carry
no gradient: the estimator of ``d/dθ`` of the image is that of a path tracer
whose BSDF values alone move), and nothing is reparameterised: gradients with
respect to geometry or visibility are not computed. Forward mode is not offered.

.. code-block:: xml

    <integrator type="neubtf_path">
        <integer name="max_depth" value="4"/>
        <float name="cone_scale" value="1"/>
    </integrator>
"""

from __future__ import annotations

import math

import drjit as dr
import mitsuba as mi

from ..model import gemm_backward
from .emitter_choice import EmitterChoice
from .passes import DEFAULT_MAX_PATHS, evaluated, execution_mode, pass_seed, passes
from .ray_cone import bounce_spread, project_cone, sensor_cone
from .registry import register_once

PLUGIN_NAME = "neubtf_path"
#: ``uniform_env``: BSDF sampling alone, or emitter sampling too (Mitsuba's ``path``).
UNIFORM_ENV = ("bsdf", "mis")

_ADIntegrator = mi.ad.integrators.common.ADIntegrator


def _own_eval_pdf_sample(bsdf, ctx, si, wo, sample1, sample2, active):
    """``bsdf.eval_pdf_sample`` on one instance, for ``dr.dispatch``."""
    return bsdf.eval_pdf_sample(ctx, si, wo, sample1, sample2, active)


def _own_eval_pdf(bsdf, ctx, si, wo, active):
    """``bsdf.eval_pdf`` on one instance, for ``dr.dispatch``."""
    return bsdf.eval_pdf(ctx, si, wo, active)


def eval_pdf_sample(bsdf, ctx, si, wo, sample1, sample2, active, sampled=True):
    """``eval_pdf(wo)`` and ``sample`` of every lane's BSDF, each instance's own method.

    ``sampled``: the lanes whose BSDF sample is used. Where no lane's is
    (wavefront mode), only ``eval_pdf`` runs and the sample is zeros.

    Called through the vectorised ``BSDFPtr``, ``eval_pdf_sample`` always runs
    Mitsuba's C++ default (``eval_pdf``, then ``sample``), even for a Python BSDF
    that overrides it; ``dr.dispatch`` hands each instance to a Python function,
    so ``neubtf``'s override runs: one decoder lookup and one sampler evaluation
    serve both (render/bsdf.py). Evaluated (wavefront) mode only; symbolic mode
    records Mitsuba's own call.

    Two Dr.Jit facts shape it (measured, tests/test_integrator.py):

    * ``dr.dispatch`` takes no mask; it skips lanes whose pointer is null, so
      inactive lanes get a null pointer (what Mitsuba's masked call does).
    * With *every* pointer null, evaluated-mode ``dr.dispatch`` still calls the
      function once, on every lane, on some registered instance (to learn the
      output types; the result is zeros): a wasted evaluation, on a BSDF of any
      scene alive. That call is not made: such a bounce returns zeros here.
    """
    if not evaluated():
        return bsdf.eval_pdf_sample(ctx, si, wo, sample1, sample2, active)
    active = mi.Bool(active)
    if not dr.any(active):
        n = max(dr.width(bsdf), dr.width(si), dr.width(active))
        return (dr.zeros(mi.Spectrum, n), dr.zeros(mi.Float, n), dr.zeros(mi.BSDFSample3f, n),
                dr.zeros(mi.Spectrum, n))
    bsdf = dr.select(active, bsdf, dr.zeros(mi.BSDFPtr))
    if not dr.any(active & sampled):
        n = max(dr.width(bsdf), dr.width(si), dr.width(active))
        value, pdf = dr.dispatch(bsdf, _own_eval_pdf, ctx, si, wo, active)
        return value, pdf, dr.zeros(mi.BSDFSample3f, n), dr.zeros(mi.Spectrum, n)
    return dr.dispatch(bsdf, _own_eval_pdf_sample, ctx, si, wo, sample1, sample2, active)


#: Mitsuba's power heuristic (0 where undefined), the one its ``prb`` uses.
mis_weight = mi.ad.integrators.common.mis_weight


class NeuBTFPath(_ADIntegrator):
    """Path tracer with ray-cone footprints (see module doc)."""

    def __init__(self, props: mi.Properties):
        super().__init__(props)
        self.cone_scale = float(props.get("cone_scale", 1.0))
        if not math.isfinite(self.cone_scale) or self.cone_scale < 0:
            raise ValueError(f"neubtf_path: 'cone_scale' must be a finite number >= 0, "
                             f"got {self.cone_scale}")
        self.max_paths = int(props.get("max_paths", DEFAULT_MAX_PATHS))
        if self.max_paths < 1:
            raise ValueError(f"neubtf_path: 'max_paths' must be >= 1, got {self.max_paths}")
        self.wavefront = bool(props.get("wavefront", True))
        self.uniform_env = str(props.get("uniform_env", "bsdf"))
        if self.uniform_env not in UNIFORM_ENV:
            raise ValueError(f"neubtf_path: 'uniform_env' must be one of {UNIFORM_ENV}, got "
                             f"{self.uniform_env!r}")

    # -- rendering in passes ---------------------------------------------------
    def render(self, scene, sensor=0, seed=0, spp=0, develop=True, evaluate=True):
        """``mi.render``'s entry point: :meth:`render_passes` with this plugin's settings."""
        if not develop:
            raise ValueError("neubtf_path: render() needs develop=True")
        if isinstance(sensor, int):
            sensor = scene.sensors()[sensor]
        return self.render_passes(scene, sensor, seed, spp or sensor.sampler().sample_count(),
                                  self.max_paths, "wavefront" if self.wavefront else "symbolic")

    def render_passes(self, scene, sensor, seed: int, spp: int, max_paths: int, mode: str):
        """Render ``spp`` samples per pixel in passes of at most ``max_paths`` paths.

        Pass ``i`` is seeded :func:`~neubtf_mi.render.passes.pass_seed` ``(seed, i)``;
        ``mode`` is ``wavefront`` (passes) or ``symbolic`` (one pass). All passes
        are splatted into one image block, developed once. The render driver
        (:func:`neubtf_mi.render.driver.render`) calls this with its own
        ``max_paths`` and ``mode``; ``mi.render`` calls it through :meth:`render`.
        """
        film = sensor.film()
        with dr.suspend_grad(), execution_mode(mode):
            block = None      # made after the first prepare(), which resets the film
            for i, n in passes(spp, sensor, max_paths, mode):
                block = self._trace_pass(scene, sensor, seed, i, n, spp, block=block)
                # Evaluate each pass before tracing the next: this is what
                # bounds memory to one pass's paths.
                dr.eval(block.tensor())
            film.put_block(block)
            return film.develop()

    def _trace_pass(self, scene, sensor, seed: int, i: int, n: int, spp: int, block=None,
                    trace=True):
        """Pass ``i`` (``n`` of the render's ``spp`` samples per pixel) splatted into
        ``block`` (None: a new one; returned). ``trace=False``: the sample positions'
        filter weights alone, values 0. Gradients are recorded where the caller
        enables them."""
        film = sensor.film()
        with dr.suspend_grad():
            sampler, n = self.prepare(sensor, seed=pass_seed(seed, i), spp=n,
                                      aovs=self.aov_names())
            if block is None:
                block = film.create_block()
                block.set_coalesce(block.coalesce() and n >= 4)
            ray, weight, pos = self.sample_rays(scene, sensor, sampler)
            # Each of the pixel's spp samples stands for 1/spp of its area:
            # its cone covers 1/sqrt(spp) of the pixel's width. This is
            # Mitsuba's own rule for ray differentials (SamplingIntegrator::
            # render scales them by rsqrt(spp)); on the far plane it is what
            # keeps high-spp renders sharp (docs/rendering.md).
            # Opaque: a literal would compile a new kernel for every spp.
            ray.scale_differential(dr.opaque(mi.Float, 1.0 / math.sqrt(spp)))
        if trace:
            L, valid, aovs, _ = self.sample(dr.ADMode.Primal, scene, sampler, ray,
                                            mi.UInt32(0), None, None, None, mi.Bool(True))
            alpha = dr.select(valid, mi.Float(1), mi.Float(0))
        else:
            L, alpha, aovs = mi.Spectrum(0), mi.Float(0), [mi.Float(0)] * len(self.aov_names())
        # (a plain function on the class, not a method: no self)
        _ADIntegrator._splat_to_block(block, film, pos, value=L * weight, weight=1.0,
                                      alpha=alpha, aovs=aovs, wavelengths=ray.wavelengths)
        return block

    # -- gradients -------------------------------------------------------------
    def trace(self, scene, sensor, seed: int, i: int, n: int, spp: int):
        """Pass ``i`` of a render of ``spp`` samples per pixel at ``seed`` (``n`` of
        them, ray cones as at ``spp``), developed on its own, with AD recorded
        where gradients are enabled: one wavefront pass (not split by
        ``max_paths``). :mod:`neubtf_mi.render.fit_images` differentiates two such
        halves of a step's samples."""
        if isinstance(sensor, int):
            sensor = scene.sensors()[sensor]
        film = sensor.film()
        with execution_mode("wavefront"), gemm_backward.enabled():
            block = self._trace_pass(scene, sensor, seed, i, n, spp)
            film.put_block(block)
            return film.develop()

    def render_backward(self, scene, params, grad_in, sensor=0, seed=0, spp=0):
        """Propagate ``grad_in`` (the gradient of the developed image) into the
        parameters ``params`` holds with gradients enabled (module doc).

        Each wavefront pass of :meth:`render` is traced again with AD recording
        and its gradient propagated before the next is traced, so memory is
        bounded by one pass's AD graph, as the primal's is by its paths. The
        image is ``develop(Σ_i values_i / Σ_i weights_i)``: pass ``i``'s block is
        developed with every pass's filter weights (a first sweep splats the
        sample positions alone, no tracing), so the passes' gradients sum to
        the image's exactly, for any reconstruction filter.
        """
        if isinstance(sensor, int):
            sensor = scene.sensors()[sensor]
        film = sensor.film()
        spp = spp or sensor.sampler().sample_count()
        todo = passes(spp, sensor, self.max_paths, "wavefront")
        # Wavefront, so the networks' weight gradients are one GEMM per layer
        # over the pass (gemm_backward), not Dr.Jit's per-query atomics.
        with execution_mode("wavefront"), gemm_backward.enabled():
            weights = None
            if len(todo) > 1:
                with dr.suspend_grad():
                    for i, n in todo:
                        part = self._trace_pass(scene, sensor, seed, i, n, spp, trace=False)
                        w = part.tensor()
                        weights = w if weights is None else weights + w
                    # the weight channel (the last) of every pass; values 0
                    weights = weights * _last_channel(weights.shape)
                    dr.eval(weights)
            for i, n in todo:
                with dr.resume_grad():
                    block = self._trace_pass(scene, sensor, seed, i, n, spp)
                    if weights is not None:
                        own = block.tensor()
                        # this pass's values over every pass's weights
                        block = mi.ImageBlock(own - dr.detach(own) * _last_channel(own.shape)
                                              + weights, block.offset(), film.rfilter(),
                                              border=block.border_size() > 0,
                                              normalize=block.normalize(),
                                              coalesce=block.coalesce())
                    film.put_block(block)
                    image = film.develop()
                    dr.set_grad(image, grad_in)
                    dr.enqueue(dr.ADMode.Backward, image)
                    dr.traverse(dr.ADMode.Backward)
                del block, image
                dr.eval()          # the side effects (gradient accumulation) of this pass

    def render_forward(self, scene, params, sensor=0, seed=0, spp=0):
        raise NotImplementedError("neubtf_path differentiates in reverse mode only "
                                  "(dr.backward); forward mode is not implemented")

    # -- one path per lane -----------------------------------------------------
    @dr.syntax
    def sample(self, mode, scene, sampler, ray, depth=None, δL=None, δaovs=None,
               state_in=None, active=True, **kwargs):
        # Primal only: render_backward differentiates this very code by AD
        # (module doc), and forward-mode derivatives are not offered.
        if mode != dr.ADMode.Primal:
            raise NotImplementedError("neubtf_path.sample runs in primal mode; its gradients "
                                      "come from render_backward")
        bsdf_ctx = mi.BSDFContext()
        emitters = EmitterChoice(scene, skip_uniform=self.uniform_env == "bsdf")
        # whether a ray can reach an emitter (an area light, an environment)
        hittable = any(not mi.has_flag(e.flags(), mi.EmitterFlags.Delta)
                       for e in scene.emitters())
        width, spread = sensor_cone(ray, self.cone_scale)
        ray = mi.Ray3f(ray)          # the cone holds what the differentials said
        depth = mi.UInt32(0)
        L = mi.Spectrum(0)
        β = mi.Spectrum(1)
        η = mi.Float(1)
        active = dr.full(mi.Bool, True, dr.width(ray.o)) & active
        prev_si = dr.zeros(mi.Interaction3f)
        prev_bsdf_pdf = mi.Float(1.0)
        prev_bsdf_delta = mi.Bool(True)
        pi = scene.ray_intersect_preliminary(ray, coherent=True, active=active)
        if dr.hint(self.hide_emitters, mode="scalar"):
            # Skip directly visible area emitters (as Mitsuba's prb does).
            skip = pi.is_valid() & (pi.shape.emitter() != None) & active  # noqa: E711
            si_skip = pi.compute_surface_interaction(ray, mi.RayFlags.Minimal, skip)
            pi[skip] = self.skip_area_emitters(scene, si_skip.spawn_ray(ray.d), True, skip)

        # @dr.syntax turns this into dr.while_loop: symbolic (one kernel) when
        # SymbolicLoops is on, evaluated bounce by bounce under render()'s
        # wavefront mode. Every variable assigned in the body is loop state.
        # No loop-state compression (dr.hint's compress=True, which drops finished
        # paths after every bounce): on LLVM, gathering the whole state of the
        # live paths costs more than the masked lanes it saves (measured:
        # experiments/integrator-speed).
        while dr.hint(active, label="neubtf_path"):
            active_next = mi.Bool(active)
            si = pi.compute_surface_interaction(ray, ray_flags=mi.RayFlags.All)
            # ---- ray cone: grow to the hit, project onto the surface ----
            width = dr.fma(spread, dr.select(si.is_valid(), si.t, 0.0), width)
            si.duv_dx, si.duv_dy = project_cone(si, ray.d, width)
            # si.bsdf(), not si.bsdf(ray): given a ray differential, Mitsuba would
            # overwrite the partials from it for BSDFs that ask; ours are the cone's.
            bsdf = si.bsdf()

            # ---- emission hit by the previous BSDF sample (MIS) ----
            if dr.hint(self.hide_emitters, mode="scalar"):
                active_next &= ~((depth == 0) & ~si.is_valid())
            ds = mi.DirectionSample3f(scene, si=si, ref=prev_si)
            mis = dr.detach(mis_weight(prev_bsdf_pdf,
                                        emitters.pdf_direction(prev_si, ds, ~prev_bsdf_delta)))
            L += β * mis * ds.emitter.eval(si, active_next)

            # ---- emitter sampling ----
            active_next &= (depth + 1 < self.max_depth) & si.is_valid()
            active_em = active_next & mi.has_flag(bsdf.flags(), mi.BSDFFlags.Smooth)
            sample_em = sampler.next_2d()      # drawn either way: the same BSDF samples
            # The BSDF sample serves the emission its ray may hit at the next
            # vertex and the bounces after that. At the last bounce of a scene
            # whose emitters no ray can hit (directional, point, spot lights)
            # it serves nothing: the path ends here, and (wavefront) the BSDF
            # is evaluated in the emitter's direction only, not sampled.
            active_next &= hittable | (depth + 2 < self.max_depth)
            if dr.hint(emitters.empty, mode="scalar"):
                # Nothing to sample (a uniform environment alone): no emitter
                # sample, no BSDF evaluation for it.
                bs, bsdf_weight = bsdf.sample(bsdf_ctx, si, sampler.next_1d(),
                                              sampler.next_2d(), active_next)
            else:
                ds, em_weight = emitters.sample_direction(scene, si, sample_em, active_em)
                active_em &= ds.pdf != 0.0
                wo = si.to_local(ds.d)
                # One call evaluates the emitter direction and samples the next
                # one (as Mitsuba's C++ path does): in wavefront mode every BSDF
                # call is its own dispatch over all instances, so two cost two;
                # and each instance's own method runs (neubtf's shares its lookup).
                bsdf_val, bsdf_pdf, bs, bsdf_weight = eval_pdf_sample(
                    bsdf, bsdf_ctx, si, wo, sampler.next_1d(), sampler.next_2d(),
                    active_em | active_next, active_next)
                mis_em = dr.detach(dr.select(ds.delta, 1.0, mis_weight(ds.pdf, bsdf_pdf)))
                L += dr.select(active_em, β * mis_em * bsdf_val * em_weight, 0.0)

            # ---- BSDF sampling ----
            ray = si.spawn_ray(si.to_world(bs.wo))
            η *= bs.eta
            β *= bsdf_weight
            prev_si = dr.detach(mi.Interaction3f(si.t, si.time, si.wavelengths, si.p, si.n), True)
            prev_bsdf_pdf = dr.detach(bs.pdf)
            prev_bsdf_delta = mi.has_flag(bs.sampled_type, mi.BSDFFlags.Delta)
            spread = bounce_spread(spread, prev_bsdf_pdf, prev_bsdf_delta)

            # ---- stopping: zero throughput, Russian roulette ----
            β_max = dr.detach(dr.max(mi.unpolarized_spectrum(β)))
            active_next &= β_max != 0
            rr_prob = dr.minimum(β_max * η ** 2, 0.95)
            rr_active = depth >= self.rr_depth
            β[rr_active] *= dr.rcp(rr_prob)
            active_next &= ~rr_active | (sampler.next_1d() < rr_prob)

            pi = scene.ray_intersect_preliminary(ray, coherent=False, active=active_next)
            depth[si.is_valid()] += 1
            active = active_next
        return L, depth != 0, [], L

    def to_string(self):
        return (f"NeuBTFPath[max_depth = {self.max_depth}, rr_depth = {self.rr_depth}, "
                f"cone_scale = {self.cone_scale}, max_paths = {self.max_paths}, "
                f"uniform_env = {self.uniform_env}, wavefront = {self.wavefront}]")


def _last_channel(shape) -> mi.TensorXf:
    """A tensor of ``shape`` (an image block's ``[h, w, channels]``): 1 in the
    last channel (the filter weights), 0 elsewhere."""
    mask = [0.0] * (shape[-1] - 1) + [1.0]
    return mi.TensorXf(dr.tile(mi.Float(mask), shape[0] * shape[1]), shape)


def register_plugin() -> None:
    """Register ``neubtf_path`` for the active variant (idempotent per variant)."""
    register_once(mi.register_integrator, PLUGIN_NAME, lambda props: NeuBTFPath(props))
