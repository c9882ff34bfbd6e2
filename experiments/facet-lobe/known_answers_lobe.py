"""benchmarks/known_answers.py with constants of configuration 5's lobe
(``neubtf_mi/model/lobe.py``) changed: the leading ``NAME=VALUE`` arguments; the rest are
known_answers.py's own arguments. The experiment's patches (``git apply`` them first)
add the constants ``FRAME``, ``NEURAL_FRAME`` and ``NEURAL_KAPPA`` (README.md).

    python experiments/facet-lobe/known_answers_lobe.py KAPPA=0.25 --configs 5 \
        --out out/ka-kappa025 --answers facets-plastic-0.2 --result -
"""
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))
from neubtf_mi.model import lobe  # noqa: E402

args = sys.argv[1:]
while args and "=" in args[0] and not args[0].startswith("-"):
    name, value = args.pop(0).split("=", 1)
    if not hasattr(lobe, name):
        sys.exit(f"lobe has no constant {name!r}")
    kind = type(getattr(lobe, name))
    if kind is bool:
        if value.lower() not in ("true", "false"):
            sys.exit(f"{name}={value!r}: must be true or false")
        setattr(lobe, name, value.lower() == "true")
    else:
        setattr(lobe, name, kind(value))
    print(f"lobe.{name} = {getattr(lobe, name)}")
import _common  # noqa: E402
import known_answers  # noqa: E402

# The result file's command line: this wrapper's, with the constants it changed.
_command_line = _common.command_line
_common.command_line = lambda argv=None: _command_line(sys.argv[1:])
sys.exit(known_answers.main(args))
