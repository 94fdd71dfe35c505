"""Deep Q-Learning (text section 5): an online network theta, a target network theta-minus, replay.

The loss is the text's ``L(theta) = E_{(s,a,r,s') ~ U(D)} [(y - Q(s, a; theta))^2]`` with the
target ``y = r + gamma max_a' Q(s', a'; theta^-)`` from :func:`markovrl.bellman.q_learning_target`
(or :func:`~markovrl.bellman.double_q_learning_target` for Double DQN), squared or Huber
(Mnih et al. 2015 clip the error, which is the Huber loss). theta-minus starts equal to
theta and is copied from it every ``C`` updates (``target_update_interval``; Polyak
averaging with ``tau < 1`` as an option; ``target_update_unit = "env_steps"`` counts C in
environment steps as Stable-Baselines3 does). Behaviour is epsilon-greedy with a linear
schedule; transitions go to :class:`~markovrl.deep.replay.ReplayBuffer`.

The loop is :meth:`DQN._learn`: act epsilon-greedily, store the transition, every
``train_freq`` steps sample minibatches and take optimiser steps on the loss
(``_functions``' ``loss_fn``), and every C steps ``theta^- <- theta``. A training phase's
``gradient_steps`` updates run as one jitted ``lax.scan``; the speed work of
:mod:`markovrl.deep.fast.dqn` (the greedy action on the host, a phase's targets at once)
is on with ``fast=True`` and computes the same numbers. Checkpoints hold the
parameters, optimiser state, replay buffer, counters, every RNG state and what is needed
to rebuild the environments' current episodes, so a resumed run continues bit for bit.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import time
import warnings
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar, Literal

import numpy as np

from markovrl.agent import Callback, EvalResult, Predictor, evaluate_policy_in_env, preset_settings
from markovrl.checkpoint import (
    COUNTER,
    check_arrays,
    check_state,
    flatten_tree,
    load_checkpoint,
    restore_rng,
    save_checkpoint,
)
from markovrl.config import config_from_mapping, config_to_dict, described
from markovrl.deep.fast.dqn import host_greedy
from markovrl.deep.replay import ReplayBuffer, ReplaySample
from markovrl.engine import CHECKPOINT
from markovrl.errors import (
    CheckpointError,
    ConfigError,
    EnvironmentMismatch,
    MarkovRLError,
    TrainingDiverged,
)

if TYPE_CHECKING:
    from markovrl.runs import Run

__all__ = ["DQN", "DQNConfig"]

_STATE_SCHEMA: dict[str, Any] = {
    "config": dict,
    "counters": dict,
    "rng": dict,
    "act_rng": dict,
    "replay": dict,
    "envs": list,
    "recent_returns": list,
    "last_loss": (float, int, type(None)),
    "eval_history": list,
}
_COUNTERS_SCHEMA: dict[str, Any] = {
    "num_timesteps": COUNTER,
    "n_calls": COUNTER,
    "n_updates": COUNTER,
    "episodes": COUNTER,
    "target_dirty": bool,
}


_CHOICES: dict[str, tuple[str, ...]] = {
    "network": ("mlp", "nature_cnn", "minatar_cnn"),
    "loss": ("huber", "squared"),
    "optimizer": ("adam", "rmsprop", "rmsprop_torch"),
    "target_update_unit": ("updates", "env_steps"),
    "lr_schedule": ("constant", "linear"),
}


@dataclass(frozen=True)
class DQNConfig:
    """Hyperparameters of :class:`DQN` (defaults follow Stable-Baselines3 where the text is silent)."""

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
    network: Literal["mlp", "nature_cnn", "minatar_cnn"] = field(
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

    def __post_init__(self) -> None:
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
        need(self.n_envs >= 1, "n_envs", "must be >= 1")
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
        for key, allowed in _CHOICES.items():
            if getattr(self, key) not in allowed:
                raise ConfigError(
                    f"{key} must be one of {', '.join(allowed)}; got {getattr(self, key)!r}"
                )


# --------------------------------------------------------------------------- the update
def _optimizer(optimizer: str, lr: float, max_grad_norm: float) -> Any:
    """Adam, or Mnih et al. 2015's centred RMSProp (momentum 0.95, eps 0.01), after clipping.

    ``rmsprop`` adds eps inside the square root as DeepMind's code; ``rmsprop_torch``
    outside, as PyTorch (MinAtar's DQN).
    """
    import optax

    chain = [optax.clip_by_global_norm(max_grad_norm)] if max_grad_norm > 0 else []
    if optimizer == "adam":
        chain.append(optax.adam(lr))
    else:
        inside = optimizer == "rmsprop"
        chain.append(optax.rmsprop(lr, decay=0.95, eps=0.01, centered=True, eps_in_sqrt=inside))
    return optax.chain(*chain)


@functools.lru_cache(maxsize=64)
def _functions(
    net: Any,
    one_hot: int,
    loss_kind: Literal["huber", "squared"],
    double_q: bool,
    target_network: bool,
    per_update_target: bool,
    interval: int,
    tau: float,
    optimizer: str,
    lr: float,
    max_grad_norm: float,
    fast: bool = True,
) -> dict[str, Any]:
    """The jitted functions of one network and update rule (cached, so agents share compiles)."""
    import jax
    import jax.numpy as jnp
    import optax

    from markovrl.bellman import q_learning_target
    from markovrl.deep import losses
    from markovrl.deep.fast.dqn import targets_at_once
    from markovrl.deep.networks import QNetwork, q_forward

    own = fast and type(net) is QNetwork  # markovrl's own network: its MLP by q_forward
    opt = _optimizer(optimizer, lr, max_grad_norm)

    def q_values(params: Any, obs: Any) -> Any:
        x = jax.nn.one_hot(obs, one_hot) if one_hot else obs
        return q_forward(net, params, x) if own else net.apply(params, x)

    def loss_fn(params: Any, target: Any, b: ReplaySample, q_next: Any) -> Any:
        """L(theta) on one minibatch, y = r + gamma (1 - terminated) max_a' Q(s', a'; theta-)."""
        if q_next is None:
            q_next = q_values(target, b.next_obs)
        if double_q:
            y = losses.double_dqn_target(
                b.rewards, b.discounts, q_next, q_values(params, b.next_obs)
            )
        else:
            y = q_learning_target(b.rewards, b.discounts, q_next)
        return losses.td_loss(
            q_values(params, b.obs), b.actions, y, loss=loss_kind, weights=b.weights
        )

    grad_fn = jax.value_and_grad(loss_fn, has_aux=True)

    def polyak(target: Any, params: Any) -> Any:
        return losses.polyak_update(target, params, tau)

    def one_update(state: Any, xs: tuple[ReplaySample, Any], lr_scale: Any = None) -> Any:
        """One optimiser step on one minibatch; every C updates theta- <- theta."""
        b, q_next = xs
        params, target, opt_state, n = state
        (loss, delta), grads = grad_fn(params, target if target_network else params, b, q_next)
        updates, opt_state = opt.update(grads, opt_state, params)
        if lr_scale is not None:  # a scheduled step size: Adam's and RMSProp's steps scale with it
            updates = jax.tree.map(lambda u: u * lr_scale, updates)
        params = optax.apply_updates(params, updates)
        n = n + 1
        if target_network and per_update_target:
            due = (n % interval) == 0
            new_t = polyak(target, params)
            target = jax.tree.map(lambda a, c: jnp.where(due, a, c), new_t, target)
        return (params, target, opt_state, n), (loss, delta)

    # theta- copied at env steps is fixed within a phase: its Q(s', .) can be had at once
    at_once = own and net.torso == "mlp" and target_network and not per_update_target

    @jax.jit
    def train_phase(state: Any, batches: ReplaySample, lr_scale: Any = None) -> Any:
        """The phase's ``gradient_steps`` updates, one per minibatch, as one compiled call.

        ``lr_scale`` (None: 1) multiplies the step size for the whole phase."""
        # XLA:CPU runs a convolution's gradient inside a loop ~10x slower: one update of
        # a phase (Atari's train every 4 steps) is called directly, short phases unrolled
        g = batches.rewards.shape[0]
        if g == 1:
            b = jax.tree.map(lambda x: x[0], batches)
            state, out = one_update(state, (b, None), lr_scale)
            return state, jax.tree.map(lambda x: x[None], out)
        q_next = targets_at_once(q_values, state[1], batches.next_obs) if at_once else None
        return jax.lax.scan(
            functools.partial(one_update, lr_scale=lr_scale),
            state,
            (batches, q_next),
            unroll=True if g <= 8 else 1,
        )

    @jax.jit
    def greedy(params: Any, obs: Any) -> Any:
        return jnp.argmax(q_values(params, obs), axis=-1)

    return {
        "q_values": jax.jit(q_values),
        "train_phase": train_phase,
        "greedy": greedy,
        "polyak": jax.jit(polyak),
        "opt": opt,
    }


# --------------------------------------------------------------------------- spaces
def _check_spaces(env: Any) -> tuple[tuple[int, ...], Any, int, int]:
    """``(obs_shape, obs_dtype, one_hot_size, n_actions)``, or a clear error."""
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


def _replay_buffer(cfg: DQNConfig, obs_shape: tuple[int, ...], obs_dtype: Any, atari: bool) -> Any:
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


def _env_id(env: Any) -> str | None:
    spec = getattr(env, "spec", None)
    return getattr(spec, "id", None)


def _make_copy(env: Any) -> Any:
    import gymnasium

    spec = getattr(env, "spec", None)
    if spec is None:
        raise ConfigError(
            "n_envs > 1 and periodic evaluation need an env made from a registered id"
        )
    return gymnasium.make(spec)


def _tree_from(like: Any, arrays: dict[str, np.ndarray], prefix: str) -> Any:
    """``like``'s tree with each leaf taken from ``arrays`` under its flattened name."""
    import jax
    import jax.numpy as jnp

    def leaf(path: Any, _: Any) -> Any:
        return jnp.asarray(arrays["/".join([prefix, *(str(k.key) for k in path)])])

    return jax.tree_util.tree_map_with_path(leaf, like)


def _np_random(env: Any) -> np.random.Generator:
    return env.unwrapped.np_random  # type: ignore[no-any-return]


@dataclass
class _Schedule:
    """The env step at which each periodic task of a ``learn`` call is next due (inf: never)."""

    log: float
    checkpoint: float
    eval: float
    bar: int
    t_start: float
    steps_start: int

    @classmethod
    def after(cls, now: int, cfg: DQNConfig) -> _Schedule:
        def next_due(every: int) -> float:
            return (now // every + 1) * every if every else math.inf

        return cls(
            next_due(cfg.log_interval),
            next_due(cfg.checkpoint_every),
            next_due(cfg.eval_every),
            now + 1000,
            time.perf_counter(),
            now,
        )


# --------------------------------------------------------------------------- the agent
class DQN(Predictor):
    """Deep Q-Network agent (Mnih et al. 2015) on any Box/Discrete-observation, Discrete-action env.

    Example:
        >>> from markovrl.envs.make import make_env
        >>> agent = DQN(make_env("CartPole-v1"), DQNConfig(learning_starts=10, seed=1))
        >>> _ = agent.learn(200)
        >>> agent.num_timesteps
        200
    """

    Config: ClassVar[type[DQNConfig]] = DQNConfig

    on_eval: Callable[[int, EvalResult], None] | None = None  # markovrl.engine's best/

    def __init__(
        self,
        env: Any = None,
        config: DQNConfig | None = None,
        network: Any = None,
        *,
        preset: str | None = None,
    ) -> None:
        import jax

        from markovrl.deep._jax import enable_compilation_cache
        from markovrl.deep.networks import QNetwork

        enable_compilation_cache()  # persistent XLA cache, before the first compile

        env, config = preset_settings(type(self), "dqn", env, config, preset)
        if isinstance(env, str):
            from markovrl.envs.make import make_env

            env = make_env(env)
        self.config = cfg = config if config is not None else DQNConfig()
        if not isinstance(cfg, DQNConfig):
            raise ConfigError(f"config must be a DQNConfig; got {type(cfg).__name__}")
        from markovrl.deep.atari import atari_setup

        self._atari = atari_setup(env, cfg.atari, cfg.n_envs)  # raw ALE screens: Nature wrappers
        if self._atari is not None:
            env = self._atari.envs[0]
            if cfg.network == "mlp" and network is None:
                raise ConfigError(
                    "DQN on Atari frames needs network='nature_cnn' "
                    "(--preset nature, or --set network=nature_cnn)"
                )
        self.env = env
        self.obs_shape, self.obs_dtype, self.one_hot, self.n_actions = _check_spaces(env)
        if self._atari is not None:
            self.envs = list(self._atari.envs)
        else:
            self.envs = [env] + [_make_copy(env) for _ in range(cfg.n_envs - 1)]
        self._eval_env: Any = None
        self.net = (
            network
            if network is not None
            else QNetwork(
                n_actions=self.n_actions,
                torso=cfg.network,
                features=tuple(cfg.net_arch),
                dueling=cfg.dueling,
            )
        )
        self._fns = _functions(
            self.net,
            self.one_hot,
            cfg.loss,
            cfg.double_q,
            cfg.target_network,
            cfg.target_update_unit == "updates",
            cfg.target_update_interval,
            float(cfg.tau),
            cfg.optimizer,
            float(cfg.learning_rate),
            float(cfg.max_grad_norm),
            cfg.fast,
        )
        ss = np.random.SeedSequence(cfg.seed)
        s_agent, s_act, s_jax = ss.spawn(3)
        self.rng = np.random.default_rng(s_agent)
        self._act_rng = np.random.default_rng(s_act)
        key = jax.random.PRNGKey(int(s_jax.generate_state(1)[0]))
        self._key, init_key = jax.random.split(key)
        dummy = np.zeros((1, *self.obs_shape), dtype=self.obs_dtype)
        x = jax.nn.one_hot(dummy, self.one_hot) if self.one_hot else dummy
        self.params = self.net.init(init_key, x)
        self.target_params = jax.tree.map(lambda a: a, self.params)
        self.opt_state = self._fns["opt"].init(self.params)
        self.buffer: Any = _replay_buffer(
            cfg, self.obs_shape, self.obs_dtype, atari=self._atari is not None
        )
        # counters
        self.num_timesteps = 0  # env steps, summed over envs
        self.n_calls = 0  # collection iterations (one step of every env)
        self.n_updates = 0  # gradient updates
        self.episodes = 0
        self._target_dirty = False  # online changed since the last env-step target copy
        self._last_loss: float | None = None
        self._last_finite: tuple[int, float] | None = None
        self._pending: list[tuple[int, int, Any]] = []  # (step, updates before, losses)
        self.recent_returns: deque[float] = deque(maxlen=100)
        self.recent_lengths: deque[int] = deque(maxlen=100)
        self._row_episodes = 0  # episodes ended by the last metrics row
        self._truth: Any = None  # GroundTruth and every state's observation, once computed
        self.last_eval: dict[str, Any] | None = None
        self.eval_history: list[tuple[int, float]] = []  # (step, greedy mean return)
        # the environments' current episodes (to rebuild them on resume)
        self._obs: np.ndarray | None = None
        self._ep_start: list[dict[str, Any]] = []
        self._ep_actions: list[list[int]] = [[] for _ in self.envs]
        self._ep_return = np.zeros(cfg.n_envs)
        self._ep_len = np.zeros(cfg.n_envs, dtype=np.int64)
        self._restore: dict[str, Any] | None = None
        self._stop = False
        self._greedy_cache: tuple[Any, Any] | None = None
        self._state: Any = None  # (theta, theta-, optimiser state, updates) while learning

    # ------------------------------------------------------------------ acting
    @property
    def steps_done(self) -> int:
        return self.num_timesteps

    @property
    def episodes_done(self) -> int:
        return self.episodes

    def epsilon(self, t: int, total: int) -> float:
        """The exploration rate at env step ``t`` of a run of ``total`` steps."""
        c = self.config  # linear from the initial to the final value over the decay's span
        span = max(c.exploration_steps or c.exploration_fraction * total, 1e-12)
        eps0, eps1 = c.exploration_initial_eps, c.exploration_final_eps
        return eps0 + (eps1 - eps0) * min(1.0, t / span)

    def q_values(self, obs: Any) -> np.ndarray:
        """``Q(s, . ; theta)`` for one observation or a batch of them."""
        arr = np.asarray(obs, dtype=self.obs_dtype)
        single = arr.shape == self.obs_shape
        if single:
            arr = arr[None]
        q = np.asarray(self._fns["q_values"](self.params, arr))
        return q[0] if single else q

    def act(self, obs: Any, explore: bool = False, epsilon: float | None = None) -> Any:
        """``argmax_a Q(s, a; theta)`` (or epsilon-greedy with ``explore``) for one obs or a batch."""
        arr = np.asarray(obs, dtype=self.obs_dtype)
        single = arr.shape == self.obs_shape
        if single:
            arr = arr[None]
        a = np.asarray(self._greedy_fn(self.params)(arr))
        if explore:
            eps = self.config.exploration_final_eps if epsilon is None else float(epsilon)
            mask = self._act_rng.random(a.shape[0]) < eps
            a = np.where(mask, self._act_rng.integers(0, self.n_actions, a.shape[0]), a)
        return int(a[0]) if single else a

    def _greedy_fn(self, params: Any) -> Any:
        """A batch greedy policy for ``params``: numpy on the host for MLPs, else jitted."""
        cached = self._greedy_cache
        if cached is not None and cached[0] is params:
            return cached[1]
        fn = host_greedy(self.net, params) if self.config.fast else None
        if fn is None:
            jitted = self._fns["greedy"]

            def fn(obs: np.ndarray) -> np.ndarray:
                return np.asarray(jitted(params, obs))

        self._greedy_cache = (params, fn)
        return fn

    # ------------------------------------------------------------------ evaluation
    def _evaluation_env(self) -> Any:
        if self._eval_env is None and self._atari is not None:
            self._eval_env = self._atari.make_eval()
        if self._eval_env is None:
            try:
                self._eval_env = _make_copy(self.env)
            except ConfigError:
                self._eval_env = self.env  # no spec: the training episode restarts after
        return self._eval_env

    def evaluate(
        self, episodes: int = 10, seed: int = 0, epsilon: float | None = None
    ) -> EvalResult:
        """Greedy return over ``episodes`` episodes (seeds ``seed .. seed+episodes-1``)."""
        env = self._evaluation_env()
        greedy = self._greedy_fn(self.params)
        dtype = self.obs_dtype

        def act(o: Any) -> int:
            return int(greedy(np.asarray(o, dtype=dtype)[None])[0])

        if epsilon is None:  # Atari: the Nature protocol's epsilon 0.05; else greedy
            from markovrl.deep.atari import EVAL_EPSILON

            epsilon = EVAL_EPSILON if self._atari is not None else 0.0
        result = evaluate_policy_in_env(
            env,
            act,
            episodes=episodes,
            seed=seed,
            epsilon=epsilon,
            rng=np.random.default_rng(seed),
        )
        if env is self.env:
            self._obs = None
        return result

    def record(
        self, path: str | Path, seed: int = 0, epsilon: float | None = None
    ) -> dict[str, Any]:
        """Write one evaluation episode as a GIF (``markovrl eval RUN --record FILE.gif``)."""
        from markovrl.deep.atari import EVAL_EPSILON, greedy_actor, record_episode, render_env

        if self._atari is not None:
            env = self._atari.make_eval(render_mode="rgb_array")
            eps = EVAL_EPSILON if epsilon is None else epsilon
        else:
            env = render_env(self.env)
            eps = 0.0 if epsilon is None else epsilon
        act = greedy_actor(self._greedy_fn(self.params), self.obs_dtype)
        try:
            return record_episode(env, act, str(path), seed=seed, epsilon=eps)
        finally:
            env.close()

    # ------------------------------------------------------------------ environments
    def _reset_env(self, i: int, seed: int | None) -> np.ndarray:
        env = self.envs[i]
        if seed is not None:
            start: dict[str, Any] = {"seed": int(seed)}
        else:
            start = {"rng": _np_random(env).bit_generator.state}
        obs, _ = env.reset(seed=seed)
        if i < len(self._ep_start):
            self._ep_start[i] = start
        else:
            self._ep_start.append(start)
        self._ep_actions[i] = []
        self._ep_return[i] = 0.0
        self._ep_len[i] = 0
        return np.asarray(obs, dtype=self.obs_dtype)

    def _start_envs(self) -> None:
        """First reset, or rebuild the saved episodes by replaying their actions."""
        n = len(self.envs)
        obs = np.zeros((n, *self.obs_shape), dtype=self.obs_dtype)
        restore, self._restore = self._restore, None
        self._ep_start = []
        for i in range(n):
            if restore is None:
                obs[i] = self._reset_env(
                    i, self.config.seed * 1000 + i if self.num_timesteps == 0 else None
                )
                continue
            obs[i] = self._replay_episode(
                i, restore["starts"][i], restore["actions"][i], restore["obs"][i]
            )
        sync = getattr(self.buffer, "sync_episodes", None)
        if sync is not None:  # frame replay: an episode cut here has no next frame
            sync(obs)
        self._obs = obs

    def _replay_episode(
        self, i: int, start: dict[str, Any], actions: np.ndarray, saved: np.ndarray
    ) -> Any:
        env = self.envs[i]
        if "seed" in start:
            o = self._reset_env(i, int(start["seed"]))
        else:
            env.reset(seed=0)
            _np_random(env).bit_generator.state = start["rng"]
            o = self._reset_env(i, None)
            self._ep_start[i] = start
        ret = 0.0
        for a in actions:
            o2, r, _, _, _ = env.step(int(a))
            o = np.asarray(o2, dtype=self.obs_dtype)
            ret += float(r)
        self._ep_actions[i] = [int(a) for a in actions]
        self._ep_return[i] = ret
        self._ep_len[i] = len(actions)
        if not np.array_equal(o, saved):
            warnings.warn(
                f"environment {i} did not replay to its saved state; starting a new episode",
                RuntimeWarning,
                stacklevel=3,
            )
            return self._reset_env(i, None)
        return o

    # ------------------------------------------------------------------ learning
    def learn(
        self,
        total_steps: int | None = None,
        *,
        episodes: int | None = None,
        run: Run | None = None,
        callbacks: list[Callback] | None = None,
        show_progress: bool = False,
    ) -> dict[str, Any]:
        """Train until the agent has taken ``total_steps`` env steps in all (an absolute target).

        ``episodes`` (also absolute) stops earlier once that many episodes have ended. With
        ``run``, metrics go to ``run.log`` and checkpoints to ``run.path / "checkpoint"``
        (every ``checkpoint_every`` steps). A stop request (``self._stop``, which
        :mod:`markovrl.engine` sets on SIGINT/SIGTERM) ends it after the env step under
        way, where :meth:`save` takes everything a resumed run needs.
        """
        cfg = self.config
        if total_steps is None:
            raise ConfigError(
                "DQN needs a step budget (--steps N): its epsilon schedule spans the run"
            )
        total = int(total_steps)
        if total < 1:
            raise ConfigError(f"total_steps must be >= 1; got {total_steps}")
        if cfg.learning_starts >= total and cfg.short_runs == "shrink":
            lowered = max(total // 10, cfg.batch_size)
            if lowered < total:
                warnings.warn(
                    f"learning_starts {cfg.learning_starts} is beyond the run of {total} steps; "
                    f"learning starts after {lowered} steps instead (short_runs='shrink')",
                    UserWarning,
                    stacklevel=2,
                )
                self.config = cfg = dataclasses.replace(cfg, learning_starts=lowered)
        if cfg.learning_starts >= total:
            raise ConfigError(
                f"learning_starts {cfg.learning_starts} is beyond the run of {total} steps"
            )
        return self._learn(total, episodes, run, callbacks or [], show_progress)

    def _learn(
        self,
        total: int,
        episodes: int | None,
        run: Run | None,
        callbacks: list[Callback],
        show_progress: bool,
    ) -> dict[str, Any]:
        """The text's DQN, one step of every environment per iteration (Mnih et al. 2015)."""
        from markovrl.runs import progress

        cfg = self.config
        if self._obs is None:
            self._start_envs()
        self._set_state(self._device_state())
        due = _Schedule.after(self.num_timesteps, cfg)
        stopped_by_callback = False
        with progress(total, "dqn", enabled=show_progress) as bar:
            bar.update(self.num_timesteps)
            while self.num_timesteps < total:
                if episodes is not None and self.episodes >= episodes:
                    break
                actions = self._epsilon_greedy(total)  # a_t, epsilon-greedy in Q(s_t, . ; theta)
                self._step_and_store(actions)  # r_t, s_t+1; (s, a, r, s') into the replay D
                if self._target_due():  # theta- <- theta every C env steps (SB3's unit)
                    self._update_target()
                if self.n_calls % cfg.train_freq == 0 and self.num_timesteps > cfg.learning_starts:
                    self._train(total)  # minibatch from D, y, L(theta), optimiser step
                if self._report(due, total, run, callbacks):
                    stopped_by_callback = True
                    break
                if self.num_timesteps >= due.bar:
                    due.bar += 1000
                    returns = self.recent_returns
                    bar.update(
                        self.num_timesteps, info=f"return {np.mean(returns):.1f}" if returns else ""
                    )
                if self._stop:
                    break
            bar.update(self.num_timesteps)
        return self._summary(due, total, run, stopped_by_callback)

    def _epsilon_greedy(self, total: int) -> list[int]:
        """Each env's action: uniform with probability epsilon (always before learning), else greedy."""
        n, n_actions = len(self.envs), self.n_actions
        # one draw per env for "explore?", one for the random action: uniform on
        # 0..A-1 as floor(A * U) (A * U may round to A). Python floats: a handful
        # of numpy calls on one-element arrays would cost more than the env step.
        draws = self.rng.random(2 * n).tolist()
        uniform = [min(int(draws[n + i] * n_actions), n_actions - 1) for i in range(n)]
        if self.num_timesteps < self.config.learning_starts:
            return uniform
        eps = self.epsilon(self.num_timesteps, total)
        explore = [draws[i] < eps for i in range(n)]
        if all(explore):
            return uniform
        greedy = self._greedy_fn(self.params)(self._obs).tolist()
        return [uniform[i] if explore[i] else greedy[i] for i in range(n)]

    def _step_and_store(self, actions: list[int]) -> None:
        """Step every env once, store ``(s, a, r, s', terminated, truncated)``, reset ended episodes."""
        obs = self._obs
        assert obs is not None
        n = len(self.envs)
        next_obs = np.empty_like(obs)
        rewards = np.empty(n, dtype=np.float32)
        terms = np.empty(n, dtype=bool)
        truncs = np.empty(n, dtype=bool)
        for i, env in enumerate(self.envs):
            o2, r, te, tr, _ = env.step(actions[i])
            next_obs[i], rewards[i], terms[i], truncs[i] = o2, r, te, tr
            self._ep_actions[i].append(actions[i])
            self._ep_return[i] += r
            self._ep_len[i] += 1
        self.buffer.add(obs, actions, rewards, next_obs, terms, truncs)
        for i in np.flatnonzero(terms | truncs).tolist():
            self.recent_returns.append(float(self._ep_return[i]))
            self.recent_lengths.append(int(self._ep_len[i]))
            self.episodes += 1
            next_obs[i] = self._reset_env(i, None)
        self._obs = next_obs
        self.num_timesteps += n
        self.n_calls += 1

    def _target_due(self) -> bool:
        """Whether theta- is copied now: every C env steps (counted per env) once theta moved."""
        cfg = self.config
        if not cfg.target_network or cfg.target_update_unit != "env_steps":
            return False  # no target network, or copied inside the update every C updates
        every = max(cfg.target_update_interval // len(self.envs), 1)
        return self.n_calls % every == 0 and (self._target_dirty or cfg.tau < 1.0)

    def _update_target(self) -> None:
        """``theta- <- theta`` (or Polyak's ``tau theta + (1 - tau) theta-``)."""
        params, target, opt_state, n = self._state
        self._set_state((params, self._fns["polyak"](target, params), opt_state, n))
        self._target_dirty = False

    def _train(self, total: int) -> None:
        """``gradient_steps`` minibatches from D, each one optimiser step on L(theta)."""
        cfg, buf = self.config, self.buffer
        beta = None
        if buf.prioritized:  # importance-sampling exponent, annealed to 1 over the run
            beta = cfg.priority_beta + (1.0 - cfg.priority_beta) * min(
                1.0, self.num_timesteps / total
            )
        batch = buf.sample(self.rng, cfg.batch_size, n_batches=cfg.gradient_steps, beta=beta)
        # SB3's linear schedule: lr x (1 - t/T), T the run's total steps, fixed within a phase
        scale = None
        if cfg.lr_schedule == "linear":
            scale = np.float32(max(0.0, 1.0 - self.num_timesteps / total))
        state, (losses, deltas) = self._fns["train_phase"](self._state, batch, scale)
        self._set_state(state)
        if buf.prioritized:
            buf.update_priorities(batch.indices, np.asarray(deltas))
        self.n_updates += cfg.gradient_steps
        self._target_dirty = True
        self._pending.append((self.num_timesteps, self.n_updates - cfg.gradient_steps, losses))

    def _report(
        self, due: _Schedule, total: int, run: Run | None, callbacks: list[Callback]
    ) -> bool:
        """Periodic evaluation, metrics, checkpoint and callbacks; True when a callback stops."""
        cfg, now = self.config, self.num_timesteps
        if now >= due.eval:
            due.eval += cfg.eval_every
            self._periodic_eval(now, run)
        if now >= due.log:
            due.log += cfg.log_interval
            self._check_losses()
            if run is not None:
                seconds = time.perf_counter() - due.t_start
                run.log(now, **self._metrics(total, seconds, now - due.steps_start))
        if now >= due.checkpoint:
            due.checkpoint += cfg.checkpoint_every
            if run is not None:
                self._check_losses()
                self.save(Path(run.path) / CHECKPOINT)
        if callbacks:
            m = {"episodes": self.episodes, "n_updates": self.n_updates}
            return any(cb(now, m) is False for cb in callbacks)
        return False

    def _periodic_eval(self, now: int, run: Run | None) -> None:
        res = self.evaluate(self.config.periodic_eval_episodes, seed=10_000)
        self.last_eval = {"step": now, **res.as_dict()}
        self.eval_history.append((now, res.mean_return))
        if self._obs is None:  # evaluated in the training env itself
            self._start_envs()
        if run is not None:
            run.log(now, **{"eval/mean_return": res.mean_return, "eval/std_return": res.std_return})
        if self.on_eval is not None:
            self.on_eval(now, res)

    def _summary(
        self, due: _Schedule, total: int, run: Run | None, stopped_by_callback: bool
    ) -> dict[str, Any]:
        self._check_losses()
        if run is not None and run.metrics.rows == 0 and not self._stop:
            # a run (budget) shorter than its log interval
            run.log(self.num_timesteps, **self._metrics(total, 0.0, 0))
        seconds = time.perf_counter() - due.t_start
        steps = self.num_timesteps - due.steps_start
        out: dict[str, Any] = {
            "steps": self.num_timesteps,
            "episodes": self.episodes,
            "n_updates": self.n_updates,
            "steps_per_second": steps / seconds if seconds > 0 else None,
            "mean_return_last_100": float(np.mean(self.recent_returns))
            if self.recent_returns
            else None,
            "last_loss": self._last_loss,
            "stopped_early": stopped_by_callback,
        }
        if self.last_eval is not None:
            out["last_eval"] = self.last_eval
        return out

    def _check_losses(self) -> None:
        """Raise :class:`TrainingDiverged` if a loss since the last check was NaN or infinite."""
        if not self._pending:
            return
        pending, self._pending = self._pending, []
        for step, first_update, dev in pending:
            losses = np.asarray(dev)
            bad = ~np.isfinite(losses)
            if bad.any():
                k = int(np.argmax(bad))
                last = self._last_finite if k == 0 else (step, float(losses[k - 1]))
                tail = (
                    f"; the last finite loss was {last[1]:.6g} (at step {last[0]})"
                    if last is not None
                    else "; no finite loss was seen"
                )
                raise TrainingDiverged(
                    f"DQN loss became {losses[k]} at step {step} (update {first_update + k + 1})"
                    f"{tail}; the last good checkpoint (if any) is kept. Try a smaller learning_rate."
                )
            self._last_loss = float(losses.mean())
            self._last_finite = (step, self._last_loss)

    def metric_columns(self) -> tuple[str, ...]:
        """The ``metrics.csv`` columns ``learn`` fills (names of :data:`markovrl.runs.VOCABULARY`)."""
        cols = [
            "train/episodes",
            "train/episode_return",
            "train/episode_length",
            "train/episode_return_100",
            "train/epsilon",
            "train/n_updates",
            "train/loss",
            "train/mean_q",
        ]
        if self._ground_truth():
            cols += [
                "truth/q_error_inf",
                "truth/v_greedy_s0",
                "truth/v_star_s0",
                "truth/greedy_gap",
            ]
        if self.config.eval_every:
            cols += ["eval/mean_return", "eval/std_return"]
        return (*cols, "time/steps_per_second")

    def _metrics(self, total: int, seconds: float, steps: int) -> dict[str, Any]:
        m: dict[str, Any] = {
            "train/epsilon": self.epsilon(self.num_timesteps, total)
            if self.num_timesteps >= self.config.learning_starts
            else 1.0,
            "train/episodes": self.episodes,
            "train/n_updates": self.n_updates,
            "time/steps_per_second": steps / seconds if seconds > 0 else 0.0,
        }
        if self._last_loss is not None:
            m["train/loss"] = self._last_loss
        # the episodes that ended since the last row (at most the last 100 are kept)
        k = min(self.episodes - self._row_episodes, len(self.recent_returns))
        self._row_episodes = self.episodes
        if k > 0:
            m["train/episode_return"] = float(np.mean(list(self.recent_returns)[-k:]))
            m["train/episode_length"] = float(np.mean(list(self.recent_lengths)[-k:]))
        if self.recent_returns:
            m["train/episode_return_100"] = float(np.mean(self.recent_returns))
        m.update(self._q_metrics())
        return m

    def _ground_truth(self) -> Any:
        """``(GroundTruth, every state's observation)`` where the env has an exact model, else False."""
        if self._truth is None:
            self._truth = False
            try:
                from markovrl.mdp import TabularMDP
                from markovrl.planning.truth import GroundTruth

                mdp = TabularMDP.from_gymnasium(self.env, self.config.gamma)
                u = self.env.unwrapped
                if hasattr(u, "observations"):
                    all_obs = np.asarray(u.observations())
                elif self.one_hot:
                    all_obs = np.arange(mdp.n_states)
                else:
                    all_obs = None
                if all_obs is not None and len(all_obs) == mdp.n_states and mdp.n_states <= 100_000:
                    self._truth = (GroundTruth(mdp), all_obs)
            except (MarkovRLError, ValueError, TypeError, AttributeError, RuntimeError):
                self._truth = False
        return self._truth

    def _q_metrics(self) -> dict[str, float]:
        """Mean Q, and with an exact model ``||Q - Q*||_inf`` and the greedy policy's value.

        With a model (markovrl's grids, toy-text envs) the network is evaluated at every
        state and measured by :class:`markovrl.planning.truth.GroundTruth`; otherwise mean Q
        is taken over the current observations. Nothing here draws from a training RNG.
        """
        if self._ground_truth():
            truth, all_obs = self._truth
            q = np.asarray(self.q_values(all_obs), dtype=np.float64)
            out = {"train/mean_q": float(np.mean(q.max(axis=1)[~truth.mdp.terminal]))}
            out.update({f"truth/{k}": v for k, v in truth.measure(q).items()})
            return out
        if self._obs is not None:
            return {"train/mean_q": float(np.mean(np.max(self.q_values(self._obs), axis=-1)))}
        return {}

    def _device_state(self) -> Any:
        import jax.numpy as jnp

        return (
            self.params,
            self.target_params,
            self.opt_state,
            jnp.asarray(self.n_updates, jnp.int32),
        )

    def _set_state(self, state: Any) -> None:
        """The device tuple ``(theta, theta-, optimiser state, updates)`` and its parts."""
        self._state = state
        self.params, self.target_params, self.opt_state = state[0], state[1], state[2]

    # ------------------------------------------------------------------ checkpoints
    def _model_arrays(self) -> dict[str, np.ndarray]:
        """The network, target network, optimiser state and JAX key as named host arrays."""
        import jax

        arrays: dict[str, np.ndarray] = {}
        arrays.update(flatten_tree(jax.device_get(self.params), "params"))
        arrays.update(flatten_tree(jax.device_get(self.target_params), "target"))
        for i, leaf in enumerate(jax.tree.leaves(jax.device_get(self.opt_state))):
            arrays[f"opt/{i}"] = np.asarray(leaf)
        arrays["jax_key"] = np.asarray(self._key)
        return arrays

    def save(self, directory: str | Path) -> Path:
        """Write a checkpoint (safetensors + JSON, atomic) that :meth:`load` restores exactly."""
        import jax

        arrays = self._model_arrays()
        arrays.update(self.buffer.state_arrays())
        envs_state: list[dict[str, Any]] = []
        if self._obs is not None:
            for i in range(len(self.envs)):
                arrays[f"env/{i}/actions"] = np.asarray(self._ep_actions[i], dtype=np.int64)
                arrays[f"env/{i}/obs"] = np.asarray(self._obs[i])
                envs_state.append(self._ep_start[i])
        state = {
            "algo": "dqn",
            "env_id": _env_id(self.env),
            "config": config_to_dict(self.config),
            "counters": {
                "num_timesteps": self.num_timesteps,
                "n_calls": self.n_calls,
                "n_updates": self.n_updates,
                "episodes": self.episodes,
                "target_dirty": self._target_dirty,
                "row_episodes": self._row_episodes,
            },
            "rng": self.rng.bit_generator.state,
            "act_rng": self._act_rng.bit_generator.state,
            "replay": self.buffer.state_dict(),
            "envs": envs_state,
            "recent_returns": list(self.recent_returns),
            "recent_lengths": list(self.recent_lengths),
            "last_loss": self._last_loss,
            "last_eval": self.last_eval,
            "eval_history": self.eval_history,
            "n_opt_leaves": len(jax.tree.leaves(self.opt_state)),
        }
        return save_checkpoint(directory, arrays, state)

    @classmethod
    def load(cls, directory: str | Path, env: Any = None) -> DQN:
        """Rebuild an agent from :meth:`save`'s checkpoint (``env`` defaults to the saved id)."""
        import jax
        import jax.numpy as jnp

        arrays, state = load_checkpoint(directory)
        if state.get("algo") != "dqn":
            raise CheckpointError(f"{directory} holds a {state.get('algo')!r} checkpoint, not dqn")
        check_state(state, _STATE_SCHEMA, directory)
        check_state(state["counters"], _COUNTERS_SCHEMA, f"{directory} counters")
        cfg = config_from_mapping(DQNConfig, state["config"], where=f"checkpoint {directory}")
        if env is None:
            if not state.get("env_id"):
                raise CheckpointError(f"checkpoint {directory} names no environment; pass env=")
            from markovrl.envs.make import make_env

            env = make_env(state["env_id"])
        agent = cls(env, cfg)
        # every array as this agent's own, exactly: nothing is reshaped or cast
        check_arrays(arrays, agent._model_arrays(), directory)
        try:
            agent.params = _tree_from(agent.params, arrays, "params")
            agent.target_params = _tree_from(agent.target_params, arrays, "target")
            treedef: Any = jax.tree.structure(agent.opt_state)
            leaves = [jnp.asarray(arrays[f"opt/{i}"]) for i in range(treedef.num_leaves)]
            agent.opt_state = jax.tree.unflatten(treedef, leaves)
            agent._key = jnp.asarray(arrays["jax_key"])
            c = state["counters"]
            agent.num_timesteps = int(c["num_timesteps"])
            agent.n_calls = int(c["n_calls"])
            agent.n_updates = int(c["n_updates"])
            agent.episodes = int(c["episodes"])
            agent._target_dirty = bool(c["target_dirty"])
            restore_rng(agent.rng, state["rng"], "rng", directory)
            restore_rng(agent._act_rng, state["act_rng"], "act_rng", directory)
            agent.buffer.load_state(arrays, state["replay"])
            agent.recent_returns.extend(float(x) for x in state.get("recent_returns", []))
            agent.recent_lengths.extend(int(x) for x in state.get("recent_lengths", []))
            agent._row_episodes = int(c.get("row_episodes", agent.episodes))
            agent._last_loss = state.get("last_loss")
            agent.last_eval = state.get("last_eval")
            agent.eval_history = [(int(a), float(b)) for a, b in state.get("eval_history", [])]
            if state.get("envs"):
                agent._restore = {
                    "starts": state["envs"],
                    "actions": [arrays[f"env/{i}/actions"] for i in range(len(state["envs"]))],
                    "obs": [arrays[f"env/{i}/obs"] for i in range(len(state["envs"]))],
                }
        except KeyError as exc:
            raise CheckpointError(f"checkpoint {directory} is missing {exc}") from None
        return agent
