"""The settings A2C and PPO share (text 3.2, 3.3): one frozen, validated dataclass.

:class:`OnPolicyConfig` holds what both actor-critic learners of
:mod:`markovrl.deep.actor_critic` take: the rollout (``n_envs`` x ``n_steps``), gamma
and GAE's lambda, the step size and its schedule, the loss weights, the network, and the
run's cadence (metrics, periodic evaluation, the schedules' horizon ``schedule_steps``).
:class:`~markovrl.deep.a2c.A2CConfig` and :class:`~markovrl.deep.ppo.PPOConfig` extend
it; defaults are Stable-Baselines3's A2C.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

from markovrl.config import MAX_ENVS, check_types, described
from markovrl.errors import ConfigError

__all__ = ["OnPolicyConfig"]


@dataclass(frozen=True)
class OnPolicyConfig:
    """Settings A2C and PPO share (defaults: Stable-Baselines3's A2C)."""

    seed: int = field(default=0, metadata=described("random seed (networks, sampling, env resets)"))
    n_envs: int = field(default=8, metadata=described("parallel environments"))
    n_steps: int = field(default=5, metadata=described("steps per environment per rollout"))
    gamma: float = field(default=0.99, metadata=described("discount factor, in [0, 1]"))
    gae_lambda: float = field(default=1.0, metadata=described("GAE trace parameter, in [0, 1]"))
    reward_scale: float = field(
        default=1.0,
        metadata=described(
            "multiply rewards by this for the update (the critic learns scaled values)"
        ),
    )
    learning_rate: float = field(default=7e-4, metadata=described("optimiser step size"))
    lr_schedule: Literal["constant", "linear"] = field(
        default="constant", metadata=described("constant, or linear decay to 0 over schedule_steps")
    )
    ent_coef: float = field(default=0.0, metadata=described("entropy bonus weight"))
    vf_coef: float = field(default=0.5, metadata=described("value loss weight"))
    max_grad_norm: float = field(
        default=0.5, metadata=described("clip gradients to this global norm (0: no clipping)")
    )
    normalize_advantage: bool = field(
        default=False, metadata=described("standardise advantages (per minibatch)")
    )
    net_arch: tuple[int, ...] = field(default=(64, 64), metadata=described("hidden layer sizes"))
    activation: Literal["tanh", "relu"] = field(default="tanh", metadata=described("tanh or relu"))
    torso: Literal["mlp", "nature_cnn"] = field(
        default="mlp", metadata=described("mlp, or nature_cnn for stacked frames")
    )
    shared: bool = field(default=False, metadata=described("one torso for actor and critic"))
    log_std_init: float = field(default=0.0, metadata=described("initial log std (Box actions)"))
    normalize_obs: bool = field(
        default=False, metadata=described("standardise observations with running statistics")
    )
    atari: Literal["auto", "on", "off"] = field(
        default="auto",
        metadata=described(
            "Nature preprocessing of raw ALE screens: auto (when given one), on, off"
        ),
    )
    log_interval: int = field(default=2048, metadata=described("log metrics every ~N env steps"))
    eval_every: int = field(
        default=0, metadata=described("greedy evaluation every N env steps (0: off)")
    )
    periodic_eval_episodes: int = field(
        default=10, metadata=described("episodes per periodic greedy evaluation")
    )
    fast: bool = field(
        default=True,
        metadata=described(
            "the speed work of markovrl.deep.fast (false: the plain path, same maths)"
        ),
    )
    schedule_steps: int = field(
        default=0,
        metadata=described(
            "env steps the linear schedules span (0: the budget; a run fixes it when"
            " created and keeps it on resume)"
        ),
    )

    def budget_note(self, steps: int) -> str | None:
        """Why a first budget of ``steps`` will not continue exactly to the horizon, or None.

        A run ends at its budget, its last rollout shortened to fit; one that stops short
        of ``schedule_steps`` (to be resumed) and ends inside a rollout has then taken a
        rollout the run trained to the horizon at once does not take.
        """
        rollout = self.n_envs * self.n_steps
        if not (0 < steps < self.schedule_steps) or steps % rollout == 0:
            return None
        below, above = steps - steps % rollout, steps - steps % rollout + rollout
        nearest = f"{below} or {above}" if below else str(above)
        return (
            f"--steps {steps} ends inside a rollout (n_envs x n_steps = {rollout} steps): "
            f"resumed to {self.schedule_steps}, this run will not retrace the run "
            f"--steps {self.schedule_steps} trains ({nearest} would)"
        )

    def __post_init__(self) -> None:
        check_types(self)
        if self.schedule_steps < 0:
            raise ConfigError(f"schedule_steps must be >= 0; got {self.schedule_steps}")
        for name in ("n_envs", "n_steps", "log_interval", "periodic_eval_episodes"):
            if getattr(self, name) < 1:
                raise ConfigError(f"{name} must be >= 1; got {getattr(self, name)}")
        if self.n_envs > MAX_ENVS:
            raise ConfigError(f"n_envs must be in [1, {MAX_ENVS}]; got {self.n_envs}")
        if self.eval_every < 0:
            raise ConfigError(f"eval_every must be >= 0 (0: off); got {self.eval_every}")
        if self.atari not in ("auto", "on", "off"):
            raise ConfigError(f"atari must be auto, on or off; got {self.atari!r}")
        if not 0.0 <= self.gamma <= 1.0:
            raise ConfigError(f"gamma must be in [0, 1]; got {self.gamma}")
        if not 0.0 <= self.gae_lambda <= 1.0:
            raise ConfigError(f"gae_lambda must be in [0, 1]; got {self.gae_lambda}")
        if not (self.learning_rate > 0.0 and math.isfinite(self.learning_rate)):
            raise ConfigError(f"learning_rate must be positive; got {self.learning_rate}")
        if not (self.reward_scale > 0.0 and math.isfinite(self.reward_scale)):
            raise ConfigError(f"reward_scale must be positive; got {self.reward_scale}")
        for name in ("ent_coef", "vf_coef", "max_grad_norm"):
            v = getattr(self, name)
            if not (v >= 0.0 and math.isfinite(v)):
                raise ConfigError(f"{name} must be >= 0; got {v}")
        if not self.net_arch or any(f < 1 for f in self.net_arch):
            raise ConfigError(f"net_arch must be positive layer sizes; got {list(self.net_arch)}")
