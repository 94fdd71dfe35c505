"""Fixtures shared by the test modules."""

from __future__ import annotations

import subprocess
import sys
from collections.abc import Callable, Iterator
from contextlib import AbstractContextManager, contextmanager
from pathlib import Path

import pytest


@contextmanager
def _held_elsewhere(folder: Path) -> Iterator[int]:
    """Another process holding ``folder`` (markovrl.runs.hold_folder) until the block
    ends, when it is killed outright; yields its pid."""
    code = (
        "import sys, time\n"
        "from pathlib import Path\n"
        "from markovrl.runs import hold_folder\n"
        "held = hold_folder(Path(sys.argv[1]))\n"
        "print('held', flush=True)\n"
        "time.sleep(120)\n"
    )
    proc = subprocess.Popen(
        [sys.executable, "-c", code, str(folder)], stdout=subprocess.PIPE, text=True
    )
    try:
        assert proc.stdout is not None and proc.stdout.readline().strip() == "held"
        yield proc.pid
    finally:
        proc.kill()
        proc.wait()


@pytest.fixture
def held_elsewhere() -> Callable[[Path], AbstractContextManager[int]]:
    """``with held_elsewhere(folder) as pid:``: the folder is in use by process ``pid``."""
    return _held_elsewhere
