"""The algorithm registry and the text's taxonomy table (text section 3.4).

Each algorithm markovrl has declares where it stands in the text's three splits:
model-based or model-free (3.1), value-based, policy-based or actor-critic (3.2), and
on- or off-policy (3.3). ``markovrl algorithms`` prints the table from these entries, and
``markovrl train NAME`` finds the agent class through them. Entries name their class by
import path, so listing the table imports neither JAX nor numba.

One place where markovrl and the text differ: the text labels dynamic programming
"on-policy". DP is planning with a model, not learning from experience, so neither
label strictly applies; the entry keeps the text's label and says so in its note.
"""

from __future__ import annotations

import difflib
import importlib
from dataclasses import dataclass
from typing import Any, Literal

from markovrl.errors import ConfigError

__all__ = ["AlgorithmInfo", "all_algorithms", "get_algorithm", "text_table"]

Model = Literal["model-based", "model-free"]
Kind = Literal["value-based", "policy-based", "actor-critic"]
PolicyUse = Literal["on-policy", "off-policy"]


@dataclass(frozen=True)
class AlgorithmInfo:
    """One row of the taxonomy, and how to run it."""

    name: str  # command-line name, e.g. "q-learning"
    title: str  # as the text writes it
    model: Model
    kind: Kind
    policy: PolicyUse
    entry: str  # "module:Class" of the agent (or planner)
    command: str  # the command that runs it
    in_text: bool  # one of the six rows of the text's table
    extra: str = ""  # the extra that must be installed ("" for the core)
    note: str = ""

    def load(self) -> Any:
        """Import and return the agent class (a clear error when its extra is missing)."""
        module, _, attr = self.entry.partition(":")
        try:
            mod = importlib.import_module(module)
        except ImportError as exc:
            missing = exc.name or ""
            if self.extra and missing.split(".")[0] not in ("markovrl",):
                raise ConfigError(
                    f"{self.name} needs the {self.extra} extra ({missing} is not installed): "
                    f"pip install 'markovrl[{self.extra}]'"
                ) from None
            if missing.startswith("markovrl"):
                raise ConfigError(f"{self.name} is not available in this build ({exc})") from None
            raise
        found = getattr(mod, attr, None)
        if found is None:
            raise ConfigError(
                f"{self.name} is not available in this build ({self.entry} is missing)"
            )
        return found


_REGISTRY: tuple[AlgorithmInfo, ...] = (
    AlgorithmInfo(
        "dynamic-programming",
        "Dynamic Programming method",
        "model-based",
        "value-based",
        "on-policy",
        "markovrl.planning:value_iteration",
        "markovrl solve markovrl/GridMaze-v0 --gamma 0.9",
        True,
        note="the text's label; DP plans with the model rather than learning from any policy",
    ),
    AlgorithmInfo(
        "monte-carlo",
        "Monte Carlo method",
        "model-free",
        "value-based",
        "on-policy",
        "markovrl.tabular:MonteCarloControl",
        "markovrl train monte-carlo --env markovrl/GridMaze-v0 --episodes 5000",
        True,
    ),
    AlgorithmInfo(
        "sarsa",
        "SARSA",
        "model-free",
        "value-based",
        "on-policy",
        "markovrl.tabular:SARSA",
        "markovrl train sarsa --env markovrl/GridMaze-v0 --episodes 5000",
        True,
    ),
    AlgorithmInfo(
        "q-learning",
        "Q-Learning",
        "model-free",
        "value-based",
        "off-policy",
        "markovrl.tabular:QLearning",
        "markovrl train q-learning --env markovrl/GridMaze-v0 --episodes 5000",
        True,
    ),
    AlgorithmInfo(
        "a2c",
        "A2C (Advantage Actor–Critic)",
        "model-free",
        "actor-critic",
        "on-policy",
        "markovrl.deep.a2c:A2C",
        "markovrl train a2c --env CartPole-v1 --preset cartpole",
        True,
        extra="deep",
    ),
    AlgorithmInfo(
        "ppo",
        "PPO (Proximal Policy Optimization)",
        "model-free",
        "actor-critic",
        "on-policy",
        "markovrl.deep.ppo:PPO",
        "markovrl train ppo --env CartPole-v1 --preset cartpole",
        True,
        extra="deep",
    ),
    AlgorithmInfo(
        "expected-sarsa",
        "Expected SARSA",
        "model-free",
        "value-based",
        "on-policy",
        "markovrl.tabular:ExpectedSARSA",
        "markovrl train expected-sarsa --env markovrl/GridMaze-v0 --episodes 5000",
        False,
        note="on-policy as usually run; with a greedy target policy it is Q-learning",
    ),
    AlgorithmInfo(
        "double-q-learning",
        "Double Q-Learning",
        "model-free",
        "value-based",
        "off-policy",
        "markovrl.tabular:DoubleQLearning",
        "markovrl train double-q-learning --env markovrl/GridMaze-v0 --episodes 5000",
        False,
    ),
    AlgorithmInfo(
        "dqn",
        "DQN (Deep Q-Network)",
        "model-free",
        "value-based",
        "off-policy",
        "markovrl.deep.dqn:DQN",
        "markovrl train dqn --env CartPole-v1 --preset cartpole",
        False,
        extra="deep",
    ),
)


def all_algorithms() -> tuple[AlgorithmInfo, ...]:
    """Every registered algorithm, the text's six rows first."""
    return _REGISTRY


def get_algorithm(name: str) -> AlgorithmInfo:
    """The entry called ``name``; an unknown name is refused with the known ones listed."""
    for info in _REGISTRY:
        if info.name == name:
            return info
    names = [i.name for i in _REGISTRY]
    close = difflib.get_close_matches(name, names, n=3, cutoff=0.5)
    hint = f"did you mean {', '.join(close)}? " if close else ""
    raise ConfigError(f"unknown algorithm {name!r}; {hint}known: {', '.join(names)}")


def trainable() -> list[str]:
    """Names ``markovrl train`` accepts (everything but dynamic programming)."""
    return [i.name for i in _REGISTRY if i.model == "model-free"]


def text_table() -> list[tuple[str, str, str, str]]:
    """The text's section 3.4 table as ``(algorithm, model, kind, policy)`` rows, title-cased."""

    def cap(s: str) -> str:
        return "-".join(w.capitalize() for w in s.split("-"))

    return [(i.title, cap(i.model), cap(i.kind), cap(i.policy)) for i in _REGISTRY if i.in_text]
