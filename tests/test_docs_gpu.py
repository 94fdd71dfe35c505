"""docs/gpu.md's prepared GPU command: every step it runs exists with the flags it passes,
and the wheels it installs are the packages the GPU machine lacks and markovrl needs."""

from __future__ import annotations

import re
import shlex
import subprocess
import sys
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "benchmarks" / "gpu_session.sh"


def steps() -> list[list[str]]:
    """The ``python3 -m benchmarks.X ...`` commands of the script, continuation lines joined."""
    text = SCRIPT.read_text().replace("\\\n", " ")
    found = []
    for line in text.splitlines():
        m = re.search(r"python3 -m (benchmarks\.\w+)(.*)", line)
        if m and line.lstrip().startswith("step "):
            found.append([m.group(1), *shlex.split(m.group(2))])
    return found


def test_the_script_is_valid_bash_with_three_measurements() -> None:
    subprocess.run(["bash", "-n", str(SCRIPT)], check=True)
    assert [s[0] for s in steps()] == [
        "benchmarks.gpu_breakout",
        "benchmarks.minatar_scan",
        "benchmarks.minatar_breakout",
    ]


def test_every_flag_the_script_passes_is_one_its_benchmark_takes() -> None:
    for module, *args in steps():
        helptext = subprocess.run(
            [sys.executable, "-m", module, "--help"],
            cwd=ROOT,
            capture_output=True,
            text=True,
            check=True,
        ).stdout
        for flag in (a for a in args if a.startswith("--")):
            assert re.search(rf"{re.escape(flag)}\b", helptext), (module, flag)


def test_the_wheels_are_what_markovrl_needs_beyond_the_gpu_image() -> None:
    """`make gpu-wheels` fetches gymnasium (and its one dependency the image lacks), ale-py
    and tomli-w, at the versions constraints.txt pins; the rest of markovrl's
    dependencies are in the image (docs/gpu.md)."""
    make = (ROOT / "Makefile").read_text()
    block = make[make.index("gpu-wheels:") :].split("\n\n")[0].replace("\\\n", " ")
    pinned = dict(re.findall(r"\b([a-z][a-z0-9-]*)==([0-9][0-9.]*)", block))
    assert set(pinned) == {"gymnasium", "farama-notifications", "ale-py", "tomli-w"}
    constraints = dict(
        re.findall(r"^([a-z][a-z0-9-]*)==(\S+)", (ROOT / "constraints.txt").read_text(), re.M)
    )
    for name in ("gymnasium", "ale-py"):
        assert pinned[name] == constraints[name], name
    deps = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["dependencies"]
    names = {re.split(r"[<>=\[ ]", d)[0] for d in deps}
    in_image = {"numpy", "scipy", "numba", "rich", "matplotlib", "safetensors"}
    assert names - in_image == {"gymnasium", "tomli-w"}
    assert "--python-version 3.12" in block


def test_the_steps_limits_add_up_to_at_most_eight_minutes() -> None:
    """docs/gpu.md promises one command of at most 8 minutes at the default settings."""
    text = SCRIPT.read_text()
    minutes = re.search(r"GPU_BREAKOUT_MINUTES:-(\d+)", text)
    assert minutes is not None
    total = 0
    for limit in re.findall(r"^step (\S+)", text, re.M):
        expr = limit.removeprefix("$((").removesuffix("))")
        expr = expr.replace("GPU_BREAKOUT_MINUTES", minutes.group(1))
        assert re.fullmatch(r"[\d *+]+", expr), limit
        total += eval(expr)  # digits, spaces, * and + only (checked above)
    assert 0 < total <= 8 * 60
