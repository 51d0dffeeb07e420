"""``python -m multilayer_skin …`` runs the command-line interface."""

import sys

from .addon.cli import main

sys.exit(main())
