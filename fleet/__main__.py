"""``python -m fleet``: the ``fleet`` command line."""

import sys

from fleet.cli import main

sys.exit(main())
