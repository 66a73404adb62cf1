"""``python -m tplat_sensing.cli``: the ``tplat`` command (what scripts/bootstrap.sh's ``.venv/bin/tplat`` runs)."""

import sys

from tplat_sensing.cli import main

sys.exit(main())
