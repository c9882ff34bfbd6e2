"""The learned importance samplers' kinds, by the name a weights file records.

Two kinds read the same inputs (the decoder's features at the query and the
view) and offer the same interface to the BSDF and to training::

    params = sampler(features, view)              # per query
    sampler.pdf(params, view, light)              # density of a light direction
    sampler.sample(params, view, sample1, sample2)   # -> (light, pdf)
    sampler.cosine_share                          # the fixed share c of plain cosine

* ``"histogram"`` (:mod:`.histogram_sampler`): ``N x N`` bins on the
  cosine-warped square;
* ``"separable"`` (:class:`.histogram_sampler.SeparableSampler`, the default
  since it was measured): ``N x N`` bins whose probabilities are a product of a
  row and a column softmax;
* ``"lobes"`` (:mod:`.lobe_sampler`): a tilted cosine lobe and a GGX lobe. A
  sampler record without a ``kind`` is one of these (written before the kinds).
"""

from __future__ import annotations

from . import histogram_sampler, lobe_sampler
from .histogram_sampler import (HistogramConfig, HistogramSampler, SeparableConfig,
                                SeparableSampler)
from .lobe_sampler import LobeSampler, SamplerConfig

#: kind name -> (configuration class, sampler class)
KINDS = {histogram_sampler.KIND: (HistogramConfig, HistogramSampler),
         histogram_sampler.SEPARABLE_KIND: (SeparableConfig, SeparableSampler),
         lobe_sampler.KIND: (SamplerConfig, LobeSampler)}
DEFAULT_KIND = histogram_sampler.SEPARABLE_KIND


def config_from_dict(d: dict):
    """The configuration of a weights file's sampler record (its ``kind`` picks the class)."""
    if not isinstance(d, dict):
        raise ValueError(f"sampler configuration: expected an object, got {type(d).__name__}")
    kind = d.get("kind", lobe_sampler.KIND)
    if kind not in KINDS:
        raise ValueError(f"sampler configuration: kind {kind!r} is not one of {sorted(KINDS)}")
    return KINDS[kind][0].from_dict(d)


def sampler_class(cfg):
    """The sampler class of a configuration."""
    return KINDS[cfg.kind][1]


def structure(cfg, n_features: int):
    """The unallocated sampler of ``cfg`` for a decoder of ``n_features`` features."""
    return sampler_class(cfg)(cfg, n_features)


def create(cfg, n_features: int):
    """A freshly initialised sampler of ``cfg``."""
    return sampler_class(cfg).create(cfg, n_features)
