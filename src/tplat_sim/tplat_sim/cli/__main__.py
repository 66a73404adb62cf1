"""``python -m tplat_sim.cli``: the ``tplat`` command with tplat_sim's verbs."""

import sys

from tplat_sim.cli import main

sys.exit(main())
