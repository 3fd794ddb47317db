"""``python -m swarmsim``: the ``swarmsim`` command."""

import sys

from swarmsim.cli.main import main

sys.exit(main())
