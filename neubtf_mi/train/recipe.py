"""A training recipe: everything that, with a dataset, fixes a trained material.

    from neubtf_mi.train.recipe import Recipe
    r = Recipe.load("default")                       # or "poster", a .toml file, a weights file
    r = r.with_changes({"model.channels": 8, "train.steps": 2000})
    r.to_toml()                                      # the file that reproduces it

A :class:`Recipe` has five sections, each a frozen dataclass:

``data`` (:class:`DataRecipe`)
    how a dataset is generated, for the entry points that generate one (the fidelity
    suite, the shipped materials, ``neubtf ablate``'s suite); ``neubtf train DATA``
    records it but trains on ``DATA`` as it is.
``model`` (:class:`ModelRecipe`)
    the poster configuration (:func:`neubtf_mi.model.poster_config`) and any field of
    :class:`~neubtf_mi.model.ModelConfig` changed from it.
``train`` (:class:`~neubtf_mi.train.options.TrainOptions`)
    the optimisation: budget, learning rate, loss, seed.
``sampler`` (:class:`SamplerRecipe`)
    whether a learned importance sampler is trained after the BTF, and how.
``image_fit`` (:class:`~neubtf_mi.train.options.FitOptions`)
    how ``neubtf fit-images`` fits a trained material to rendered images.

Every default is defined once, by the structure it configures: a ``None`` field of
``data``, ``model`` or ``sampler`` means "the default of the generator
(:func:`neubtf_mi.data.generate.generate`), of the configuration (or the dataset: the
neural textures' resolution and the parallax module), of
:class:`~neubtf_mi.model.importance_sampler.SamplerConfig` and
:class:`~neubtf_mi.train.options.SamplerOptions`"; ``train``'s defaults are
:class:`TrainOptions`' and ``image_fit``'s :class:`FitOptions`'. One seed, ``train.seed``, seeds the initial weights, the
batches and the sampler.

Four recipes are built in (:data:`BUILTIN`): ``default``, what ``neubtf train``
does (configuration 5, the relative loss at ``relative_eps`` 1); ``poster``, the
poster's configuration 4 with its loss and budget; ``mse``, configuration 4 with the MSE
loss (the default before configuration 5); and ``lobe-relative``, configuration 5 with
the relative loss at 0.05 (the fidelity suite's lowest glossy and conductor errors, a
worse photographed diffuse material: docs/fidelity.md). Every other recipe is a file:

* TOML (``.toml``): sections for what differs from the defaults (TOML has no null:
  an omitted key is the default)::

      description = "twice the latent channels and MLP width"
      [model]
      channels = 8
      hidden = 64
      [train]
      loss = "mse"

* a weights file (``.npz``): the recipe recorded in its ``info["recipe"]`` by the
  run that wrote it.

``neubtf train DATA --recipe FILE -o OUT`` trains a recipe; ``--set section.key=value``
changes one field (:meth:`Recipe.with_changes`, :func:`parse_setting`).
"""

from __future__ import annotations

import dataclasses
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from ..model.config import ModelConfig, config_key, config_number, poster_config
from .options import FitOptions, SamplerOptions, TrainOptions

NoneType = type(None)


def set_fields(section, names=None) -> dict:
    """The fields of ``section`` (a dataclass) that are not None, of ``names`` if given."""
    d = dataclasses.asdict(section)
    return {k: v for k, v in d.items() if v is not None and (names is None or k in names)}


@dataclass(frozen=True)
class DataRecipe:
    """The generator's options a recipe sets (None: the entry point's or the generator's
    default). ``directions``: a pair count or ``"auto"``; ``per_texel``: a bool or
    ``"auto"``; ``lods``: a count or ``"all"`` (every level down to one texel)."""
    resolution: int | None = None
    directions: int | str | None = None
    per_texel: bool | str | None = None
    spp: int | None = None
    lods: int | str | None = None
    distribution: str | None = None

    def generator_kwargs(self) -> dict:
        """The set fields as keyword arguments of :func:`neubtf_mi.data.generate.generate`."""
        out = set_fields(self)
        if out.get("lods") == "all":
            out["lods"] = None
        return out

    @property
    def name(self) -> str:
        """One name per distinct data design (``default`` when nothing is set)."""
        kw = set_fields(self)
        return "-".join(f"{k}={kw[k]}" for k in sorted(kw)) or "default"


@dataclass(frozen=True)
class ModelRecipe:
    """A configuration (1-5 or its name, stored as its number; the default 5, the
    poster's configuration 4 with an analytic lobe) and the fields of
    :class:`~neubtf_mi.model.ModelConfig` changed from it (None: the configuration's;
    ``resolution`` and ``parallax`` None: the dataset's)."""
    config: int | str = 5
    resolution: int | None = None
    levels: int | None = None
    channels: int | None = None
    pyramid_mode: str | None = None
    activation: str | None = None
    hidden: int | None = None
    depth: int | None = None
    parallax: bool | None = None
    angular: str | None = None
    visibility: bool | None = None
    z_min: float | None = None
    omega0: float | None = None
    offset_scale: float | None = None
    lobe: bool | None = None
    lobe_gain: float | None = None

    def __post_init__(self):
        object.__setattr__(self, "config", config_key(self.config))

    def overrides(self) -> dict:
        """The :class:`ModelConfig` fields this recipe sets."""
        out = set_fields(self)
        out.pop("config")
        return out

    def build(self, dataset, seed: int = 0) -> ModelConfig:
        """The configuration for ``dataset`` (:func:`dataset_config`)."""
        return dataset_config(dataset, self.config, seed=seed, **self.overrides())

    @classmethod
    def of(cls, cfg: ModelConfig) -> "ModelRecipe":
        """The recipe of an explicit configuration: every field set (the seed aside)."""
        fields = {k: v for k, v in cfg.to_dict().items() if k != "seed"}
        return cls(config=poster_number(cfg), **fields)


def poster_number(cfg: ModelConfig) -> int:
    """The configuration 1-5 with ``cfg``'s activation, pyramid mode and lobe."""
    number = config_number(cfg)
    if number is None:
        raise ValueError(f"no configuration has activation={cfg.activation!r}, "
                         f"pyramid_mode={cfg.pyramid_mode!r} and lobe={cfg.lobe!r}")
    return number


@dataclass(frozen=True)
class SamplerRecipe:
    """The learned importance sampler, a second phase after the BTF (``train``: run it).
    None: :class:`SamplerConfig`'s (``bins``, ``bands``, ``hidden``, ``cosine_share``)
    and :class:`SamplerOptions`' (``steps``, ``batch_size``, ``lr``) defaults.
    ``force``: attach it even where it does not pay in image space."""
    train: bool = False
    bins: int | None = None
    bands: int | None = None
    hidden: int | None = None
    cosine_share: float | None = None
    steps: int | None = None
    batch_size: int | None = None
    lr: float | None = None
    force: bool = False

    _CONFIG = ("bins", "bands", "hidden", "cosine_share")
    _OPTIONS = ("steps", "batch_size", "lr")

    def config(self, seed: int = 0):
        """The sampler's :class:`~neubtf_mi.model.importance_sampler.SamplerConfig`."""
        from ..model.importance_sampler import SamplerConfig
        return SamplerConfig(seed=seed, **set_fields(self, self._CONFIG))

    def options(self, seed: int = 0):
        """Its training options (:class:`~neubtf_mi.train.options.SamplerOptions`)."""
        return SamplerOptions(seed=seed, **set_fields(self, self._OPTIONS))


def dataset_config(dataset, which, **overrides) -> ModelConfig:
    """A configuration (1-5 or its name, or a :class:`ModelConfig`) sized for ``dataset``.

    The neural texture resolution defaults to the dataset's texel resolution,
    and the offset (parallax) module is dropped when the data has no parallax.
    """
    h, w = dataset.resolution
    base = {"resolution": max(h, w), "parallax": bool(dataset.effects.get("parallax", True))}
    if isinstance(which, ModelConfig):
        return which.replace(**overrides) if overrides else which
    return poster_config(which, **{**base, **overrides})


#: The sections of a recipe, in order: ``name: type``.
SECTIONS = {"data": DataRecipe, "model": ModelRecipe, "train": TrainOptions,
            "sampler": SamplerRecipe, "image_fit": FitOptions}


class RecipeError(ValueError):
    """A recipe (file, name or setting) that cannot be read: one line naming it."""


@dataclass(frozen=True)
class Recipe:
    """A training run written down (module doc). ``name`` and ``description`` label it
    and do not count in comparisons: two recipes are equal when they train alike."""
    data: DataRecipe = DataRecipe()
    model: ModelRecipe = ModelRecipe()
    train: TrainOptions = TrainOptions()
    sampler: SamplerRecipe = SamplerRecipe()
    image_fit: FitOptions = FitOptions()
    name: str = field(default="custom", compare=False)
    description: str = field(default="", compare=False)

    # -- building and changing ---------------------------------------------------------
    @classmethod
    def from_dict(cls, d: dict, source: str = "recipe") -> "Recipe":
        """A recipe from its dict (a TOML file's, a weights file's record); unknown
        sections and keys are refused with the valid names."""
        if not isinstance(d, dict):
            raise RecipeError(f"{source}: expected a table, got {type(d).__name__}")
        top = {"name", "description"}
        unknown = set(d) - set(SECTIONS) - top
        if unknown:
            raise RecipeError(f"{source}: unknown section(s) {sorted(unknown)}; valid: "
                              f"{', '.join(SECTIONS)} (and the keys name, description)")
        parts = {}
        for section, tp in SECTIONS.items():
            values = d.get(section) or {}
            if not isinstance(values, dict):
                raise RecipeError(f"{source}: [{section}] must be a table")
            for key, value in values.items():
                check_value(section, key, value, source)
            try:
                parts[section] = tp(**values)
            except (TypeError, ValueError) as exc:
                raise RecipeError(f"{source}: {exc}") from None
        labels = {k: str(d[k]) for k in top if k in d}
        return cls(**parts, **labels)

    def to_dict(self) -> dict:
        """Every field, ``None`` included (the weights file's JSON record)."""
        out = {"name": self.name, "description": self.description}
        for section in SECTIONS:
            out[section] = dataclasses.asdict(getattr(self, section))
        return out

    def with_changes(self, changes: dict, **labels) -> "Recipe":
        """This recipe with ``{"section.key": value}`` changed (checked like a file's)."""
        d = self.to_dict()
        for dotted, value in changes.items():
            section, key = split_key(dotted)
            d[section][key] = value
        d.update(labels)
        return Recipe.from_dict(d, "--set")

    def with_config(self, config) -> "Recipe":
        """This recipe with another poster configuration (``model.config``)."""
        return self.with_changes({"model.config": config})

    # -- files ----------------------------------------------------------------------
    @classmethod
    def load(cls, source) -> "Recipe":
        """A built-in name, a ``.toml`` recipe file or a weights file's recorded recipe."""
        text = str(source)
        if text in BUILTIN:
            return BUILTIN[text]
        path = Path(text)
        if path.suffix == ".toml":
            if not path.is_file():
                raise RecipeError(f"recipe {path}: no such file")
            try:
                d = tomllib.loads(path.read_text())
            except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
                raise RecipeError(f"recipe {path}: not valid TOML ({exc})") from None
            return cls.from_dict({"name": path.stem, **d}, f"recipe {path}")
        if path.suffix == ".npz":
            from ..model import weights
            recipe = cls.recorded(weights.info(path)["info"], path)
            if recipe is None:
                raise RecipeError(f"recipe {path}: this weights file records no recipe "
                                  "(written without one, e.g. by a Python script's own "
                                  "training loop)")
            return recipe
        raise RecipeError(f"recipe {text!r}: not a built-in name ({', '.join(BUILTIN)}) "
                          "nor a .toml or .npz file")

    @classmethod
    def recorded(cls, info: dict | None, path) -> "Recipe | None":
        """The recipe a weights file's ``info`` records (``path``: the file, for errors),
        or None when it records none."""
        record = (info or {}).get("recipe")
        return None if record is None else cls.from_dict(record, f"recipe recorded in {path}")

    def to_toml(self) -> str:
        """The recipe as a TOML file: the labels, then each section's fields that differ
        from the section's defaults (what :meth:`load` reads back as this recipe)."""
        lines = [f"name = {_toml(self.name)}"]
        if self.description:
            lines.append(f"description = {_toml(self.description)}")
        for section, tp in SECTIONS.items():
            mine, base = dataclasses.asdict(getattr(self, section)), dataclasses.asdict(tp())
            changed = {k: v for k, v in mine.items() if v != base[k]}
            if any(v is None for v in changed.values()):
                unset = [k for k, v in changed.items() if v is None]
                raise RecipeError(f"[{section}] {', '.join(unset)}: a default that is not "
                                  "None cannot be reset to None in TOML")
            if changed:
                lines += ["", f"[{section}]", *(f"{k} = {_toml(v)}" for k, v in changed.items())]
        return "\n".join(lines) + "\n"

    # -- what it builds -------------------------------------------------------------
    def model_config(self, dataset) -> ModelConfig:
        """The model configuration for ``dataset``, seeded by ``train.seed``."""
        return self.model.build(dataset, self.train.seed)

    def options(self, cfg: ModelConfig) -> TrainOptions:
        """The training options with the learning rate resolved for ``cfg``."""
        return self.train.for_config(cfg)


def _toml(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        return repr(value)
    return '"' + str(value).replace("\\", "\\\\").replace('"', '\\"') + '"'


BUILTIN = {
    # Configuration 5 with the relative loss at relative_eps 1 (MSE-like on diffuse texels,
    # relative at the glints). Fidelity suite, per-case means over seeds, worst per class:
    # diffuse 0.211 / glossy 0.266 / conductors 1.071 against the ``mse`` recipe's 0.208 /
    # 0.287 / 1.308 (experiments/relative-eps): level on diffuse, ahead on the rest.
    "default": Recipe(name="default", description=(
        "neubtf train's defaults: configuration 5 (an analytic GGX lobe), the relative "
        "loss at relative_eps 1")),
    "poster": Recipe(name="poster", description=(
        "the poster's configuration 4 with its loss (MAE + 10 MSE) and budget "
        "(15,000 steps of 4 x 512^2 queries)"),
        model=ModelRecipe(config=4),
        train=TrainOptions(steps=15000, batch_size=4 * 512 * 512, lr=1e-3, loss="poster")),
    # The default until configuration 5 (CHANGELOG): the ``mse`` and ``default`` rows of the
    # experiments before relative-eps.
    "mse": Recipe(name="mse", description=(
        "the poster's configuration 4 with the MSE loss at the default budget (the "
        "default before configuration 5)"),
        model=ModelRecipe(config=4), train=TrainOptions(loss="mse")),
    # The lowest glossy and conductor worst cases (per-case means over two seeds 0.247 /
    # 0.956 against the default's 0.266 / 1.071) but a darker, worse photographed diffuse
    # material at a grazing light (0.232 against 0.211; experiments/diffuse-seeds).
    "lobe-relative": Recipe(name="lobe-relative", description=(
        "configuration 5 (an analytic GGX lobe) trained with the relative loss at "
        "relative_eps 0.05: for glossy and conductor materials"),
        model=ModelRecipe(config=5), train=TrainOptions(loss="relative", relative_eps=0.05)),
}


# ----------------------------------------------------------------------------- settings

def valid_keys() -> list[str]:
    """Every ``section.key`` a setting may name."""
    return [f"{s}.{f.name}" for s, tp in SECTIONS.items() for f in dataclasses.fields(tp)]


def split_key(dotted: str) -> tuple[str, str]:
    section, _, key = str(dotted).partition(".")
    fields = {f.name for f in dataclasses.fields(SECTIONS[section])} if section in SECTIONS else ()
    if key not in fields:
        raise RecipeError(f"unknown recipe key {dotted!r}; valid keys: {', '.join(valid_keys())}")
    return section, key


_TYPES = {"int": int, "float": float, "str": str, "bool": bool, "None": NoneType}


def check_value(section: str, key: str, value, source: str = "recipe") -> None:
    """Refuse a value whose type the field does not take (a bool is no int; an int is a
    float), naming the key and the types it takes."""
    tp = {f.name: f.type for f in dataclasses.fields(SECTIONS[section])}.get(key)
    if tp is None:
        raise RecipeError(f"{source}: unknown key {section}.{key}; valid keys of "
                          f"[{section}]: {', '.join(f.name for f in dataclasses.fields(SECTIONS[section]))}")
    names = [t.strip() for t in tp.split("|")]
    ok = any((isinstance(value, _TYPES[n]) and not (n in ("int", "float")
                                                    and isinstance(value, bool)))
             or (n == "float" and isinstance(value, int) and not isinstance(value, bool))
             for n in names)
    if not ok:
        raise RecipeError(f"{source}: {section}.{key} = {value!r}: expected "
                          f"{' or '.join(names)}")


def parse_setting(text: str) -> tuple[str, object]:
    """``"section.key=value"`` of ``--set``: the key and the value read as a TOML value
    (``8``, ``1e-3``, ``true``, ``"x"``), a bare word as a string, ``none`` as None."""
    key, sep, raw = str(text).partition("=")
    if not sep:
        raise RecipeError(f"--set {text!r}: expected section.key=value")
    key = key.strip()
    split_key(key)
    raw = raw.strip()
    if raw.lower() in ("none", "null"):
        return key, None
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw
    return key, value


def build(recipe="default", changes=None, settings=()) -> Recipe:
    """The recipe an entry point's options describe: ``recipe`` (name, file or
    :class:`Recipe`), then ``changes`` (``{"section.key": value}``: the entry point's own
    options), then each ``"section.key=value"`` of ``settings`` (``--set``) in order."""
    base = recipe if isinstance(recipe, Recipe) else Recipe.load(recipe)
    changes = dict(changes or {})
    for text in settings:
        key, value = parse_setting(text)
        changes[key] = value
    return base.with_changes(changes) if changes else base
