"""``python -m jumbo``: the ``jumbo`` command."""

import sys

from jumbo.cli import main

sys.exit(main())
