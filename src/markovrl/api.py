"""The Python surface: agents by name, ``load`` for any run or checkpoint, the shipped presets.

What ``from markovrl import DQN, QLearning, load`` gives. The agent classes are the
library's own (:mod:`markovrl.tabular`, :mod:`markovrl.deep`), found through the
algorithm registry (:mod:`markovrl.algorithms`) so that importing markovrl imports
neither JAX nor numba until a deep agent is asked for. :func:`load` opens a run
directory (``runs/dqn-CartPole-v1-.../``, whose ``checkpoint/`` it finds) or a checkpoint
directory written by ``agent.save(dir)``, and rebuilds the agent with its environment.
:func:`presets` lists the presets shipped in ``markovrl/presets/`` with the algorithms
and environment each is for.
"""

from __future__ import annotations

import json
import os
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

from markovrl.algorithms import get_algorithm
from markovrl.errors import CheckpointError, ConfigError

__all__ = [
    "AGENT_NAMES",
    "PresetInfo",
    "agent_class",
    "checkpoint_of",
    "env_of",
    "find_checkpoint",
    "load",
    "presets",
    "read_checkpoint_of",
]

AGENT_NAMES: dict[str, str] = {
    "QLearning": "q-learning",
    "SARSA": "sarsa",
    "ExpectedSARSA": "expected-sarsa",
    "DoubleQLearning": "double-q-learning",
    "MonteCarlo": "monte-carlo",
    "DQN": "dqn",
    "A2C": "a2c",
    "PPO": "ppo",
}
"""Python name of each agent class -> its algorithm name (``markovrl train NAME``)."""

CHECKPOINT_DIR = "checkpoint"  # the run directory's checkpoint, as markovrl.training writes it
STATE_FILE = "state.json"  # what marks a checkpoint directory (markovrl.checkpoint)


def agent_class(name: str) -> Any:
    """The agent class called ``name`` (``"DQN"``) or registered as ``name`` (``"dqn"``)."""
    algo = AGENT_NAMES.get(name, name)
    return get_algorithm(algo).load()


def find_checkpoint(path: str | os.PathLike[str]) -> tuple[Path, Path | None]:
    """``(checkpoint_dir, run_dir or None)`` for a run directory or a checkpoint directory.

    A folder that is neither is refused with a :class:`~markovrl.errors.CheckpointError`
    that says what it lacks.
    """
    p = Path(path)
    if not p.exists():
        raise CheckpointError(f"no such run or checkpoint directory: {p}")
    if not p.is_dir():
        raise CheckpointError(
            f"{p} is a file; load takes a run directory or a checkpoint directory"
        )
    if (p / STATE_FILE).is_file():
        parent = p.parent
        return p, (parent if (parent / "config.toml").is_file() else None)
    if (p / CHECKPOINT_DIR / STATE_FILE).is_file():
        return p / CHECKPOINT_DIR, p
    if (p / "config.toml").is_file():
        raise CheckpointError(
            f"{p} is a run directory without a checkpoint ({CHECKPOINT_DIR}/{STATE_FILE} is "
            "missing: the run stopped before it saved)"
        )
    from markovrl.batch_runs import is_batch, seed_dirs

    if is_batch(p):
        raise CheckpointError(
            f"{p} is a batch of seeds, a run folder each: load one of them, such as "
            f"{seed_dirs(p)[0]}"
        )
    raise CheckpointError(
        f"{p} is neither a markovrl run directory (config.toml and {CHECKPOINT_DIR}/) nor a "
        f"checkpoint directory ({STATE_FILE})"
    )


def checkpoint_of(path: str | os.PathLike[str], env: Any = None) -> tuple[Path, Any]:
    """Where an agent class's ``load(path, env)`` reads, and on which env: a run directory
    means its ``checkpoint/``; when ``env`` is None, a run directory, or a checkpoint in
    one (``checkpoint/``, ``best/``), gives the environment the run's ``config.toml``
    names, id and keyword arguments. Any other path is read as it is, so that a checkpoint
    cut short by a crash still falls back to the complete one a save left beside it
    (:func:`markovrl.checkpoint.load_checkpoint`)."""
    p, env, _ = _checkpoint_and_run_env(path, env)
    return p, env


def _checkpoint_and_run_env(path: str | os.PathLike[str], env: Any) -> tuple[Path, Any, str | None]:
    """:func:`checkpoint_of`, and the env id taken from the run's ``config.toml`` (or None)."""
    p = Path(path)
    run_dir: Path | None = None
    if (p / "config.toml").is_file() and not (p / STATE_FILE).is_file():
        run_dir, p = p, p / CHECKPOINT_DIR
    elif (p.parent / "config.toml").is_file():
        run_dir = p.parent
    run_env: str | None = None
    if env is None and run_dir is not None:
        from markovrl.envs.make import make_env
        from markovrl.runs import Run

        r = Run.open(run_dir).read_config().get("run", {})
        if isinstance(r, dict) and isinstance(r.get("env"), str):
            kwargs = r.get("env_kwargs", {})
            if not isinstance(kwargs, dict):
                raise CheckpointError(f"{run_dir}/config.toml: [run] env_kwargs is not a table")
            run_env = r["env"]
            env = make_env(run_env, **kwargs)
    return p, env, run_env


def read_checkpoint_of(
    path: str | os.PathLike[str], env: Any, algo: str
) -> tuple[Path, Any, dict[str, Any], dict[str, Any]]:
    """``(checkpoint, env, arrays, state)`` for ``algo``'s class-level ``load``: the
    checkpoint ``path`` means and the env (:func:`checkpoint_of`), read
    (:func:`markovrl.checkpoint.load_checkpoint`).

    Raises:
        CheckpointError: the checkpoint is another algorithm's (the message names the
            class that reads it).
    """
    from markovrl.checkpoint import load_checkpoint

    directory, env, run_env = _checkpoint_and_run_env(path, env)
    arrays, state = load_checkpoint(directory)
    saved = state.get("algo")
    if saved != algo:
        reader = next((k for k, v in AGENT_NAMES.items() if v == saved), None)
        hint = f"; {reader}.load or markovrl.load reads it" if reader else ""
        raise CheckpointError(f"{directory} holds a {saved} checkpoint, not {algo}{hint}")
    trained_on = state.get("env_id")
    if run_env is not None and isinstance(trained_on, str) and trained_on != run_env:
        raise CheckpointError(
            f"{directory.parent}/config.toml names the env {run_env!r}, but {directory} was "
            f"trained on {trained_on!r}: the run folder's files disagree (markovrl.load(path, "
            "env=...) loads it on another environment)"
        )
    return directory, env, arrays, state


def env_of(state: Mapping[str, Any], env: Any, checkpoint: str | os.PathLike[str]) -> Any:
    """The environment a loaded checkpoint's agent is built on: ``env`` (an id or an env),
    else the id the checkpoint recorded (a registry name only: it imports nothing).

    Raises:
        CheckpointError: neither is there.
    """
    from markovrl.envs.make import make_env

    if env is None:
        env = state.get("env_id")
        if not isinstance(env, str) or not env:
            raise CheckpointError(f"checkpoint {checkpoint} names no environment; pass env=")
    return make_env(env) if isinstance(env, str) else env


def _saved_state(checkpoint: Path) -> dict[str, Any]:
    """The ``state`` table of a checkpoint's JSON, read without loading its arrays."""
    try:
        meta = json.loads((checkpoint / STATE_FILE).read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        raise CheckpointError(f"{checkpoint / STATE_FILE} is corrupted: {exc}") from None
    state = meta.get("state") if isinstance(meta, dict) else None
    if not isinstance(state, dict):
        raise CheckpointError(f"{checkpoint} is not a markovrl checkpoint (no state table)")
    return state


def load(path: str | os.PathLike[str], env: Any = None) -> Any:
    """The agent saved in ``path``: a run directory (its ``checkpoint/``) or a checkpoint.

    The environment is, in order: ``env`` (an id or an env), the run's ``config.toml``
    (id and keyword arguments), or the id the checkpoint recorded. The agent acts as the
    saved one did; ``learn`` goes on training it.
    """
    checkpoint, _ = find_checkpoint(path)
    state = _saved_state(checkpoint)
    algo = state.get("algo")
    if not isinstance(algo, str):
        raise CheckpointError(f"{checkpoint} does not say which algorithm saved it")
    try:
        cls = get_algorithm(algo).load()
    except ConfigError as exc:
        raise CheckpointError(f"{checkpoint}: {exc}") from None
    return cls.load(checkpoint, env=env)  # the env as checkpoint_of and env_of find it


@dataclass(frozen=True)
class PresetInfo:
    """One preset file of ``markovrl/presets/``: what it is for, and its settings."""

    name: str
    env: str | None  # the [env] table's id
    env_kwargs: dict[str, Any]
    algorithms: tuple[str, ...]  # the algorithm tables it has, in file order
    summary: str  # the file's first comment line

    def text(self) -> str:
        """The preset's TOML, as shipped."""
        return _preset_path(self.name).read_text(encoding="utf-8")

    def config(self, algo: str) -> Any:
        """The preset's settings for ``algo`` as that agent's config dataclass."""
        from markovrl.config import config_from_mapping, load_preset

        cls = agent_class(algo)
        table = load_preset(AGENT_NAMES.get(algo, algo), self.name)
        table.pop("__env__", None)
        table.pop("__run__", None)
        return config_from_mapping(cls.Config, table, where=f"preset {self.name!r} [{algo}]")


def _preset_path(name: str) -> Any:
    return resources.files("markovrl") / "presets" / f"{name}.toml"


def presets(name: str | None = None) -> Any:
    """Every shipped preset as a :class:`PresetInfo` (sorted by name), or the one called ``name``.

    >>> [p.algorithms for p in presets() if p.name == "cartpole"]
    [('ppo', 'a2c', 'dqn')]
    """
    from markovrl.config import known_presets, load_preset

    names = known_presets()
    if name is not None:
        if name not in names:
            load_preset("", name)  # refuses an unknown name with the known ones listed
        names = [name]
    out = []
    for n in names:
        text = _preset_path(n).read_text(encoding="utf-8")
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise ConfigError(f"preset {n}.toml is not valid TOML: {exc}") from None
        env = data.get("env", {})
        comments = [ln.lstrip("# ").strip() for ln in text.splitlines() if ln.startswith("#")]
        out.append(
            PresetInfo(
                name=n,
                env=env.get("id"),
                env_kwargs=dict(env.get("kwargs", {})),
                algorithms=tuple(
                    k for k, v in data.items() if isinstance(v, dict) and k not in ("env", "run")
                ),
                summary=comments[0] if comments else "",
            )
        )
    return out[0] if name is not None else out
