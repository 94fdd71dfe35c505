"""Settings of the tabular learners (text 4.2's "Initialize" step), as frozen, validated dataclasses.

The text's algorithm flow chooses a learning rate ``alpha in (0, 1]``, a discount
``gamma`` and an exploration rate ``epsilon in [0, 1]``, and starts the Q-table at zeros
(4.3). :class:`TabularConfig` holds those, plus the schedules that decay epsilon and alpha
over episodes (constant, linear, exponential; alpha also ``1/N`` for the sample average
``1 / N(s, a)``), and which path runs the loop. ``markovrl train`` derives its flags
from these fields.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

from markovrl.errors import ConfigError
from markovrl.policies import Schedule

__all__ = ["MonteCarloConfig", "TabularConfig"]

ScheduleKind = Literal["constant", "linear", "exponential"]
AlphaScheduleKind = Literal["constant", "linear", "exponential", "1/N"]
Backend = Literal["auto", "compiled", "generic"]


def _check_unit(name: str, value: float, open_low: bool = False) -> None:
    v = float(value)
    ok = math.isfinite(v) and (0.0 < v <= 1.0 if open_low else 0.0 <= v <= 1.0)
    if not ok:
        rng = "(0, 1]" if open_low else "[0, 1]"
        raise ConfigError(f"{name}={value} is outside {rng}")


@dataclass(frozen=True)
class TabularConfig:
    """Hyperparameters of a tabular TD learner (Q-learning, SARSA, expected SARSA, double Q).

    Raises:
        ConfigError: alpha outside (0, 1], epsilon, epsilon_end or gamma outside [0, 1],
            a decay outside (0, 1], a non-positive duration, an unknown schedule or backend.
    """

    alpha: float = field(default=0.1, metadata={"help": "learning rate alpha in (0, 1]"})
    alpha_schedule: AlphaScheduleKind = field(
        default="constant",
        metadata={"help": "constant, linear, exponential (over episodes) or 1/N (1/N(s,a))"},
    )
    alpha_end: float = field(default=0.01, metadata={"help": "final alpha of a decaying schedule"})
    alpha_decay: float = field(
        default=0.999, metadata={"help": "per-episode factor of the exponential alpha schedule"}
    )
    alpha_duration: int = field(
        default=1000, metadata={"help": "episodes of the linear alpha schedule"}
    )
    gamma: float = field(default=0.9, metadata={"help": "discount factor gamma in [0, 1]"})
    epsilon: float = field(
        default=0.1, metadata={"help": "exploration rate epsilon in [0, 1] (the start value)"}
    )
    epsilon_schedule: ScheduleKind = field(
        default="constant", metadata={"help": "constant, linear or exponential, over episodes"}
    )
    epsilon_end: float = field(
        default=0.01, metadata={"help": "final epsilon of a decaying schedule"}
    )
    epsilon_decay: float = field(
        default=0.999, metadata={"help": "per-episode factor of the exponential epsilon schedule"}
    )
    epsilon_duration: int = field(
        default=1000, metadata={"help": "episodes of the linear epsilon schedule"}
    )
    q_init: float = field(default=0.0, metadata={"help": "initial value of every Q(s, a)"})
    tie_break: Literal["random", "first"] = field(
        default="random",
        metadata={"help": "greedy ties: random among the maxima, or the first (lowest index)"},
    )
    max_episode_steps: int = field(
        default=0,
        metadata={"help": "truncate episodes after this many steps (0: the env's own limit)"},
    )
    backend: Backend = field(
        default="auto",
        metadata={"help": "auto (compiled when the env's exact model is known), compiled, generic"},
    )
    log_every: int = field(
        default=0, metadata={"help": "episodes between metrics rows (0: about 100 rows a run)"}
    )
    eval_every: int = field(
        default=0,
        metadata={"help": "episodes between greedy evaluations logged as eval_return (0: none)"},
    )
    periodic_eval_episodes: int = field(
        default=10, metadata={"help": "greedy episodes in each periodic evaluation"}
    )
    track_truth: bool = field(
        default=True,
        metadata={"help": "log ||Q - Q*||_inf and the greedy policy's value when a model exists"},
    )
    seed: int = field(default=0, metadata={"help": "random seed (learner and environment)"})

    def __post_init__(self) -> None:
        _check_unit("alpha", self.alpha, open_low=True)
        _check_unit("alpha_end", self.alpha_end, open_low=True)
        _check_unit("gamma", self.gamma)
        _check_unit("epsilon", self.epsilon)
        _check_unit("epsilon_end", self.epsilon_end)
        for name in ("alpha_decay", "epsilon_decay"):
            _check_unit(name, getattr(self, name), open_low=True)
        for name in ("alpha_duration", "epsilon_duration"):
            if int(getattr(self, name)) < 1:
                raise ConfigError(f"{name} must be >= 1; got {getattr(self, name)}")
        if self.alpha_schedule not in ("constant", "linear", "exponential", "1/N"):
            raise ConfigError(
                f"alpha_schedule {self.alpha_schedule!r} is unknown; "
                "use constant, linear, exponential or 1/N"
            )
        if self.epsilon_schedule not in ("constant", "linear", "exponential"):
            raise ConfigError(
                f"epsilon_schedule {self.epsilon_schedule!r} is unknown; "
                "use constant, linear or exponential"
            )
        if self.tie_break not in ("random", "first"):
            raise ConfigError(f"tie_break must be random or first; got {self.tie_break!r}")
        if self.backend not in ("auto", "compiled", "generic"):
            raise ConfigError(f"backend must be auto, compiled or generic; got {self.backend!r}")
        if self.max_episode_steps < 0:
            raise ConfigError(f"max_episode_steps must be >= 0; got {self.max_episode_steps}")
        if self.log_every < 0:
            raise ConfigError(f"log_every must be >= 0; got {self.log_every}")
        if self.eval_every < 0:
            raise ConfigError(f"eval_every must be >= 0; got {self.eval_every}")
        if self.periodic_eval_episodes < 1:
            raise ConfigError(
                f"periodic_eval_episodes must be >= 1; got {self.periodic_eval_episodes}"
            )
        if not math.isfinite(float(self.q_init)):
            raise ConfigError(f"q_init must be finite; got {self.q_init}")

    def epsilon_schedule_obj(self) -> Schedule:
        """Epsilon as a function of the episode index (text 4.1 with a decay)."""
        return Schedule(
            self.epsilon_schedule,
            self.epsilon,
            self.epsilon_end,
            duration=self.epsilon_duration,
            decay=self.epsilon_decay,
        )

    def alpha_schedule_obj(self) -> Schedule:
        """Alpha as a function of the episode index (constant for ``1/N``, which is per pair)."""
        kind = "constant" if self.alpha_schedule == "1/N" else self.alpha_schedule
        return Schedule(
            kind, self.alpha, self.alpha_end, duration=self.alpha_duration, decay=self.alpha_decay
        )


@dataclass(frozen=True)
class MonteCarloConfig(TabularConfig):
    """Monte Carlo control settings: the TD ones, ``visit`` and the sample-average default."""

    alpha_schedule: AlphaScheduleKind = field(
        default="1/N",
        metadata={"help": "1/N (sample average of returns), constant, linear or exponential"},
    )
    visit: Literal["first", "every"] = field(
        default="first", metadata={"help": "first-visit or every-visit Monte Carlo"}
    )

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.visit not in ("first", "every"):
            raise ConfigError(f"visit must be first or every; got {self.visit!r}")
