"""``python -m gridnav.cli``: the command line, as the ``gridnav`` script runs it."""

import sys

from gridnav.cli import main

sys.exit(main())
