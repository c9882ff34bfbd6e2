"""The structure of a neural BTF, separate from its weights.

A :class:`ModelConfig` says *what* network to build (sizes, pyramid mode,
activation, which effects are modelled); :mod:`neubtf_mi.model.neural_btf`
allocates it. The four configurations of the poster's Table 1 are presets, and a
fifth beyond the poster:

=====  ==========  =========  ===================================  ==============
 no.   name        sine act.  concatenated mip levels (``cat``)    analytic lobe
=====  ==========  =========  ===================================  ==============
  1    ``neumip``      no         no   (NeuMIP baseline, 7 channels)     no
  2    ``sin``         yes        no   (7 channels)                      no
  3    ``cat``         no         yes  (4 channels)                      no
  4    ``sincat``      yes        yes  (the poster's model, 4 channels)  no
  5    ``lobe``        yes        yes  (4 channels)                      yes
=====  ==========  =========  ===================================  ==============

Configuration 5 is configuration 4 whose decoder also outputs a GGX lobe in a learned
shading frame (``lobe``; :mod:`neubtf_mi.model.lobe`).
"""

from __future__ import annotations

import dataclasses
import math

from ..data.dataset import max_levels
from dataclasses import dataclass

PYRAMID_MODES = ("interp", "cat")
ACTIVATIONS = ("relu", "sine")
#: How the MLPs see the directions (ModelConfig.angular): extra inputs of the
#: decoder / offset MLP besides the texture features.
ANGULAR_INPUTS = {
    "xy": (4, 2),       # the poster: wi.xy, wo.xy / wo.xy
    "xyz": (6, 3),      # the anchor code: the full vectors wi, wo / wo
    "half": (6, 2),     # wi.xy, wo.xy and the half vector's h.xy / wo.xy
}

#: Parallax clamp: ``uv' = uv + d * wo.xy / max(wo.z, Z_MIN)`` (NeuMIP, NeuBTF).
DEFAULT_Z_MIN = 0.6


@dataclass(frozen=True)
class ModelConfig:
    """Sizes and switches of a neural BTF.

    resolution
        texels per side of the finest level of both neural texture pyramids.
    levels
        number of pyramid levels; level ``k`` has ``max(1, resolution >> k)``
        texels per side. ``None`` = down to 1 × 1.
    channels
        feature channels per texel (poster: 7 for ``interp``, 4 for ``cat``).
    pyramid_mode
        ``interp``: trilinear between the two levels around ``lod``;
        ``cat``: the bilinear samples of every level at or coarser than ``lod``
        are concatenated.
    activation
        ``relu`` or ``sine`` (SIREN, with its initialisation and ``omega0``).
    hidden, depth
        width and number of hidden layers of both MLPs (poster: 32, 2).
    parallax
        model the offset (parallax) module. ``False`` for data without relief:
        the offset network is then neither allocated nor evaluated.
    omega0
        SIREN frequency of the sine activations.
    z_min
        clamp of ``wo.z`` in the parallax formula (avoids huge grazing offsets).
    offset_scale
        the offset MLP's output ``d`` is in units of ``offset_scale`` tiles, so an
        initial network of unit-scale outputs starts with small offsets.
    angular
        the directions the MLPs are given (:data:`ANGULAR_INPUTS`): ``xy`` (the
        poster: ``wi.xy, wo.xy``); ``xyz`` (the full unit vectors, as the
        anchor code does); ``half`` (``wi.xy, wo.xy`` and ``h.xy`` of the half
        vector ``h = (wi + wo) / |wi + wo|``: a glossy lobe is a narrow
        function of ``|h.xy|``, which an MLP of ``wi.xy, wo.xy`` alone has to
        build from their sum and ``z`` terms).
    visibility
        add the visibility module: a light-only factor ``V = sigmoid(MLP_vis(
        P_vis(uv', lod), wi.xy))`` multiplying ``rho``, with its own pyramid,
        looked up where the decoder is (``uv'``). Cast shadows depend on the
        shaded point and the light only; the decoder alone has to build them as
        a function of both directions.
    lobe
        the decoder also outputs the parameters of a GGX microfacet lobe in a learned
        shading frame (tilt, roughness, Fresnel; :mod:`neubtf_mi.model.lobe`), added
        to its neural ``rho``: configuration 5.
    lobe_gain
        the lobe's roughness and Fresnel logits are the decoder's outputs times
        ``lobe_gain``, its last layer's rows for them initialised divided by it: the
        same initial lobe, and an optimiser's step moves those logits ``lobe_gain``
        times as far (a learning-rate multiplier for them alone, by
        reparametrisation; the tilt is not scaled).
    seed
        seed of the weight initialisation.
    """

    resolution: int = 256
    levels: int | None = None
    channels: int = 4
    pyramid_mode: str = "cat"
    activation: str = "sine"
    hidden: int = 32
    depth: int = 2
    parallax: bool = True
    omega0: float = 30.0
    z_min: float = DEFAULT_Z_MIN
    offset_scale: float = 0.05
    seed: int = 0
    angular: str = "xy"
    visibility: bool = False
    lobe: bool = False
    lobe_gain: float = 1.0

    def __post_init__(self):
        def bad(name, why):
            raise ValueError(f"model configuration: {name}={getattr(self, name)!r} {why}")
        if not isinstance(self.resolution, int) or self.resolution < 1:
            bad("resolution", "must be a positive integer")
        if self.levels is None:
            object.__setattr__(self, "levels", max_levels(self.resolution))
        if not isinstance(self.levels, int) or not 1 <= self.levels <= max_levels(self.resolution):
            bad("levels", f"must be in [1, {max_levels(self.resolution)}] for resolution "
                          f"{self.resolution}")
        if not isinstance(self.channels, int) or self.channels < 1:
            bad("channels", "must be a positive integer")
        if self.pyramid_mode not in PYRAMID_MODES:
            bad("pyramid_mode", f"must be one of {PYRAMID_MODES}")
        if self.activation not in ACTIVATIONS:
            bad("activation", f"must be one of {ACTIVATIONS}")
        if self.angular not in ANGULAR_INPUTS:
            bad("angular", f"must be one of {tuple(ANGULAR_INPUTS)}")
        if not isinstance(self.hidden, int) or self.hidden < 1:
            bad("hidden", "must be a positive integer")
        if not isinstance(self.depth, int) or self.depth < 1:
            bad("depth", "must be a positive integer")
        if not (math.isfinite(self.omega0) and self.omega0 > 0):
            bad("omega0", "must be a positive finite number")
        if not (math.isfinite(self.z_min) and 0 < self.z_min <= 1):
            bad("z_min", "must be in (0, 1]")
        if not (math.isfinite(self.offset_scale) and self.offset_scale > 0):
            bad("offset_scale", "must be a positive finite number")
        if not (math.isfinite(self.lobe_gain) and self.lobe_gain > 0):
            bad("lobe_gain", "must be a positive finite number")

    # -- derived sizes -------------------------------------------------------
    def level_sizes(self) -> list[int]:
        """Texels per side of each pyramid level, finest first."""
        return [max(1, self.resolution >> k) for k in range(self.levels)]

    @property
    def features(self) -> int:
        """Number of texture features the pyramid hands to an MLP."""
        return self.channels * (self.levels if self.pyramid_mode == "cat" else 1)

    @property
    def lookup_features(self) -> int:
        """Features of one lookup (``NeuralBTF.lookup``): the decoder's, then the
        visibility module's when ``visibility``; what the learned sampler reads."""
        return self.features * (2 if self.visibility else 1)

    @property
    def decoder_inputs(self) -> int:
        return self.features + ANGULAR_INPUTS[self.angular][0]

    @property
    def offset_inputs(self) -> int:
        return self.features + ANGULAR_INPUTS[self.angular][1]

    def replace(self, **changes) -> "ModelConfig":
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "ModelConfig":
        return from_fields(cls, d, "model configuration")


def from_fields(cls, d: dict, what: str):
    """``cls(**d)`` for a dataclass, naming unknown keys (a file's config record)."""
    unknown = set(d) - {f.name for f in dataclasses.fields(cls)}
    if unknown:
        raise ValueError(f"{what}: unknown keys {sorted(unknown)}")
    return cls(**d)


# The poster's Table 1 (channel counts are the poster's, Sec. 2), then configuration 5.
_POSTER = {
    1: ("neumip", dict(activation="relu", pyramid_mode="interp", channels=7)),
    2: ("sin", dict(activation="sine", pyramid_mode="interp", channels=7)),
    3: ("cat", dict(activation="relu", pyramid_mode="cat", channels=4)),
    4: ("sincat", dict(activation="sine", pyramid_mode="cat", channels=4)),
    5: ("lobe", dict(activation="sine", pyramid_mode="cat", channels=4, lobe=True)),
}
#: The fields that tell the configurations apart (config_name).
_KIND = ("activation", "pyramid_mode", "lobe")
CONFIG_NAMES = {name: number for number, (name, _) in _POSTER.items()}


def config_key(which: int | str) -> int:
    """The number 1-5 of a configuration given by number (``4``, ``"4"``) or name
    (``"sincat"``, any case); ValueError naming the valid ones otherwise."""
    key = which
    if isinstance(which, str):
        key = int(which) if which.isdigit() else CONFIG_NAMES.get(which.lower())
    if key not in _POSTER:
        raise ValueError(
            f"unknown configuration {which!r}: use 1-5 or one of {sorted(CONFIG_NAMES)}")
    return key


def poster_config(which: int | str, **overrides) -> ModelConfig:
    """One of the configurations 1-5, by number or name (see module doc).

    ``overrides`` replace any field, e.g. ``poster_config(4, resolution=400)``.
    """
    return ModelConfig(**{**_POSTER[config_key(which)][1], **overrides})


def config_name(cfg: ModelConfig) -> str:
    """The name of the configuration with ``cfg``'s activation, pyramid mode and lobe."""
    return config_name_of(config_number(cfg))


def config_number(cfg: ModelConfig) -> int | None:
    """The configuration 1-5 with ``cfg``'s activation, pyramid mode and lobe (None:
    none has them)."""
    for number, (_, fields) in _POSTER.items():
        if all(getattr(cfg, k) == fields.get(k, False) for k in _KIND):
            return number
    return None


def config_name_of(number: int | None) -> str:
    return _POSTER[number][0] if number in _POSTER else "custom"
