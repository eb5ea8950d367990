"""``python -m beltgrasp``: the ``beltgrasp`` command."""

import sys

from beltgrasp.cli import main

sys.exit(main())
