"""The agent contract every learner follows, and greedy evaluation.

An agent is built from an environment and a frozen, validated config dataclass
(``Agent(env, config)``), learns for a budget (``learn(total_steps)`` or, for episodic
tabular learners, ``learn(episodes=N)``), acts (``act(obs, explore=False)`` is the
greedy policy ``pi*(s) = argmax_a Q(s, a)`` of text section 4, or the policy's mode),
and saves to and loads from a checkpoint directory (``save(dir)``,
``Agent.load(dir, env=...)``; safetensors + JSON, see :mod:`markovrl.checkpoint`).
For :mod:`markovrl.engine`, which runs every learner, it also counts what it has done
(``steps_done``, ``episodes_done``), names its ``metrics.csv`` columns
(``metric_columns()``), stops at its next consistent point once ``_stop`` is set, and
calls ``on_eval(step, result)`` after each periodic evaluation. Greedy evaluation
(:func:`evaluate_policy_in_env`) caps every episode. ``markovrl train`` and
``markovrl eval`` drive any class that follows it.
:class:`Predictor` gives every agent Stable-Baselines3's ``predict(obs, deterministic=...)``
on top of ``act``, and :func:`preset_settings` is how an agent's ``preset=`` argument
fills its config from a preset shipped in ``markovrl/presets/``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar, Protocol, runtime_checkable

import numpy as np

from markovrl.config import SEED_MAX, as_integer
from markovrl.errors import ConfigError, ValidationError

if TYPE_CHECKING:
    from markovrl.runs import Run

__all__ = [
    "EVAL_MAX_STEPS",
    "Agent",
    "Callback",
    "EvalResult",
    "Predictor",
    "check_one_env",
    "evaluate_policy_in_env",
    "evaluation_cap",
    "evaluation_counts",
    "preset_settings",
    "run_budget",
    "time_limit_of",
]

EVAL_MAX_STEPS = 10_000
"""The step cap of a greedy evaluation episode in an environment without a time limit.

A greedy policy in a deterministic environment with no time limit (CliffWalking-v1,
FrozenLake without its wrapper) can cycle between states for ever; such an episode is
cut here and counted as truncated."""

Callback = Callable[[int, dict[str, Any]], bool | None]
"""``callback(step, metrics)``; returning ``False`` stops training early."""


@runtime_checkable
class Agent(Protocol):
    """What ``markovrl train`` / ``markovrl eval`` need from a learner."""

    Config: ClassVar[type]
    config: Any
    on_eval: Callable[[int, EvalResult], None] | None

    @property
    def steps_done(self) -> int: ...

    @property
    def episodes_done(self) -> int: ...

    def metric_columns(self) -> tuple[str, ...]: ...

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

    def predict(
        self,
        observation: Any,
        state: Any = None,
        episode_start: Any = None,
        deterministic: bool = False,
    ) -> tuple[Any, Any]: ...

    def save(self, directory: str | Path) -> Path: ...

    @classmethod
    def load(cls, directory: str | Path, env: Any = None) -> Agent: ...

    def evaluate(self, episodes: int = 10, seed: int = 0) -> EvalResult: ...


class Predictor:
    """Stable-Baselines3's ``predict`` for any agent that has ``act(obs, explore)``.

    ``predict(obs, deterministic=True)`` is ``act(obs, explore=False)``, the greedy
    ``argmax_a Q(s, a)`` (or the policy's mode); ``deterministic=False`` explores as the
    agent does in training. It returns ``(action, state)`` like SB3, ``state`` being
    ``None`` (no agent here is recurrent). A batch of observations (one more leading axis
    than the observation space) gives an array of actions.
    """

    env: Any

    def act(self, obs: Any, explore: bool = False) -> Any:  # pragma: no cover - agents override
        raise NotImplementedError

    def predict(
        self,
        observation: Any,
        state: Any = None,
        episode_start: Any = None,
        deterministic: bool = False,
    ) -> tuple[Any, Any]:
        """``(action, None)``: the agent's action for ``observation`` (or a batch of them)."""
        space = getattr(getattr(self, "env", None), "observation_space", None)
        if observation_is_batch(observation, getattr(space, "shape", None)):
            actions = [self.act(o, explore=not deterministic) for o in np.asarray(observation)]
            return np.asarray(actions), None
        return self.act(observation, explore=not deterministic), None


def observation_is_batch(observation: Any, shape: tuple[int, ...] | None) -> bool:
    """Whether ``observation`` is a batch of observations of ``shape`` (one more leading
    axis) rather than one; where it is neither, one error naming both shapes.

    ``shape`` is the observation space's (``()`` for ``Discrete``; ``None`` for a space
    without one, whose observations pass through unchecked). Observations are numbers.
    """
    if shape is None:
        return False
    arr = np.asarray(observation)
    if arr.dtype.kind not in "biuf":
        raise ValidationError(
            f"observation {_short(observation)} is not numbers (the observation space's "
            f"shape is {tuple(shape)})"
        )
    shape = tuple(shape)
    if arr.shape == shape:
        return False
    if arr.ndim == len(shape) + 1 and arr.shape[1:] == shape:
        return True
    batch = "(" + ", ".join(["n", *map(str, shape)]) + ("," if not shape else "") + ")"
    raise ValidationError(
        f"an observation of shape {arr.shape} is neither one of the observation space's "
        f"shape {shape} nor a batch of them {batch}"
    )


def observation_batch(observation: Any, space: Any) -> tuple[np.ndarray, bool]:
    """``observation`` as a batch for a network, and whether it was one observation (then a
    batch of one): it must be one of ``space``'s shape or a batch of them
    (:func:`observation_is_batch`), and a ``Discrete`` space's observations its states (a
    negative one would index a one-hot table from its end).

    A float observation must be finite (a NaN would give a NaN action, or the first one).

    Raises:
        ValidationError: the shape, or a state, is not the space's, or a value is not a
            finite number (named).
    """
    from gymnasium import spaces

    batch = observation_is_batch(observation, getattr(space, "shape", None))
    arr = np.asarray(observation)
    if isinstance(space, spaces.Discrete):
        lo, hi = int(space.start), int(space.start) + int(space.n) - 1
        bad = arr.dtype.kind not in "iu" or bool(((arr < lo) | (arr > hi)).any())
        if bad:
            raise ValidationError(
                f"observation {_short(observation)} is not a state of {space}: states are "
                f"the integers {lo}..{hi}"
            )
    elif arr.dtype.kind == "f" and not np.isfinite(arr).all():
        raise ValidationError(
            f"observation {_short(observation)} holds NaN or an infinity: a network's output "
            "on it would mean nothing"
        )
    elif arr.dtype.kind not in "biuf":
        raise ValidationError(f"observation {_short(observation)} is not numbers ({arr.dtype})")
    return (arr if batch else arr[None]), not batch


def _short(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def preset_settings(
    cls: Any,
    algo: str,
    env: Any,
    config: Any,
    preset: str | None,
    settings: Mapping[str, Any] | None = None,
) -> tuple[Any, Any]:
    """``(env, config)`` for an agent built as ``cls(env, config, preset=NAME, **settings)``.

    Without a preset both pass through (``env`` must be given). With one, the config is
    the preset's ``[algo]`` table over ``cls.Config``'s defaults, and ``env`` (an id or an
    env) wins over the preset's ``[env]`` table; with ``env=None`` the preset's
    environment is made. Passing a ``config`` as well is refused: it would silently
    discard the preset. ``settings`` (keywords, as Stable-Baselines3 takes them:
    ``PPO("CartPole-v1", n_steps=128)``) override the config, the preset's or the
    defaults, each typed as a file's value is; an unknown name is refused with the closest.
    """
    from markovrl.config import config_from_mapping, config_to_dict, load_preset

    table: dict[str, Any] = {}
    if env is not None:
        check_one_env(cls, env)
    if preset is None:
        if env is None:
            raise ConfigError(f"{cls.__name__} needs an environment (an id or an env), or preset=")
        if not settings:
            return env, config
        if config is not None:
            table = config_to_dict(config)
    else:
        if config is not None:
            raise ConfigError(f"give either config= or preset={preset!r}, not both")
        table = load_preset(algo, preset)
        penv = table.pop("__env__", {})
        table.pop("__run__", None)
        if env is None:
            if not penv.get("id"):
                raise ConfigError(f"preset {preset!r} names no environment; pass env=")
            from markovrl.envs.make import make_env

            env = make_env(penv["id"], **dict(penv.get("kwargs", {})))
    where = f"preset {preset!r} [{algo}]"
    if settings:
        table.update(settings)
        where = f"{cls.__name__}(...)"
    return env, config_from_mapping(cls.Config, table, where=where)


def check_one_env(cls: Any, env: Any) -> None:
    """Refuse, by what it is, an ``env`` that is neither an id nor one Gymnasium env for
    the agent class ``cls``: a vector env (a deep agent makes its ``n_envs`` copies itself),
    a class, a number.

    Raises:
        EnvironmentMismatch: ``env`` is not an id or an env.
    """
    from markovrl.errors import EnvironmentMismatch

    if isinstance(env, str):
        return
    import dataclasses

    import gymnasium

    agent = cls.__name__
    if isinstance(env, gymnasium.vector.VectorEnv):
        spec = getattr(env, "spec", None)
        name = repr(spec.id) if spec is not None else "its id"
        if "n_envs" in {f.name for f in dataclasses.fields(cls.Config)}:
            how = f"makes its n_envs copies itself: pass {name} with n_envs={env.num_envs}"
        else:
            how = f"steps one: pass {name}"
        raise EnvironmentMismatch(
            f"{agent} takes one environment, not a vector env of {env.num_envs}; it {how}"
        )
    if isinstance(env, type) or not all(hasattr(env, a) for a in ("reset", "step", "action_space")):
        shown = env.__name__ if isinstance(env, type) else f"{type(env).__name__} {env!r:.60}"
        raise EnvironmentMismatch(
            f"{agent} needs an environment: an id such as 'CartPole-v1' or a gymnasium.Env "
            f"instance; got {shown}"
        )


@dataclass(frozen=True)
class EvalResult:
    """Greedy evaluation over ``episodes`` episodes."""

    mean_return: float
    std_return: float
    mean_length: float
    success_rate: float | None  # from info["is_success"] where the env reports it
    episodes: int
    returns: tuple[float, ...]
    truncated: int = 0  # episodes cut by a time limit or the evaluation's step cap
    max_episode_steps: int | None = None  # the cap every episode ran under

    @classmethod
    def from_episodes(
        cls,
        returns: Sequence[float],
        lengths: Sequence[int],
        truncated: int,
        max_episode_steps: int,
        successes: Sequence[bool] | None = None,
    ) -> EvalResult:
        """The result of episodes with these returns and lengths (in order), ``truncated``
        of them cut short, each capped at ``max_episode_steps``; ``successes`` where the env
        reports ``is_success``."""
        arr = np.asarray(returns, dtype=np.float64)
        return cls(
            mean_return=float(arr.mean()),
            std_return=float(arr.std()),
            mean_length=float(np.mean(lengths)),
            success_rate=None if successes is None else float(np.mean(successes)),
            episodes=len(returns),
            returns=tuple(float(x) for x in returns),
            truncated=int(truncated),
            max_episode_steps=int(max_episode_steps),
        )

    def as_dict(self) -> dict[str, Any]:
        return {
            "truncated": self.truncated,
            "max_episode_steps": self.max_episode_steps,
            "mean_return": self.mean_return,
            "std_return": self.std_return,
            "mean_length": self.mean_length,
            "success_rate": self.success_rate,
            "episodes": self.episodes,
            "returns": list(self.returns),
        }


def time_limit_of(env: Any) -> int:
    """The episode step limit the environment enforces (0 when none): the smallest of its
    ``TimeLimit`` wrapper's and its own ``max_steps``."""
    limits: list[int] = []
    e = env
    while e is not None:
        if type(e).__name__ == "TimeLimit":
            m = getattr(e, "_max_episode_steps", None)
            if m:
                limits.append(int(m))
        nxt = getattr(e, "env", None)
        if nxt is None or nxt is e:
            break
        e = nxt
    own = getattr(getattr(env, "unwrapped", env), "max_steps", None)
    if isinstance(own, int) and own > 0:
        limits.append(own)
    return min(limits) if limits else 0


def evaluation_cap(env: Any, max_episode_steps: int | None = None) -> int:
    """The step cap of a greedy evaluation episode in ``env``: ``max_episode_steps`` when
    given, else the env's time limit, else :data:`EVAL_MAX_STEPS`.

    Raises:
        ValidationError: ``max_episode_steps`` is below 1.
    """
    if max_episode_steps is not None and max_episode_steps < 1:
        raise ValidationError(f"max_episode_steps must be >= 1; got {max_episode_steps}")
    return int(max_episode_steps or time_limit_of(env) or EVAL_MAX_STEPS)


def evaluate_policy_in_env(
    env: Any,
    act: Callable[[Any], Any],
    episodes: int = 10,
    seed: int = 0,
    epsilon: float = 0.0,
    rng: np.random.Generator | None = None,
    max_episode_steps: int | None = None,
) -> EvalResult:
    """Run ``episodes`` episodes of ``act`` (greedy, or epsilon-greedy with ``epsilon``) in ``env``.

    Episode ``i`` is reset with seed ``seed + i``, so two evaluations of the same policy
    see the same start states. Every episode is capped: at ``max_episode_steps`` when
    given, else at the env's time limit, else at :data:`EVAL_MAX_STEPS`; ``truncated``
    counts the episodes that ended by truncation (the env's or the cap) rather than in a
    terminal state. ``success_rate`` counts episodes whose last ``info`` has a true
    ``is_success`` (``None`` when the env never reports it).
    """
    episodes, seed = evaluation_counts(episodes, seed)
    cap = evaluation_cap(env, max_episode_steps)
    rng = rng if rng is not None else np.random.default_rng(seed)
    returns: list[float] = []
    lengths: list[int] = []
    successes: list[bool] = []
    reported = False
    cut = 0
    for i in range(episodes):
        obs, info = env.reset(seed=seed + i)
        total, n = 0.0, 0
        terminated = truncated = False
        while not (terminated or truncated):
            if epsilon > 0.0 and rng.random() < epsilon:
                action = env.action_space.sample()
            else:
                action = act(obs)
            obs, r, terminated, truncated, info = env.step(action)
            total += float(r)
            n += 1
            truncated = bool(truncated) or (n >= cap and not terminated)
        cut += int(bool(truncated) and not bool(terminated))
        if "is_success" in info:
            reported = True
        successes.append(bool(info.get("is_success", False)))
        returns.append(total)
        lengths.append(n)
    return EvalResult.from_episodes(
        returns, lengths, cut, cap, successes=successes if reported else None
    )


def format_eval(result: EvalResult) -> str:
    """One human line for an evaluation."""
    s = (
        f"mean return {result.mean_return:.2f} ± {result.std_return:.2f} over "
        f"{result.episodes} episodes (mean length {result.mean_length:.1f})"
    )
    if result.success_rate is not None and not math.isnan(result.success_rate):
        s += f", success rate {100 * result.success_rate:.0f}%"
    if result.truncated:
        s += (
            f"; {result.truncated} of {result.episodes} episodes truncated at "
            f"{result.max_episode_steps} steps"
        )
    return s


def run_budget(name: str, value: Any) -> int:
    """A learner's budget, ``total_steps`` or ``episodes``: a whole number >= 1 (numpy's
    integers and a float such as ``1e5`` included), or one ConfigError naming it."""
    n = as_integer(name, value)
    if n < 1:
        raise ConfigError(f"{name} must be >= 1; got {n}")
    return n


def evaluation_counts(episodes: Any, seed: Any) -> tuple[int, int]:
    """An evaluation's ``episodes`` (a whole number >= 1) and first reset seed (episode
    ``i`` is reset with ``seed + i``, each a seed Gymnasium takes), or one error naming which."""
    n = as_integer("episodes", episodes)
    if n < 1:
        raise ValidationError(f"episodes must be >= 1; got {n}")
    s = as_integer("seed", seed)
    if s + n - 1 > SEED_MAX:
        raise ValidationError(
            f"seed {s} + {n} episodes runs past the largest seed {SEED_MAX}: give a smaller seed"
        )
    return n, s
