"""``python -m pipeline.nav.calibrate``: see :mod:`pipeline.nav.calibrate`."""

import sys

from pipeline.nav.calibrate.cli import main

sys.exit(main(sys.argv[1:]))
