"""The agent contract every learner follows, and greedy evaluation.

An agent is built from an environment and a frozen, validated config dataclass
(``Agent(env, config)``), learns for a budget (``learn(total_steps)`` or, for episodic
tabular learners, ``learn(episodes=N)``), acts (``act(obs, explore=False)`` is the
greedy policy ``pi*(s) = argmax_a Q(s, a)`` of text section 4, or the policy's mode),
and saves to and loads from a checkpoint directory (``save(dir)``,
``Agent.load(dir, env=...)``; safetensors + JSON, see :mod:`markovrl.checkpoint`).
``markovrl train`` and ``markovrl eval`` drive any class that follows it.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar, Protocol, runtime_checkable

import numpy as np

if TYPE_CHECKING:
    from markovrl.runs import Run

__all__ = ["Agent", "Callback", "EvalResult", "evaluate_policy_in_env"]

Callback = Callable[[int, dict[str, Any]], bool | None]
"""``callback(step, metrics)``; returning ``False`` stops training early."""


@runtime_checkable
class Agent(Protocol):
    """What ``markovrl train`` / ``markovrl eval`` need from a learner."""

    Config: ClassVar[type]
    config: Any

    def learn(
        self,
        total_steps: int | None = None,
        *,
        episodes: int | None = None,
        run: Run | None = None,
        callbacks: list[Callback] | None = None,
        show_progress: bool = False,
    ) -> dict[str, Any]: ...

    def act(self, obs: Any, explore: bool = False) -> Any: ...

    def save(self, directory: str | Path) -> Path: ...

    @classmethod
    def load(cls, directory: str | Path, env: Any = None) -> Agent: ...

    def evaluate(self, episodes: int = 10, seed: int = 0) -> EvalResult: ...


@dataclass(frozen=True)
class EvalResult:
    """Greedy evaluation over ``episodes`` episodes."""

    mean_return: float
    std_return: float
    mean_length: float
    success_rate: float | None  # from info["is_success"] where the env reports it
    episodes: int
    returns: tuple[float, ...]

    def as_dict(self) -> dict[str, Any]:
        return {
            "mean_return": self.mean_return,
            "std_return": self.std_return,
            "mean_length": self.mean_length,
            "success_rate": self.success_rate,
            "episodes": self.episodes,
            "returns": list(self.returns),
        }


def evaluate_policy_in_env(
    env: Any,
    act: Callable[[Any], Any],
    episodes: int = 10,
    seed: int = 0,
    epsilon: float = 0.0,
    rng: np.random.Generator | None = None,
) -> EvalResult:
    """Run ``episodes`` episodes of ``act`` (greedy, or epsilon-greedy with ``epsilon``) in ``env``.

    Episode ``i`` is reset with seed ``seed + i``, so two evaluations of the same policy
    see the same start states. ``success_rate`` counts episodes whose last ``info`` has a
    true ``is_success`` (``None`` when the env never reports it).
    """
    if episodes < 1:
        from markovrl.errors import ValidationError

        raise ValidationError(f"episodes must be >= 1; got {episodes}")
    rng = rng if rng is not None else np.random.default_rng(seed)
    returns: list[float] = []
    lengths: list[int] = []
    successes: list[bool] = []
    reported = False
    for i in range(episodes):
        obs, info = env.reset(seed=seed + i)
        total, n, done = 0.0, 0, False
        while not done:
            if epsilon > 0.0 and rng.random() < epsilon:
                action = env.action_space.sample()
            else:
                action = act(obs)
            obs, r, terminated, truncated, info = env.step(action)
            total += float(r)
            n += 1
            done = bool(terminated or truncated)
        if "is_success" in info:
            reported = True
        successes.append(bool(info.get("is_success", False)))
        returns.append(total)
        lengths.append(n)
    arr = np.asarray(returns)
    return EvalResult(
        mean_return=float(arr.mean()),
        std_return=float(arr.std()),
        mean_length=float(np.mean(lengths)),
        success_rate=float(np.mean(successes)) if reported else None,
        episodes=episodes,
        returns=tuple(float(x) for x in returns),
    )


def format_eval(result: EvalResult) -> str:
    """One human line for an evaluation."""
    s = (
        f"mean return {result.mean_return:.2f} ± {result.std_return:.2f} over "
        f"{result.episodes} episodes (mean length {result.mean_length:.1f})"
    )
    if result.success_rate is not None and not math.isnan(result.success_rate):
        s += f", success rate {100 * result.success_rate:.0f}%"
    return s
