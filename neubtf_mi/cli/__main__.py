"""``python -m neubtf_mi.cli``: the ``neubtf`` command."""

import sys

from . import main

sys.exit(main())
