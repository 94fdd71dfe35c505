"""The persistent compilation cache: a second process loads PPO's compiled update from disk."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("jax")

from markovrl.deep._jax import cache_dir

CHILD = """
import json, jax
hits = []
jax.monitoring.register_event_listener(
    lambda name, **kw: hits.append(name) if name == "/jax/compilation_cache/cache_hits" else None
)
from markovrl.deep.ppo import PPO, PPOConfig
from markovrl.envs.make import make_env
agent = PPO(make_env("CartPole-v1"), PPOConfig(n_envs=2, n_steps=16, batch_size=32, n_epochs=1,
                                               net_arch=(8,)))
agent.learn(32)
print(json.dumps({"hits": len(hits), "dir": jax.config.jax_compilation_cache_dir}))
"""


def _child(env: dict[str, str]) -> dict[str, object]:
    full = {**os.environ, "JAX_PLATFORMS": "cpu", **env}
    full.pop("JAX_COMPILATION_CACHE_DIR", None)
    out = subprocess.run(
        [sys.executable, "-c", CHILD], env=full, capture_output=True, text=True, check=True
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_second_process_loads_the_compiled_update_from_the_cache(tmp_path: Path) -> None:
    cache = tmp_path / "jax-cache"
    first = _child({"MARKOVRL_JAX_CACHE": str(cache)})
    assert first["dir"] == str(cache) and first["hits"] == 0
    stored = sorted(p.name.split("-")[0] for p in cache.iterdir())
    assert "jit_train_step" in stored
    assert "jit_packed_step" not in stored  # an MLP policy acts on the host: nothing to compile
    second = _child({"MARKOVRL_JAX_CACHE": str(cache)})
    assert second["hits"] >= 1  # at least the update
    assert sorted(p.name.split("-")[0] for p in cache.iterdir()) == stored  # nothing recompiled


def test_cache_location_and_off_switch(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.delenv("MARKOVRL_JAX_CACHE", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert cache_dir() == tmp_path / "markovrl" / "jax"
    monkeypatch.setenv("MARKOVRL_JAX_CACHE", str(tmp_path / "elsewhere"))
    assert cache_dir() == tmp_path / "elsewhere"
    for off in ("off", "OFF", "0", ""):
        monkeypatch.setenv("MARKOVRL_JAX_CACHE", off)
        assert cache_dir() is None
