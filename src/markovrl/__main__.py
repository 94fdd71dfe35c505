"""``python -m markovrl`` runs the command line."""

import sys

from markovrl.cli import main

sys.exit(main())
