"""The prepared GPU Breakout script runs end to end on a CPU (a tiny budget) and reports its figures."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow  # a fresh process: imports, JIT and one whole evaluation game
def test_gpu_breakout_script_smoke_on_cpu(tmp_path):
    cmd = [sys.executable, "-m", "benchmarks.gpu_breakout", "--device", "cpu"]
    cmd += ["--minutes", "0.5", "--steps", "300", "--learning-starts", "100"]
    cmd += ["--buffer-size", "2000", "--eval-episodes", "1", "--out", str(tmp_path)]
    done = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    data = json.loads((tmp_path / "gpu_breakout_cpu.json").read_text())
    assert data["platform"] == "cpu"
    assert data["steps"] == 300 and data["updates"] == (300 - 100) // 4
    assert data["replay_memory"]["bytes_per_transition"] <= 7200
    assert data["eval"]["epsilon"] == 0.05 and data["eval"]["episodes"] == 1
    assert "eval score" in (tmp_path / "gpu_breakout_cpu.md").read_text()
