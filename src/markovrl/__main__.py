"""``python -m markovrl`` runs the command line.

``python -m`` puts the current directory first on ``sys.path``; it is taken off before the
command imports anything more, so that a ``.py`` file in a downloaded run folder is not
imported in place of a library when ``python -m markovrl eval .`` runs inside it. (The
modules ``import markovrl`` itself needs are imported before this file runs; the
``markovrl`` script, or ``python -P -m markovrl``, never looks in the current directory.)
"""

import os
import sys

if sys.path and not sys.flags.safe_path and sys.path[0] in ("", os.getcwd()):
    del sys.path[0]

from markovrl.cli import main

sys.exit(main())
