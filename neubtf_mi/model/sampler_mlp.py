"""The MLP both learned samplers share: declared, allocated, stored and evaluated alike.

A sampler reads the decoder's features at the query and the view (x, y, z), and
its ``features + 3 -> hidden x depth -> n_out`` ReLU network gives the outputs its
kind interprets (:mod:`.lobe_sampler`, :mod:`.histogram_sampler`). Structure is
declared in ``__init__`` (no allocation, as :func:`neubtf_mi.model.weights.expected_shapes`
needs), weights are allocated by :meth:`SamplerMLP.set_layers` or :meth:`SamplerMLP.initial`.
"""

from __future__ import annotations

import math

import drjit as dr
import numpy as np

from . import mlp

#: The view direction's inputs (x, y, z).
VIEW_INPUTS = 3


def config_error(cfg, name: str, why: str) -> ValueError:
    """The error naming a bad field ``name`` of a sampler configuration ``cfg``."""
    return ValueError(f"sampler configuration: {name}={getattr(cfg, name)!r} {why}")


def check_common(cfg, kind: str, integers=("hidden", "depth")) -> None:
    """The checks every sampler configuration shares: its positive integer sizes
    ``integers``, the cosine share in (0, 1], and its ``kind``."""
    for name in integers:
        v = getattr(cfg, name)
        if not isinstance(v, int) or isinstance(v, bool) or v < 1:
            raise config_error(cfg, name, "must be a positive integer")
    if not (math.isfinite(cfg.cosine_share) and 0 < cfg.cosine_share <= 1):
        raise config_error(cfg, "cosine_share", "must be in (0, 1] (a zero share would leave "
                                                "directions where the BTF is non-zero unsampled)")
    if cfg.kind != kind:
        raise config_error(cfg, "kind", f"must be {kind!r}")


def maximum(values: list):
    """The lane-wise largest of a Python list of Floats (a softmax's shift)."""
    top = values[0]
    for x in values[1:]:
        top = dr.maximum(top, x)
    return top


class SamplerMLP:
    """Base of the samplers: ``cfg`` has ``hidden``, ``depth``, ``n_out``, ``cosine_share``
    and ``seed``."""

    def __init__(self, cfg, n_features: int):
        self.cfg = cfg
        self.n_in = int(n_features) + VIEW_INPUTS
        self.structure = mlp.mlp_structure(self.n_in, cfg.hidden, cfg.depth, cfg.n_out, "relu")
        self.net = None

    def initial(self, output_bias) -> "SamplerMLP":
        """Allocate PyTorch's ReLU init (seeded by ``cfg.seed``), the output layer's weights
        scaled by 0.1 and its bias set to ``output_bias``: every query starts near
        the outputs ``output_bias``."""
        rng = np.random.default_rng(self.cfg.seed)
        layers = mlp.init_layers(self.n_in, self.cfg.hidden, self.cfg.depth, self.cfg.n_out,
                                 "relu", 30.0, rng)
        w, _ = layers[-1]
        layers[-1] = (0.1 * w, np.asarray(output_bias, np.float32))
        self.set_layers(layers)
        return self

    def set_layers(self, layers):
        self.net = mlp.pack_layers(self.structure, layers)

    def layers(self):
        return mlp.unpack_layers(self.net)

    def layer_sizes(self):
        return mlp.layer_sizes(self.n_in, self.cfg.hidden, self.cfg.depth, self.cfg.n_out)

    @property
    def float_count(self) -> int:
        return mlp.parameter_count(self.n_in, self.cfg.hidden, self.cfg.depth, self.cfg.n_out)

    @property
    def cosine_share(self) -> float:
        return self.cfg.cosine_share

    def outputs(self, features: list, view) -> list:
        """The network's outputs for decoder features ``features`` and unit view ``view``."""
        return mlp.evaluate(self.net, list(features) + [view.x, view.y, view.z])
