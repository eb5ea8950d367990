"""``python -m beltgrasp.cli``: the ``beltgrasp`` command."""

import sys

from beltgrasp.cli import main

sys.exit(main())
