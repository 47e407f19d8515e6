"""``python -m urdfcal``."""

import sys

from urdfcal.cli import main

sys.exit(main())
