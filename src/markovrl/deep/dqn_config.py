"""DQN's hyperparameters (text section 5): one frozen, validated dataclass, and what it builds.

:class:`DQNConfig` holds every setting of :class:`markovrl.deep.dqn.DQN`: the text's
replay memory D and minibatch, gamma, the target network's period C, the epsilon-greedy
schedule, and the options the text is silent on (Huber loss, Double DQN, dueling heads,
n-step returns, prioritized replay, Atari preprocessing). Defaults follow
Stable-Baselines3 where the text gives none; the CLI's ``--set KEY=VALUE`` flags and the
TOML config files are derived from these fields. :func:`q_spaces` checks the spaces an
env offers the Q-network, and :func:`replay_memory` builds the replay memory D the
config asks for.
"""

from __future__ import annotations

import dataclasses
import math
import warnings
from dataclasses import dataclass, field
from typing import Any, ClassVar, Literal

import numpy as np

from markovrl.config import MAX_ENVS, check_types, described
from markovrl.deep.replay import ReplayBuffer
from markovrl.errors import ConfigError, EnvironmentMismatch

__all__ = ["DQNConfig", "make_optimizer", "q_spaces", "replay_memory"]

_CHOICES: dict[str, tuple[str, ...]] = {
    "torso": ("mlp", "nature_cnn", "minatar_cnn"),
    "loss": ("huber", "squared"),
    "optimizer": ("adam", "rmsprop", "rmsprop_torch"),
    "target_update_unit": ("updates", "env_steps"),
    "lr_schedule": ("constant", "linear"),
}


@dataclass(frozen=True)
class DQNConfig:
    """Hyperparameters of :class:`DQN` (defaults follow Stable-Baselines3 where the text is silent)."""

    #: settings :meth:`for_run` may change to fit the run: a resumed run keeps its own
    RUN_ADJUSTED: ClassVar[tuple[str, ...]] = ("learning_starts",)

    seed: int = field(
        default=0, metadata=described("random seed (networks, exploration, sampling, envs)")
    )
    learning_rate: float = field(default=1e-4, metadata=described("optimiser step size"))
    lr_schedule: Literal["constant", "linear"] = field(
        default="constant",
        metadata=described(
            "constant, or linear: learning_rate x (1 - t/T) at each training phase (SB3's lin_)"
        ),
    )
    buffer_size: int = field(default=1_000_000, metadata=described("replay buffer capacity |D|"))
    learning_starts: int = field(
        default=100, metadata=described("env steps of random actions before learning")
    )
    batch_size: int = field(default=32, metadata=described("minibatch size"))
    gamma: float = field(default=0.99, metadata=described("discount factor"))
    train_freq: int = field(
        default=4, metadata=described("env steps (per env) between training phases")
    )
    gradient_steps: int = field(
        default=1, metadata=described("gradient updates per training phase")
    )
    target_update_interval: int = field(
        default=1000,
        metadata=described("C: copy theta into theta-minus every C updates (or env steps)"),
    )
    target_update_unit: Literal["updates", "env_steps"] = field(
        default="updates",
        metadata=described("what C counts: gradient updates (the text) or env steps (SB3)"),
    )
    tau: float = field(
        default=1.0, metadata=described("target update theta- <- tau theta + (1-tau) theta-")
    )
    target_network: bool = field(
        default=True,
        metadata=described("use a target network (false: the target uses theta itself)"),
    )
    double_q: bool = field(
        default=False, metadata=described("Double DQN: online net selects, target values")
    )
    dueling: bool = field(default=False, metadata=described("dueling head V(s) + A(s,a) - mean A"))
    torso: Literal["mlp", "nature_cnn", "minatar_cnn"] = field(
        default="mlp",
        metadata=described("network torso: mlp, nature_cnn (Atari), minatar_cnn (MinAtar)"),
    )
    net_arch: tuple[int, ...] = field(
        default=(64, 64), metadata=described("hidden layer widths of the MLP")
    )
    loss: Literal["huber", "squared"] = field(
        default="huber",
        metadata=described("huber (Mnih et al. 2015) or squared Bellman error (the text)"),
    )
    optimizer: Literal["adam", "rmsprop", "rmsprop_torch"] = field(
        default="adam",
        metadata=described(
            "adam, rmsprop (eps inside the square root) or rmsprop_torch (eps outside)"
        ),
    )
    max_grad_norm: float = field(
        default=10.0, metadata=described("clip the gradient norm (0: no clipping)")
    )
    exploration_fraction: float = field(
        default=0.1, metadata=described("fraction of the run over which epsilon decays linearly")
    )
    exploration_initial_eps: float = field(default=1.0, metadata=described("epsilon at the start"))
    exploration_final_eps: float = field(
        default=0.05, metadata=described("epsilon after the decay")
    )
    n_step: int = field(default=1, metadata=described("n-step returns (1: one-step target)"))
    prioritized: bool = field(
        default=False, metadata=described("prioritized replay (Schaul et al. 2016)")
    )
    priority_alpha: float = field(
        default=0.6, metadata=described("prioritized replay exponent alpha")
    )
    priority_beta: float = field(
        default=0.4,
        metadata=described("importance-sampling exponent beta, annealed to 1 over the run"),
    )
    n_envs: int = field(
        default=1, metadata=described("environments stepped in lockstep for collection")
    )
    eval_every: int = field(
        default=0, metadata=described("greedy evaluation every N env steps (0: off)")
    )
    periodic_eval_episodes: int = field(
        default=10, metadata=described("episodes per periodic greedy evaluation")
    )
    checkpoint_every: int = field(
        default=0, metadata=described("checkpoint every N env steps (0: end only)")
    )
    log_interval: int = field(default=1000, metadata=described("log metrics every N env steps"))
    # Atari from pixels (markovrl.deep.atari, markovrl.deep.frame_replay)
    atari: Literal["auto", "on", "off"] = field(
        default="auto",
        metadata=described("Nature preprocessing for raw ALE games (auto: when given one)"),
    )
    replay: Literal["auto", "transitions", "frames"] = field(
        default="auto",
        metadata=described(
            "replay store: transitions, or frames stored once (auto: frames on Atari)"
        ),
    )
    exploration_steps: int = field(
        default=0,
        metadata=described("epsilon decays over this many env steps (0: exploration_fraction)"),
    )
    fast: bool = field(
        default=True,
        metadata=described(
            "the speed work of markovrl.deep.fast (false: the plain path, same maths)"
        ),
    )
    short_runs: Literal["refuse", "shrink"] = field(
        default="refuse",
        metadata=described(
            "learning_starts beyond the run: refuse, or learn after 10% of it (warns)"
        ),
    )
    schedule_steps: int = field(
        default=0,
        metadata=described(
            "env steps the schedules (epsilon, beta) span (0: the budget; a run fixes it"
            " when created and keeps it on resume)"
        ),
    )

    def __post_init__(self) -> None:
        check_types(self)

        def need(ok: bool, key: str, what: str) -> None:
            if not ok:
                raise ConfigError(f"{key} {what}; got {getattr(self, key)!r}")

        need(
            self.learning_rate > 0 and math.isfinite(self.learning_rate),
            "learning_rate",
            "must be > 0",
        )
        need(self.buffer_size >= 1, "buffer_size", "must be >= 1")
        need(self.batch_size >= 1, "batch_size", "must be >= 1")
        if self.batch_size > self.buffer_size:
            raise ConfigError(
                f"batch_size {self.batch_size} is larger than buffer_size {self.buffer_size}"
            )
        need(self.learning_starts >= 0, "learning_starts", "must be >= 0")
        need(0.0 <= self.gamma <= 1.0, "gamma", "must be in [0, 1]")
        need(self.train_freq >= 1, "train_freq", "must be >= 1")
        need(self.gradient_steps >= 1, "gradient_steps", "must be >= 1")
        need(self.target_update_interval >= 1, "target_update_interval", "must be >= 1")
        need(0.0 < self.tau <= 1.0, "tau", "must be in (0, 1]")
        need(
            len(self.net_arch) >= 1 and all(w >= 1 for w in self.net_arch),
            "net_arch",
            "needs widths >= 1",
        )
        need(self.max_grad_norm >= 0, "max_grad_norm", "must be >= 0")
        need(0.0 < self.exploration_fraction <= 1.0, "exploration_fraction", "must be in (0, 1]")
        need(
            0.0 <= self.exploration_initial_eps <= 1.0,
            "exploration_initial_eps",
            "must be in [0, 1]",
        )
        need(0.0 <= self.exploration_final_eps <= 1.0, "exploration_final_eps", "must be in [0, 1]")
        need(self.n_step >= 1, "n_step", "must be >= 1")
        need(self.priority_alpha >= 0, "priority_alpha", "must be >= 0")
        need(0.0 <= self.priority_beta <= 1.0, "priority_beta", "must be in [0, 1]")
        need(1 <= self.n_envs <= MAX_ENVS, "n_envs", f"must be in [1, {MAX_ENVS}]")
        need(self.eval_every >= 0, "eval_every", "must be >= 0")
        need(self.periodic_eval_episodes >= 1, "periodic_eval_episodes", "must be >= 1")
        need(self.checkpoint_every >= 0, "checkpoint_every", "must be >= 0")
        need(self.log_interval >= 1, "log_interval", "must be >= 1")
        need(self.exploration_steps >= 0, "exploration_steps", "must be >= 0")
        need(self.atari in ("auto", "on", "off"), "atari", "must be auto, on or off")
        need(
            self.replay in ("auto", "transitions", "frames"),
            "replay",
            "must be auto, transitions or frames",
        )
        need(self.short_runs in ("refuse", "shrink"), "short_runs", "must be refuse or shrink")
        need(self.schedule_steps >= 0, "schedule_steps", "must be >= 0")
        for key, allowed in _CHOICES.items():
            if getattr(self, key) not in allowed:
                raise ConfigError(
                    f"{key} must be one of {', '.join(allowed)}; got {getattr(self, key)!r}"
                )

    def horizon(self, total: int) -> int:
        """The env steps the schedules span in a run of ``total``: ``schedule_steps``, or the
        budget when that is larger (a run extended past its horizon stretches them to it)."""
        return max(self.schedule_steps, int(total))

    def for_run(self, total: int) -> DQNConfig:
        """These settings for a run whose schedules span ``total`` steps: learning must
        start within it (``short_runs="shrink"`` lowers ``learning_starts`` to 10%, warning).

        Raises:
            ConfigError: ``learning_starts`` is at or beyond ``total``.
        """
        cfg = self
        if cfg.learning_starts >= total and cfg.short_runs == "shrink":
            lowered = max(total // 10, cfg.batch_size)
            if lowered < total:
                warnings.warn(
                    f"learning_starts {cfg.learning_starts} is beyond the run of {total} steps; "
                    f"learning starts after {lowered} steps instead (short_runs='shrink')",
                    UserWarning,
                    stacklevel=3,
                )
                cfg = dataclasses.replace(cfg, learning_starts=lowered)
        if cfg.learning_starts >= total:
            raise ConfigError(
                f"learning_starts {cfg.learning_starts} is beyond the run of {total} steps"
            )
        return cfg


def q_spaces(env: Any) -> tuple[tuple[int, ...], Any, int, int]:
    """What the Q-network takes from ``env``: ``(obs_shape, obs_dtype, one_hot_size, n_actions)``."""
    from gymnasium import spaces

    name = (
        getattr(getattr(env, "spec", None), "id", None)
        or type(getattr(env, "unwrapped", env)).__name__
    )
    act = env.action_space
    if not isinstance(act, spaces.Discrete):
        raise EnvironmentMismatch(f"DQN needs a Discrete action space; {name} has {act}")
    if int(act.start) != 0:
        raise EnvironmentMismatch(f"DQN needs actions numbered from 0; {name} has {act}")
    obs = env.observation_space
    if isinstance(obs, spaces.Discrete):
        if int(obs.start) != 0:
            raise EnvironmentMismatch(f"DQN needs Discrete observations from 0; {name} has {obs}")
        return (), np.int32, int(obs.n), int(act.n)
    if isinstance(obs, spaces.Box):
        dtype = np.uint8 if obs.dtype == np.uint8 else np.float32
        return tuple(obs.shape), dtype, 0, int(act.n)
    raise EnvironmentMismatch(f"DQN needs a Box or Discrete observation space; {name} has {obs}")


def replay_memory(cfg: DQNConfig, obs_shape: tuple[int, ...], obs_dtype: Any, atari: bool) -> Any:
    """The replay memory D: transitions, or (Atari) frames stored once."""
    if not (cfg.replay == "frames" or (cfg.replay == "auto" and atari)):
        return ReplayBuffer(
            cfg.buffer_size,
            obs_shape,
            obs_dtype,
            gamma=cfg.gamma,
            n_envs=cfg.n_envs,
            n_step=cfg.n_step,
            prioritized=cfg.prioritized,
            alpha=cfg.priority_alpha,
            beta=cfg.priority_beta,
        )
    from markovrl.deep.frame_replay import FrameReplayBuffer

    if cfg.prioritized:
        raise ConfigError("replay='frames' samples uniformly; set prioritized=false")
    if len(obs_shape) != 3 or obs_dtype != np.uint8:
        raise ConfigError(
            f"replay='frames' needs (H, W, stack) uint8 observations; got {obs_shape}"
        )
    return FrameReplayBuffer(
        cfg.buffer_size,
        obs_shape[:-1],
        obs_shape[-1],
        gamma=cfg.gamma,
        n_envs=cfg.n_envs,
        n_step=cfg.n_step,
    )


def make_optimizer(optimizer: str, lr: float, max_grad_norm: float) -> Any:
    """``DQNConfig.optimizer`` as optax: Adam, or Mnih et al. 2015's centred RMSProp.

    RMSProp has momentum 0.95 and eps 0.01; ``rmsprop`` adds eps inside the square root
    as DeepMind's code, ``rmsprop_torch`` outside, as PyTorch (MinAtar's DQN). A
    positive ``max_grad_norm`` clips the gradient's global norm first.
    """
    import optax

    chain = [optax.clip_by_global_norm(max_grad_norm)] if max_grad_norm > 0 else []
    if optimizer == "adam":
        chain.append(optax.adam(lr))
    else:
        inside = optimizer == "rmsprop"
        chain.append(optax.rmsprop(lr, decay=0.95, eps=0.01, centered=True, eps_in_sqrt=inside))
    return optax.chain(*chain)
