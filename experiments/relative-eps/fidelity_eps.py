"""benchmarks/fidelity_suite.py with the ``relative`` loss's ``RELATIVE_EPS``
(``neubtf_mi/train/loss.py``) changed: the leading ``RELATIVE_EPS=VALUE`` argument; the
rest are fidelity_suite.py's own arguments. The recipe files of this folder name the
value in their name and description (the weights file does not record the constant).

    python experiments/relative-eps/fidelity_eps.py RELATIVE_EPS=0.2 \
        --recipes experiments/relative-eps/recipes/lobe-relative-eps0.2.toml --seeds 2 \
        --out out/fidelity --result experiments/relative-eps/fidelity_suite.md
"""
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))
from neubtf_mi.train import loss  # noqa: E402

args = sys.argv[1:]
if not args or not args[0].startswith("RELATIVE_EPS="):
    sys.exit("usage: fidelity_eps.py RELATIVE_EPS=VALUE [fidelity_suite.py arguments]")
loss.RELATIVE_EPS = float(args.pop(0).split("=", 1)[1])
if not loss.RELATIVE_EPS > 0:
    sys.exit(f"RELATIVE_EPS={loss.RELATIVE_EPS}: must be positive")
print(f"loss.RELATIVE_EPS = {loss.RELATIVE_EPS}")
import _common  # noqa: E402
import fidelity_suite  # noqa: E402

# The result file's command line: this wrapper's, with the constant it changed.
_command_line = _common.command_line
_common.command_line = lambda argv=None: _command_line(sys.argv[1:])
sys.exit(fidelity_suite.main(args))
