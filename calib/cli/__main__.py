"""``python -m calib.cli ...``: the command line, as the ``calib`` script runs it."""

import sys

from .entry import main

sys.exit(main())
