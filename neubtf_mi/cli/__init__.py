"""The ``neubtf`` command line.

Each sub-command is a module of this package (``neubtf_mi/cli/<command>.py``) that
exposes two functions, ``add_arguments(parser)`` and ``run(args) -> int``, over the
code it drives. This file only wires them up, so the list below reads as the
pipeline: data -> model -> training -> rendering.
"""

from __future__ import annotations

import argparse
from pathlib import Path
import importlib
import sys

#: (command, module, one-line help). A command's module is imported only when
#: that command runs (or shows its --help), so ``neubtf --help`` imports none of
#: them (it does import the package, whose ``__init__`` imports Mitsuba and Dr.Jit).
COMMANDS = (
    ("generate", "neubtf_mi.cli.generate", "render a synthetic BTF dataset with Mitsuba 3"),
    ("preview", "neubtf_mi.cli.preview", "write a contact sheet (PNG) of a dataset"),
    ("convert-ubo", "neubtf_mi.cli.convert_ubo", "convert a UBO2014 .btf file into our dataset format"),
    ("factorise", "neubtf_mi.cli.factorise", "a full-table dataset as a factorised table file (SVD)"),
    ("train", "neubtf_mi.cli.train", "train a neural BTF on a dataset"),
    ("recipe", "neubtf_mi.cli.recipe", "show or write a training recipe (TOML)"),
    ("fit-pbr", "neubtf_mi.cli.fit_pbr",
     "fit normal-mapped PBR maps (stock roughplastic/principled/roughconductor) to a dataset"),
    ("train-sampler", "neubtf_mi.cli.train_sampler",
     "add a learned importance sampler to a trained material (no dataset needed)"),
    ("eval", "neubtf_mi.cli.eval", "PSNR of a trained material on held-out directions"),
    ("ablate", "neubtf_mi.cli.ablate", "the poster's ablation: configurations 1-4 (and 5) on a suite"),
    ("train-suite", "neubtf_mi.cli.train_suite",
     "train every dataset of a folder (a material library), in-process or on Ray"),
    ("fit-images", "neubtf_mi.cli.fit_images",
     "fit a material to images of it through differentiable rendering"),
    ("render", "neubtf_mi.cli.render", "render a scene that uses neubtf materials"),
    ("validate", "neubtf_mi.cli.validate",
     "a material in a render vs. path-traced micro-geometry (PSNR, side-by-side PNG)"),
    ("bench", "neubtf_mi.cli.bench", "render speed: a scene's neubtf vs. diffuse, or materials side by side"),
    ("info", "neubtf_mi.cli.info", "describe a weights file (configuration, MB)"),
    ("view", "neubtf_mi.cli.view", "a material in the browser: one HTML page, networks in WebGL2"),
)


def weights_output(path, overwrite: bool, continues: bool = False, hint: str = "") -> Path:
    """``--output`` of a command that writes a weights file: it ends in ``.npz``, and an
    existing file is replaced only with ``--overwrite`` or when the run ``continues``
    it (its own checkpoint, or the input written in place). ``hint``: how else."""
    out = Path(path)
    if out.suffix != ".npz":
        raise ValueError(f"--output {out}: weights files end in .npz")
    if out.exists() and not overwrite and not continues:
        raise FileExistsError(f"--output {out}: already exists; pass --overwrite to replace "
                              f"it{hint}")
    return out


def resume_mode(args):
    """The training loop's ``resume``: ``"auto"`` (continue a checkpoint if there is one),
    or False with ``--restart``."""
    return False if args.restart else "auto"


def add_loop_arguments(parser, every: int, evaluation: str) -> None:
    """The training loop's options (a restart, checkpoints, progress), for every command
    that runs it (``train``, ``train-sampler``, ``fit-images``). An existing checkpoint
    of the output is continued unless ``--restart``."""
    parser.add_argument("--restart", action="store_true",
                        help="ignore the output's checkpoint (<stem>.ckpt.npz) instead of "
                             "continuing it")
    parser.add_argument("--every", type=int, default=every, metavar="N",
                        help=f"steps between checkpoints and {evaluation}")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument("--json", action="store_true", help="print the run's record as JSON")


def positive_int(text: str) -> int:
    """argparse type: an integer >= 1 (``--threads 0`` or ``-2`` is an argparse error)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {value}")
    return value


def add_scene_defines(p: argparse.ArgumentParser) -> None:
    """``-D NAME=VALUE`` (repeatable, into ``args.defines``): a scene parameter."""
    def define(text: str):
        if "=" not in text:
            raise argparse.ArgumentTypeError(f"-D takes NAME=VALUE, got {text!r}")
        name, value = text.split("=", 1)
        return name.strip(), value
    p.add_argument("-D", dest="defines", type=define, action="append", default=[],
                   metavar="NAME=VALUE",
                   help="set a scene parameter declared with <default name=...> "
                        "(e.g. -D res=256 -D material=materials/bumps.npz)")


#: Top-level options followed by a value (``--threads 2``, ``--variant cuda_ad_rgb``).
TAKES_VALUE = ("--threads", "--variant")


def command_of(argv: list[str]) -> str | None:
    """The sub-command ``argv`` names: its first word that is not a top-level option."""
    words = iter(argv)
    for word in words:
        if word in TAKES_VALUE:
            next(words, None)           # its value
        elif not word.startswith("-"):
            return word
    return None


class HelpFormatter(argparse.RawDescriptionHelpFormatter,
                    argparse.ArgumentDefaultsHelpFormatter):
    """Descriptions as written; ``(default: X)`` after an option's help only where it
    informs: not when the help already states its default, the default is None (the
    help says what happens then), the option is a flag (``--no-parallax``'s stored
    True is no default a user sets), or the option is required."""

    def _get_help_string(self, action):
        text = action.help or ""
        if ("default" in text.lower() or action.default in (None, argparse.SUPPRESS, [])
                or isinstance(action.default, bool) or action.nargs == 0
                or action.required):
            return text
        return super()._get_help_string(action)


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The parser; only ``command``'s sub-parser gets its arguments (its module imported)."""
    parser = argparse.ArgumentParser(
        prog="neubtf",
        description="Neural BTF materials for Mitsuba 3 (Dr.Jit). Pipeline: "
                    "generate data -> train -> eval -> render.",
        formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--threads", type=positive_int, default=None,
                        help="Dr.Jit worker threads (default: all cores)")
    # The choices are neubtf_mi.variant.SUPPORTED_VARIANTS (a test checks), written
    # out because importing that module loads Mitsuba, and --help stays instant.
    parser.add_argument("--variant", choices=("llvm_ad_rgb", "cuda_ad_rgb"), default=None,
                        help="Mitsuba variant: llvm_ad_rgb (CPU) or cuda_ad_rgb (GPU) "
                             "(default: $NEUBTF_VARIANT, else llvm_ad_rgb)")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, module, help_text in COMMANDS:
        p = sub.add_parser(name, help=help_text, description=help_text,
                           formatter_class=HelpFormatter)
        p.set_defaults(_module=module)
        if name == command:
            importlib.import_module(module).add_arguments(p)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser(command_of(argv))
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 0
    from ..variant import set_variant
    try:
        set_variant(args.variant)
    except RuntimeError as exc:      # VariantError, or no usable libLLVM
        print(f"neubtf: error: {exc}", file=sys.stderr)
        return 2
    if args.threads is not None:
        import drjit as dr
        dr.set_thread_count(args.threads)
    try:
        return importlib.import_module(args._module).run(args) or 0
    except KeyboardInterrupt:
        print("\ninterrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:          # e.g. `neubtf info ... | head`
        sys.stderr.close()
        return 0
    except (ValueError, FileNotFoundError, FileExistsError, RuntimeError) as exc:
        # Known failure modes carry messages that name the file/parameter. Mitsuba
        # wraps a plugin's exception with its Python traceback: keep the message.
        text = str(exc).replace(" Traceback (most recent call last):", "")
        lines = [l for l in text.splitlines() if not l.startswith("  File ")]
        print(f"neubtf {args.command}: error: " + "\n".join(lines), file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
