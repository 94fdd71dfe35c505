"""``python -m markovrl`` runs the command line.

``python -m`` puts the current directory first on ``sys.path``; ``markovrl/__init__.py``
takes it off before importing anything, so that a ``.py`` file in a downloaded run folder
is never imported in place of a library when ``python -m markovrl eval .`` runs inside it.
"""

from markovrl.cli import entry

entry()
