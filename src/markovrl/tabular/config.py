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
from typing import Literal, get_args

from markovrl.config import check_types
from markovrl.errors import ConfigError
from markovrl.policies import Schedule

__all__ = ["MonteCarloConfig", "TabularConfig"]

ScheduleKind = Literal["constant", "linear", "exponential"]
AlphaScheduleKind = Literal["constant", "linear", "exponential", "1/N"]
TieBreak = Literal["random", "first"]
LearnPath = Literal["auto", "compiled", "generic"]
"""Which loop ``learn`` runs: the compiled kernels (an exact model is needed), the generic
``env.step`` loop (any environment), or ``auto`` (compiled when the model is known)."""
Visit = Literal["first", "every"]


def _check(cfg: object, rules: dict[str, tuple[str, object]]) -> None:
    """Check each field of ``cfg`` against its rule; the first that fails raises.

    A rule is ``("unit", open_low)`` (a finite number in ``[0, 1]``, or ``(0, 1]`` when
    ``open_low``), ``("min", m)`` (an integer ``>= m``), ``("finite", None)`` or
    ``("choice", LiteralType)`` (one of the Literal's values).

    Raises:
        ConfigError: naming the field and its value.
    """
    for name, (kind, arg) in rules.items():
        value = getattr(cfg, name)
        if kind == "unit":
            v = float(value)
            low_ok = 0.0 < v if arg else 0.0 <= v
            if not (math.isfinite(v) and low_ok and v <= 1.0):
                raise ConfigError(f"{name}={value} is outside {'(0, 1]' if arg else '[0, 1]'}")
        elif kind == "min":
            if int(value) < int(arg):  # type: ignore[call-overload]
                raise ConfigError(f"{name} must be >= {arg}; got {value}")
        elif kind == "finite":
            if not math.isfinite(float(value)):
                raise ConfigError(f"{name} must be finite; got {value}")
        elif value not in get_args(arg):
            known = ", ".join(get_args(arg))
            raise ConfigError(f"{name} {value!r} is unknown; use one of {known}")


@dataclass(frozen=True)
class TabularConfig:
    """Hyperparameters of a tabular TD learner (Q-learning, SARSA, expected SARSA, double Q).

    Raises:
        ConfigError: alpha outside (0, 1], epsilon, epsilon_end or gamma outside [0, 1],
            a decay outside (0, 1], a non-positive duration, an unknown schedule, tie rule
            or path (``backend``), a negative count, a non-finite ``q_init``.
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
    tie_break: TieBreak = field(
        default="random",
        metadata={"help": "greedy ties: random among the maxima, or the first (lowest index)"},
    )
    max_episode_steps: int = field(
        default=0,
        metadata={"help": "truncate episodes after this many steps (0: the env's own limit)"},
    )
    backend: LearnPath = field(
        default="auto",
        metadata={"help": "auto (compiled when the env's exact model is known), compiled, generic"},
    )
    log_every: int = field(
        default=0, metadata={"help": "episodes between metrics rows (0: about 100 rows a run)"}
    )
    horizon: int = field(
        default=0,
        metadata={
            "help": "the run's planned length in its budget's unit (episodes, or steps): a"
            " budget ending before it logs no end-of-run row, so the run resumed to it has"
            " the unbroken run's rows (0: the budget)"
        },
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
        check_types(self)
        _check(self, _RULES)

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
    visit: Visit = field(
        default="first", metadata={"help": "first-visit or every-visit Monte Carlo"}
    )

    def __post_init__(self) -> None:
        check_types(self)
        _check(self, {**_RULES, "visit": ("choice", Visit)})


_RULES: dict[str, tuple[str, object]] = {
    "alpha": ("unit", True),
    "alpha_end": ("unit", True),
    "alpha_decay": ("unit", True),
    "gamma": ("unit", False),
    "epsilon": ("unit", False),
    "epsilon_end": ("unit", False),
    "epsilon_decay": ("unit", True),
    "alpha_duration": ("min", 1),
    "epsilon_duration": ("min", 1),
    "alpha_schedule": ("choice", AlphaScheduleKind),
    "epsilon_schedule": ("choice", ScheduleKind),
    "tie_break": ("choice", TieBreak),
    "backend": ("choice", LearnPath),
    "max_episode_steps": ("min", 0),
    "log_every": ("min", 0),
    "horizon": ("min", 0),
    "eval_every": ("min", 0),
    "periodic_eval_episodes": ("min", 1),
    "q_init": ("finite", None),
}
"""How :class:`TabularConfig` checks each field (see :func:`_check`)."""
