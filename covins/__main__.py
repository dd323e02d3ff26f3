"""``python -m covins`` runs the command line."""

import sys

from covins.cli import main

sys.exit(main())
