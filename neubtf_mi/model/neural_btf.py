"""The neural BTF: offset module (parallax) + decoder module.

A query is ``(uv, wi, wo, lod)``: surface position (tiles periodically), light
direction ``wi`` and view direction ``wo`` (unit, local frame, z up), and level
of detail ``lod >= 0``.

1. Offset module: ``d = MLP_off(P_off(uv, lod), wo.xy)`` and the parallax shift
   ``uv' = uv + offset_scale * d * wo.xy / max(wo.z, z_min)``.
2. Decoder module: ``rho = MLP_dec(P_dec(uv', lod), wi.xy, wo.xy)``. With the
   visibility module (``ModelConfig.visibility``, beyond the poster), ``rho`` is then
   multiplied by ``V = sigmoid(MLP_vis(P_vis(uv', lod), wi.xy))``: a cast shadow
   depends on the shaded point (``uv'``) and the light, not on the view, and a
   factor that cannot see the view need not be rebuilt for every one of them.
   With the analytic lobe (``ModelConfig.lobe``, configuration 5) the decoder also
   outputs a GGX lobe's parameters in a learned shading frame, and ``rho`` is the
   neural term plus that lobe (:mod:`neubtf_mi.model.lobe`).
3. The BTF value is ``rho * cos(theta_i)``.

Why the explicit ``cos(theta_i)``: the stored BTF (see docs/radiometry.md)
includes the light's foreshortening, so it must vanish at the horizon. Having
the network learn ``rho = BTF / cos(theta_i)`` and multiplying analytically makes
the value exactly 0 at grazing light, and makes Mitsuba's sample weight
``eval / pdf = rho * cos / (cos / pi) = pi * rho`` bounded however grazing the
sampled direction is. The training loss is still on the BTF value itself.

:meth:`NeuralBTF.query` is the raw, differentiable function that training fits;
:meth:`NeuralBTF.eval` is the same function behind input sanitation and the
physical constraints (non-negative, zero below the horizon, never NaN), used by
the BSDF and by evaluation.
"""

from __future__ import annotations

import drjit as dr
import mitsuba as mi
import numpy as np

from . import lobe, mlp
from .config import ANGULAR_INPUTS, ModelConfig
from .pyramid import NeuralPyramid, wrap_unit

BYTES_PER_FLOAT = 4
#: Initial bias of the visibility module's output logit (ModelConfig.visibility).
VISIBILITY_BIAS = 2.0


class PyramidMLP:
    """A neural texture pyramid feeding a small MLP (NeuMIP's building block).

    Not a ``drjit.nn.Module``: a pyramid and the packed weights of an MLP (``net``).
    """

    def __init__(self, cfg: ModelConfig, n_extra: int, n_out: int):
        self.cfg = cfg
        self.n_in = cfg.features + n_extra
        self.n_out = n_out
        self.pyramid = NeuralPyramid(cfg.level_sizes(), cfg.channels, cfg.pyramid_mode)
        self.structure = mlp.mlp_structure(self.n_in, cfg.hidden, cfg.depth, n_out,
                                           cfg.activation, cfg.omega0)
        self.net = None

    def alloc(self, rng: np.random.Generator) -> "PyramidMLP":
        self.pyramid.alloc(rng)
        self.set_layers(mlp.init_layers(self.n_in, self.cfg.hidden, self.cfg.depth,
                                        self.n_out, self.cfg.activation, self.cfg.omega0, rng))
        return self

    def set_layers(self, layers):
        self.net = mlp.pack_layers(self.structure, layers)

    def layers(self):
        return mlp.unpack_layers(self.net)

    @property
    def float_count(self) -> int:
        return self.pyramid.float_count + mlp.parameter_count(
            self.n_in, self.cfg.hidden, self.cfg.depth, self.n_out)

    def __call__(self, uv, lod, extra: list, active=True) -> list:
        features = self.pyramid.sample(uv, lod, active)
        return mlp.evaluate(self.net, features + extra)


class NeuralBTF:
    """A neural BTF of a given :class:`ModelConfig`.

    ``NeuralBTF(cfg)`` declares the structure; ``NeuralBTF.create(cfg)``
    allocates freshly initialised weights; :func:`neubtf_mi.model.weights.load`
    restores trained ones.
    """

    def __init__(self, cfg: ModelConfig):
        self.cfg = cfg
        n_dec, n_off = ANGULAR_INPUTS[cfg.angular]
        self.offset = PyramidMLP(cfg, n_extra=n_off, n_out=1) if cfg.parallax else None
        self.decoder = PyramidMLP(cfg, n_extra=n_dec,
                                  n_out=3 + (lobe.OUTPUTS if cfg.lobe else 0))
        self.visibility = PyramidMLP(cfg, n_extra=2, n_out=1) if cfg.visibility else None
        #: ``(lo, hi)``: the levels of detail the training data covered. Lookups
        #: are clamped to it at render time. Until trained: every pyramid level.
        self.lod_range = (0.0, float(cfg.levels - 1))
        #: The learned importance sampler trained for this BTF
        #: (:class:`~neubtf_mi.model.importance_sampler.ImportanceSampler`), or None:
        #: the BSDF then samples the cosine.
        #: Not part of :meth:`params`: training the BTF never touches it.
        self.sampler = None

    @classmethod
    def create(cls, cfg: ModelConfig) -> "NeuralBTF":
        model = cls(cfg)
        rng = np.random.default_rng(cfg.seed)
        model.decoder.alloc(rng)
        if cfg.lobe:     # the lobe's outputs start at its initial parameters
            *rest, (w, b) = model.decoder.layers()
            w, b = w.copy(), b.copy()
            b[3:] += np.asarray(lobe.initial_biases(), np.float32)
            # the logits times lobe_gain in _rho: the same initial lobe (ModelConfig.lobe_gain)
            w[3 + lobe.LOGITS:] /= cfg.lobe_gain
            b[3 + lobe.LOGITS:] /= cfg.lobe_gain
            model.decoder.set_layers([*rest, (w, b)])
        if model.offset is not None:
            model.offset.alloc(rng)
        if model.visibility is not None:
            model.visibility.alloc(rng)
            *rest, (w, b) = model.visibility.layers()
            # Start lit: sigmoid(2 + small) ~ 0.88, so the decoder trains as without it.
            model.visibility.set_layers([*rest, (w, b + VISIBILITY_BIAS)])
        return model

    def modules(self) -> dict[str, PyramidMLP]:
        mods = {"decoder": self.decoder}
        if self.offset is not None:
            mods["offset"] = self.offset
        if self.visibility is not None:
            mods["visibility"] = self.visibility
        return mods

    # -- parameters (for optimisers and Mitsuba's traverse) -------------------
    def params(self) -> dict:
        """Every trainable buffer, by name: ``<module>.pyramid`` and ``<module>.mlp``."""
        out = {}
        for name, m in self.modules().items():
            out[f"{name}.pyramid"] = m.pyramid.buffer
            out[f"{name}.mlp"] = m.net["weights"]
        return out

    def set_params(self, values) -> None:
        """Point the model at new parameter values (e.g. an optimiser's)."""
        for name, m in self.modules().items():
            key = f"{name}.pyramid"
            if key in values:
                m.pyramid.buffer = values[key]
            key = f"{name}.mlp"
            if key in values:
                # In-place: the packed layers hold views into this buffer.
                m.net["weights"] = values[key]

    # -- memory --------------------------------------------------------------
    @property
    def float_count(self) -> int:
        """Floats the renderer needs: pyramids and MLP coefficients, nothing else."""
        floats = sum(m.float_count for m in self.modules().values())
        return floats + (self.sampler.float_count if self.sampler is not None else 0)

    @property
    def megabytes(self) -> float:
        """Size in MB (10^6 bytes) at 32-bit floats."""
        return self.float_count * BYTES_PER_FLOAT / 1e6

    # -- evaluation ----------------------------------------------------------
    def query(self, uv, wi, wo, lod=0.0, active=True) -> mi.Color3f:
        """The raw differentiable model (``rho * cos(theta_i)``, unconstrained).

        Expects unit upper-hemisphere directions; training calls this.
        """
        rho = self._rho(uv, wi, wo, lod, active)
        return mi.Color3f(rho) * wi.z

    def eval(self, uv, wi, wo, lod=0.0, active=True) -> mi.Color3f:
        """Robust BTF value: never NaN/Inf, never negative, 0 below the horizon."""
        rho, cos_i = self.reflectance(uv, wi, wo, lod, active)
        return rho * cos_i

    def reflectance(self, uv, wi, wo, lod=0.0, active=True, parallax: bool = True,
                    features=None):
        """``(rho, cos_theta_i)`` with the constraints of :meth:`eval` applied.

        ``rho >= 0`` is the BTF divided by ``cos(theta_i)``; it is 0 wherever
        :meth:`eval` is 0 for a reason other than ``cos_theta_i`` = 0.
        ``parallax=False`` skips the offset network (a render-time switch: the
        decoder is then looked up at ``uv`` itself). ``features``: the
        decoder's features :meth:`lookup` returned for this ``(uv, wo, lod)``,
        to share one lookup between several light directions (and the learned
        sampler); computed here when None.
        """
        wi, ok_i = _unit(wi)
        wo, ok_o = _unit(wo)
        ok = mi.Bool(active) & ok_i & ok_o & (wi.z > 0) & (wo.z > 0)
        uv = mi.Point2f(uv)   # non-finite uv and lod are handled by the pyramid
        rho = mi.Color3f(self._rho(uv, wi, wo, lod, ok, parallax, features))
        rho = dr.select(ok & dr.isfinite(rho), dr.maximum(rho, 0.0), 0.0)
        cos_i = dr.select(ok, wi.z, 0.0)
        return rho, cos_i

    def _rho(self, uv, wi, wo, lod, active, parallax: bool = True, features=None) -> list:
        if features is None:
            features = self.lookup(uv, wo, lod, active, parallax)
        n = self.cfg.features
        rho = mlp.evaluate(self.decoder.net, features[:n] + self._pair_inputs(wi, wo))
        if self.cfg.lobe:
            g, k = self.cfg.lobe_gain, 3 + lobe.LOGITS
            raw = rho[3:] if g == 1 else rho[3:k] + [g * r for r in rho[k:]]
            rho = [a + b for a, b in zip(rho[:3], lobe.reflectance(raw, wi, wo))]
        if self.visibility is None:
            return rho
        logit = mlp.evaluate(self.visibility.net, features[n:] + [wi.x, wi.y])[0]
        visible = dr.rcp(1 + dr.exp(-logit))
        return [c * visible for c in rho]

    def lookup(self, uv, wo, lod=0.0, active=True, parallax: bool = True) -> list:
        """The decoder's pyramid features for view ``wo``: at ``uv'`` (:meth:`lookup_uv`).

        They depend on the view only, not on the light: one lookup serves every
        light direction of a query (the BSDF's ``eval_pdf`` and ``sample``).
        """
        at = self.lookup_uv(uv, wo, lod, active, parallax)
        features = self.decoder.pyramid.sample(at, lod, active)
        if self.visibility is not None:      # its own features, after the decoder's
            features = features + self.visibility.pyramid.sample(at, lod, active)
        return features

    def lookup_uv(self, uv, wo, lod=0.0, active=True, parallax: bool = True):
        """Where the decoder is looked up for view ``wo``: ``uv'`` (module doc, step 1).

        ``uv`` itself when the material has no parallax or ``parallax=False``.
        It depends on the view only, so the learned sampler
        (:mod:`neubtf_mi.model.importance_sampler`) reads the decoder's features there too.
        """
        if self.offset is None or not parallax:
            return uv
        # Reduce uv to the unit tile first: uv + shift at uv ~ 1e5 would
        # lose the shift's low bits in float32.
        uv = mi.Point2f(wrap_unit(uv.x), wrap_unit(uv.y))
        d = self.offset(uv, lod, self._view_inputs(wo), active)[0]
        # Parallax: a point at depth d below the reference plane, seen from
        # wo, appears shifted by d * tan(theta_o) along wo.xy; clamping wo.z
        # keeps the shift bounded at grazing view.
        s = self.cfg.offset_scale * d / dr.maximum(wo.z, self.cfg.z_min)
        return mi.Point2f(dr.fma(s, wo.x, uv.x), dr.fma(s, wo.y, uv.y))

    # -- angular inputs (ModelConfig.angular) ---------------------------------
    def _view_inputs(self, wo) -> list:
        """The offset MLP's direction inputs."""
        return [wo.x, wo.y, wo.z] if self.cfg.angular == "xyz" else [wo.x, wo.y]

    def _pair_inputs(self, wi, wo) -> list:
        """The decoder MLP's direction inputs."""
        if self.cfg.angular == "xyz":
            return [wi.x, wi.y, wi.z, wo.x, wo.y, wo.z]
        out = [wi.x, wi.y, wo.x, wo.y]
        if self.cfg.angular == "half":
            # wi + wo has z > 0 for upper-hemisphere pairs, so the norm is > 0.
            h = dr.normalize(wi + wo)
            out += [h.x, h.y]
        return out

    def __repr__(self) -> str:
        from .config import config_name
        return (f"NeuralBTF[{config_name(self.cfg)}: {self.cfg.pyramid_mode}/{self.cfg.activation}, "
                f"{self.cfg.levels} levels of {self.cfg.channels} ch from {self.cfg.resolution}², "
                f"MLP {self.cfg.depth}×{self.cfg.hidden}, parallax={self.cfg.parallax}, "
                f"{'visibility module, ' if self.cfg.visibility else ''}"
                f"{'analytic lobe, ' if self.cfg.lobe else ''}"
                f"{self.megabytes:.3f} MB]")


def _unit(w):
    """Normalise ``w``; the mask is False for zero-length or non-finite vectors."""
    w = mi.Vector3f(w)
    n2 = dr.squared_norm(w)
    ok = dr.isfinite(n2) & (n2 > 1e-30)
    return w * dr.rsqrt(dr.select(ok, n2, 1.0)), ok
