"""The recipe options every training command shares: ``--recipe``, ``--config``,
``--steps`` and ``--set`` (:mod:`neubtf_mi.train.recipe`)."""

from __future__ import annotations

# The built-in recipes' names (neubtf_mi.train.recipe.BUILTIN), spelled out so that
# `--help` does not import Mitsuba (tests/test_recipe.py checks they agree).
BUILTIN_NAMES = "default, poster, mse, lobe-relative"
RECIPE_HELP = f"a built-in recipe ({BUILTIN_NAMES}), a .toml file or a weights file"

SET_HELP = ("change one field of the recipe, e.g. --set train.loss=poster --set "
            "model.channels=8 (repeatable; `neubtf recipe --keys` lists the keys)")


def add_recipe_arguments(parser, *, default: str | None = "default", config: str = "one",
                         steps: str = "train.steps", recipe_help: str = "") -> None:
    """``--recipe``, ``--config`` (``config``: ``"one"``, ``"list"`` or ``""`` for none),
    ``--steps`` (the field it sets) and ``--set`` on ``parser``."""
    g = parser.add_argument_group("the recipe (docs/training.md, \"Recipes\")")
    g.add_argument("--recipe", default=default, metavar="NAME|FILE",
                   help=recipe_help or f"{RECIPE_HELP} (the recipe it records) (default: default)")
    if config == "one":
        g.add_argument("--config", default=None,
                       help="configuration: the poster's 1/neumip, 2/sin, 3/cat, 4/sincat, or "
                            "5/lobe (default: the recipe's)")
    elif config == "list":
        g.add_argument("--config", default=None,
                       help="configuration(s), comma-separated: 1-5 or neumip, sin, cat, sincat, "
                            "lobe (default: the recipe's)")
    g.add_argument("--steps", type=int, default=None,
                   help=f"Adam steps ({steps}; default: the recipe's)")
    g.add_argument("--set", dest="settings", action="append", default=[],
                   metavar="SECTION.KEY=VALUE", help=SET_HELP)


def recipe_from_args(args, base=None, *, steps_key: str = "train.steps",
                     with_config: bool = True, changes=None):
    """The recipe of the options: ``base`` (default: ``--recipe``), then ``--config``
    (``with_config``: a single configuration), ``--steps`` into ``steps_key``, then each
    ``--set`` in order, then what the command itself fixes (``changes``, ``{"section.key":
    value}``: e.g. ``sampler.train`` for ``train-sampler``)."""
    from ..train.recipe import Recipe, build
    base = base if base is not None else Recipe.load(args.recipe)
    own = {}
    if with_config and getattr(args, "config", None) is not None:
        own["model.config"] = args.config
    if args.steps is not None:
        own[steps_key] = args.steps
    recipe = build(base, own, args.settings)
    return recipe.with_changes(changes) if changes else recipe


def material_recipe(model, path, recipe=None):
    """The base recipe of a command that continues a trained material: ``recipe`` (a
    name or file) when given, else the one the material at ``path`` records, else
    ``default``."""
    from ..train.recipe import Recipe
    if recipe is not None:
        return Recipe.load(recipe)
    return Recipe.recorded(model.info, path) or Recipe.load("default")


def config_list(text: str | None) -> list:
    """``--config 1,2,sin`` as a list (numbers as ints); None: ``[]``."""
    if text is None:
        return []
    out = [c.strip() for c in text.split(",") if c.strip()]
    if not out:
        raise ValueError("--config must name at least one configuration")
    from ..model import poster_config
    for c in out:
        poster_config(c)                        # a clear error for a bad entry
    return [int(c) if c.isdigit() else c for c in out]
