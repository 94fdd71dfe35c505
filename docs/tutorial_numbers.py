"""The tutorial's commands and the output it prints for them: read, rerun, compare, update.

docs/tutorial.md shows ``sh`` blocks of ``markovrl`` commands, each followed by zero or
more plain blocks of what they print (an excerpt: ``...`` stands for lines left out).
:func:`blocks` reads them; :func:`run_script` reruns a block's commands with the shown
seeds and budgets; :func:`mismatches` says which printed lines the rerun no longer
prints (in order, timings aside); :func:`refreshed` rewrites an excerpt with the numbers
the rerun printed. ``tests/test_docs_tutorial.py`` fails on any mismatch and
``make docs`` (``docs/make_figures.py``, step ``numbers``) refreshes them.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path

TUTORIAL = Path(__file__).resolve().with_name("tutorial.md")
ROOT = TUTORIAL.parent.parent

_FENCE = re.compile(r"^```([a-z]*)\n(.*?)^```[ \t]*$", re.M | re.S)
_TIME = re.compile(r"\b\d+(?:\.\d+)? s\b")  # "in 0.318 s", "trained for 1.4 s": not results
_NUMBER = re.compile(r"-?\d+(?:\.\d+)?(?:e[-+]?\d+)?")
_LONG = ("markovrl train", "markovrl ablate", "markovrl sweep", "markovrl demo")


@dataclass
class Block:
    """One ``sh`` block of the tutorial and the output blocks printed after it."""

    line: int  # where the sh block starts in tutorial.md (1-based)
    script: str
    outputs: list[tuple[int, int]] = field(default_factory=list)  # (start, end) in the text

    @property
    def slow(self) -> bool:
        return any(cmd in self.script for cmd in _LONG)

    @property
    def runnable(self) -> bool:
        """Every command is ``markovrl ...`` on the tutorial's own files (no placeholders)."""
        lines = [ln for ln in _commands(self.script) if ln]
        return bool(lines) and all(
            ln.startswith(("markovrl ", "for ", "done")) and "RUN_DIR" not in ln for ln in lines
        )


def _commands(script: str) -> list[str]:
    text = script.replace("\\\n", " ")
    return [re.sub(r"\s+#.*$", "", ln).strip() for ln in text.splitlines()]


def blocks(text: str) -> list[Block]:
    """The tutorial's ``sh`` blocks, each with the plain blocks that follow it."""
    found: list[Block] = []
    current: Block | None = None
    for m in _FENCE.finditer(text):
        lang, body = m.group(1), m.group(2)
        if lang == "sh":
            current = Block(text.count("\n", 0, m.start()) + 1, body)
            found.append(current)
        elif lang == "" and current is not None:
            current.outputs.append((m.start(2), m.end(2)))
        else:
            current = None
    return found


def run_script(script: str, cwd: Path, timeout: float = 1800) -> str:
    """Run a block's commands in ``cwd``; return what they printed (stdout, then stderr).

    A block of plain ``markovrl ...`` lines runs in this process (``markovrl.cli.main``,
    one import for all blocks); anything else (a shell loop) runs under bash.
    """
    lines = [ln for ln in _commands(script) if ln]
    if lines and all(ln.startswith("markovrl ") for ln in lines):
        return _run_in_process(lines, cwd)
    prelude = f'markovrl() {{ "{sys.executable}" -m markovrl "$@"; }}\n'
    env = dict(os.environ)
    env.setdefault("MPLBACKEND", "Agg")
    env.setdefault("JAX_PLATFORMS", "cpu")
    out = subprocess.run(
        ["bash", "-c", prelude + script],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=timeout,
        env=env,
    )
    return out.stdout + out.stderr


def _run_in_process(lines: list[str], cwd: Path) -> str:
    import contextlib
    import io
    import shlex

    from markovrl.cli import main

    out, err = io.StringIO(), io.StringIO()
    before = Path.cwd()
    os.chdir(cwd)
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            for line in lines:
                main(shlex.split(line)[1:])
    finally:
        os.chdir(before)
    return out.getvalue() + err.getvalue()


def _normal(line: str) -> str:
    return _TIME.sub("<time> s", line.rstrip())


def _shape(line: str) -> str:
    return _NUMBER.sub("#", _normal(line))


def expected_lines(excerpt: str) -> list[str]:
    return [ln for ln in excerpt.splitlines() if ln.strip() and ln.strip() != "..."]


def mismatches(excerpt: str, printed: str) -> list[str]:
    """The excerpt's lines that the rerun did not print, in order (timings may differ)."""
    actual = [_normal(ln) for ln in printed.splitlines()]
    missing, i = [], 0
    for want in expected_lines(excerpt):
        w = _normal(want)
        j = next((k for k in range(i, len(actual)) if actual[k] == w), None)
        if j is None:
            missing.append(want)
        else:
            i = j + 1
    return missing


def refreshed(excerpt: str, printed: str) -> str:
    """The excerpt with each line replaced by the rerun's line of the same shape, in order.

    A line's shape is its text with every number masked, so a drifted number is updated
    while the excerpt keeps its choice of lines. Lines whose shape no longer occurs stay.
    """
    actual = printed.splitlines()
    shapes = [_shape(ln) for ln in actual]
    out, i = [], 0
    for line in excerpt.splitlines():
        if not line.strip() or line.strip() == "...":
            out.append(line)
            continue
        s, w = _shape(line), _normal(line)
        j = next((k for k in range(i, len(actual)) if _normal(actual[k]) == w), None)
        if j is None:  # the line changed: the next one of the same shape is its new form
            j = next((k for k in range(i, len(actual)) if shapes[k] == s), None)
        if j is None:
            out.append(line)
        else:
            out.append(line if _normal(line) == _normal(actual[j]) else actual[j])
            i = j + 1
    return "\n".join(out) + ("\n" if excerpt.endswith("\n") else "")


def prepare(cwd: Path) -> None:
    """Make ``cwd`` look like the repository root for the tutorial's relative paths."""
    cwd.mkdir(parents=True, exist_ok=True)
    if cwd.resolve() != ROOT.resolve():
        link = cwd / "examples"
        if not link.exists():
            link.symlink_to(ROOT / "examples")
    (cwd / "docs" / "figures").mkdir(parents=True, exist_ok=True)


MINATAR_RESULTS = ROOT / "benchmarks" / "results" / "minatar_breakout_1m.json"


def minatar_rows(data: dict) -> list[str]:
    """The tutorial's MinAtar table rows, one per seed, from the benchmark's JSON."""
    rows = []
    for run in data["runs"]:
        curve = {p["frames"]: p["mean_return_100"] for p in run["curve"]}
        end = run["curve"][-1]["frames"]
        tail = [p["mean_return_100"] for p in run["curve"] if p["frames"] > end - 100_000]
        rows.append(
            f"| {run['seed']} | {curve[500_000]:.2f} | {curve[1_000_000]:.2f} | "
            f"{sum(tail) / len(tail):.2f} | {run['greedy_eval']['mean_return']:.1f} |"
        )
    return rows


def minatar_greedy_words(data: dict) -> str:
    """The prose's greedy figure: the one seed's return, or the range over the seeds."""
    g = sorted(run["greedy_eval"]["mean_return"] for run in data["runs"])
    return (
        f"{g[0]:.0f}"
        if len(g) == 1 or round(g[0]) == round(g[-1])
        else f"{g[0]:.0f} to {g[-1]:.0f}"
    )


MINATAR_5M_RESULTS = ROOT / "benchmarks" / "results" / "minatar_breakout_5m.json"
MINATAR_ROOFLINE_RESULTS = ROOT / "benchmarks" / "results" / "minatar_roofline.json"


def minatar_roofline_words(data: dict) -> str:
    """The tutorial's sentence on what a 5M-frame seed's hours are spent on, from
    ``benchmarks/minatar_roofline.py``'s JSON (the median round)."""
    return (
        f"one gradient step a frame, {data['update_flops'] / 1e6:.0f}M floating-point "
        f"operations each, which this core runs at about {data['update_gflops']:.0f} GFLOP/s, "
        f"so 5M frames of updates alone take about {data['minutes_at_update_rate']:.0f} minutes"
    )


def _and(xs: list[str]) -> str:
    """``a``, ``a and b``, ``a, b and c``."""
    return xs[0] if len(xs) == 1 else ", ".join(xs[:-1]) + " and " + xs[-1]


def minatar_5m_words(data: dict) -> dict[str, str]:
    """The tutorial's 5M-frame sentences, from that benchmark's JSON: per seed, the training
    return at 5M frames, the curve's mean over its last 500k frames, the greedy return and
    the hours the seed took; and the range the curves wander in from 1M frames on."""
    runs = data["runs"]
    at_end, tail, greedy, hours = [], [], [], []
    for run in runs:
        curve = run["curve"]
        end = curve[-1]["frames"]
        last = [p["mean_return_100"] for p in curve if p["frames"] > end - 500_000]
        at_end.append(f"{curve[-1]['mean_return_100']:.2f}")
        tail.append(f"{sum(last) / len(last):.2f}")
        greedy.append(f"{run['greedy_eval']['mean_return']:.1f}")
        hours.append(f"{run['command_seconds'] / 3600:.1f}")
    later = [p["mean_return_100"] for r in runs for p in r["curve"] if p["frames"] >= 1_000_000]
    one = len(runs) == 1
    seeds = _and([str(r["seed"]) for r in runs])
    return {
        "sentence": (
            f"{'Seed' if one else 'Seeds'} {seeds} carried on to the paper's 5M frames "
            f"{'ends with a training return' if one else 'end with training returns'} of "
            f"{_and(at_end)} (the paper's 10.0; {_and(tail)} averaged over "
            f"{'the curve' if one else 'each curve'}'s last 500k frames) and "
            f"{'a greedy return' if one else 'greedy returns'} of {_and(greedy)}, after "
            f"{_and(hours)} hours"
        ),
        "wander": (
            f"{'its moving average wanders' if one else 'their moving averages wander'} "
            f"between {min(later):.1f} and {max(later):.1f}"
        ),
    }
