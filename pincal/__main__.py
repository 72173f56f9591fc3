"""``python -m pincal`` runs the command line."""

import sys

from pincal.cli import main

sys.exit(main())
