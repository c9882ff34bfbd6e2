"""benchmarks/known_answers.py with configuration 5's lobe bound ``lobe.KAPPA`` changed
(the first argument); the rest are known_answers.py's own arguments.

    python experiments/fresnel/known_answers_kappa.py 0.5 --configs 5 --out out/ka-kappa05 \
        --answers facets-plastic-0.2 --result experiments/fresnel/known_answers_kappa05.md
"""
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))
from neubtf_mi.model import lobe  # noqa: E402

lobe.KAPPA = float(sys.argv[1])
import known_answers  # noqa: E402

sys.exit(known_answers.main(sys.argv[2:]))
