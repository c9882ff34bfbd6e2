"""``neubtf recipe [NAME|FILE] [--set K=V ...] [-o FILE.toml]``: show or write a recipe."""

from __future__ import annotations

from .recipe_options import BUILTIN_NAMES, RECIPE_HELP, SET_HELP


def add_arguments(parser) -> None:
    parser.description = (
        "Print a training recipe as TOML (the file `neubtf train --recipe` reads): a built-in "
        f"one ({BUILTIN_NAMES}), a .toml file or the recipe a weights file records, with "
        "--set changes; -o writes it. --keys lists every key --set takes.")
    parser.add_argument("recipe", nargs="?", default="default", metavar="NAME|FILE",
                        help=RECIPE_HELP)
    parser.add_argument("--set", dest="settings", action="append", default=[],
                        metavar="SECTION.KEY=VALUE", help=SET_HELP)
    parser.add_argument("-o", "--output", default=None, help="write the TOML file here")
    parser.add_argument("--keys", action="store_true", help="list the keys and their defaults")


def run(args) -> int:
    import dataclasses

    from ..atomic import atomic_write_text
    from ..train.recipe import SECTIONS, build

    if args.keys:
        for section, tp in SECTIONS.items():
            for f in dataclasses.fields(tp):
                default = getattr(tp(), f.name)
                print(f"{section}.{f.name} = {default!r}  ({f.type})")
        return 0
    text = build(args.recipe, settings=args.settings).to_toml()
    if args.output is None:
        print(text, end="")
    else:
        atomic_write_text(args.output, text)
        print(f"wrote {args.output}")
    return 0
