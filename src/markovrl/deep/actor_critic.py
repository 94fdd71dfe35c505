"""The shared half of A2C and PPO: the agent, its policies and rollouts (text 3.2, 3.3, 5).

Text 3.2 names the third family "actor-critic": an *actor* ``pi(a | s; theta)`` chooses
actions and a *critic* ``V(s; w)`` judges them; text 3.3 calls both A2C and PPO on-policy,
since each update uses only experience the current policy just collected. This module
holds what the two algorithms share:

- the network, :class:`~markovrl.deep.networks.ActorCritic` (a categorical policy
  head for a ``Discrete`` action space, a Gaussian one for a ``Box``, and a value
  head), evaluated inside the jitted functions by :func:`~markovrl.deep.networks.forward`;
- the two distributions as pure functions (log-probability, entropy, sample, mode);
- rollouts from :class:`~markovrl.deep.collector.RolloutCollector` (the shared collector
  module, whose :class:`~markovrl.deep.collector.EpisodeRecorder` DQN uses too): per step,
  the value of the observation each action actually led to, so truncated episodes
  bootstrap correctly in :func:`markovrl.deep.advantages.gae`. MLP policies act on the
  host (:class:`markovrl.deep.fast.host.HostActorCritic`, sampling from a numpy generator
  kept in the checkpoint); GAE runs in numpy on the host, and the update (loss, gradient,
  optimiser) as one jitted function of the flat parameter vector ``theta``;
- :class:`OnPolicyAgent`, the agent contract (learn, act, save, load, evaluate) that
  :class:`~markovrl.deep.a2c.A2C` and :class:`~markovrl.deep.ppo.PPO` fill in with their
  own losses; its settings are :class:`~markovrl.deep.actor_critic_config.OnPolicyConfig`
  and its run-facing half (metrics rows, evaluation, checkpoints) is
  :class:`~markovrl.deep.actor_critic_bookkeeping.OnPolicyBookkeeping`.

Resume is exact: a checkpoint, taken between rollouts, holds the parameters, optimiser
state, JAX key, acting generator, observation statistics, counters and the episodes
under way; loading it replays each episode's actions to rebuild the environments
(checked against the saved observations), so on one machine N steps, save, load and N
more steps give the weights of 2N steps in one go, bit for bit
(:meth:`OnPolicyAgent.save` says when).
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable
from typing import Any, ClassVar

import jax
import jax.numpy as jnp
import numpy as np
import optax
from gymnasium import spaces

from markovrl.agent import (
    Callback,
    EvalResult,
    Predictor,
    observation_batch,
    preset_settings,
    run_budget,
)
from markovrl.deep import losses
from markovrl.deep._jax import enable_compilation_cache
from markovrl.deep.actor_critic_bookkeeping import OnPolicyBookkeeping, Row, explained_variance
from markovrl.deep.actor_critic_config import OnPolicyConfig
from markovrl.deep.advantages import gae
from markovrl.deep.collector import (
    EpisodeRecorder,
    Rollout,
    RolloutCollector,
    RunningMeanStd,
    make_vector_env,
)
from markovrl.deep.fast.host import HostActorCritic
from markovrl.deep.memory import check_network_fits
from markovrl.deep.networks import ActorCritic, forward, mlp_param_shapes
from markovrl.errors import ConfigError, EnvironmentMismatch, ValidationError

__all__ = [
    "ActorCritic",
    "EpisodeRecorder",
    "OnPolicyAgent",
    "OnPolicyConfig",
    "RolloutCollector",
    "RunningMeanStd",
    "explained_variance",
    "make_vector_env",
]

enable_compilation_cache()  # before anything compiles: see markovrl.deep._jax


def dist_terms(
    net: ActorCritic, discrete: bool, params: Any, obs: Any, actions: Any, fast: bool = True
) -> tuple[Any, Any, Any]:
    """``(log pi(a|s), entropy H(pi(.|s)), V(s))`` of a batch under ``net``'s policy."""
    out, value = forward(net, params, obs, fast)
    if discrete:
        return (*losses.categorical_log_prob_and_entropy(out, actions), value)
    log_std = params["log_std"]
    logp = losses.gaussian_log_prob(out, log_std, actions)
    ent = jnp.broadcast_to(losses.gaussian_entropy(log_std), logp.shape)
    return logp, ent, value


def _encoder(space: spaces.Space[Any]) -> tuple[Callable[[Any], np.ndarray], tuple[int, ...]]:
    """How raw observations become network inputs: one-hot for Discrete, arrays for Box."""
    if isinstance(space, spaces.Discrete):
        n, start = int(space.n), int(space.start)
        eye = np.eye(n, dtype=np.float32)
        return (lambda o: eye[np.asarray(o, np.int64) - start]), (n,)
    if isinstance(space, spaces.Box):
        dtype = np.uint8 if space.dtype == np.uint8 else np.float32
        return (lambda o: np.asarray(o, dtype)), tuple(space.shape)
    raise EnvironmentMismatch(
        f"actor-critic agents need a Box or Discrete observation space; got {space}"
    )


# --------------------------------------------------------------------------- agent
def _orthogonal(rng: np.random.Generator, shape: tuple[int, ...], gain: float) -> np.ndarray:
    """An orthogonal ``(n_in, n_out)`` matrix times ``gain`` (Saxe et al. 2014), in numpy."""
    n_in, n_out = shape
    a = rng.normal(size=(max(n_in, n_out), min(n_in, n_out)))
    q, r = np.linalg.qr(a)
    q = q * np.sign(np.diag(r))
    if n_in < n_out:
        q = q.T
    return (gain * q).astype(np.float32)


def _param_shapes(net: ActorCritic, key: Any, dummy: Any) -> Any:
    """The shapes of the network's parameters, before they exist: an MLP's from its
    widths (:func:`mlp_param_shapes`, no trace), the Nature CNN's from ``jax.eval_shape``."""
    if net.torso == "mlp":
        return mlp_param_shapes(net, dummy.shape[1:])
    return jax.eval_shape(lambda k, x: net.init(k, x)["params"], key, dummy)


def _init_params(net: ActorCritic, key: Any, dummy: Any, seed: int) -> Any:
    """The network's initial parameters.

    MLP torsos are initialised in numpy (orthogonal, gain sqrt 2 for hidden layers, 0.01
    for the policy head, 1 for the value head; zero biases), from a generator seeded by
    ``seed``: the same values flax's orthogonal initialiser would draw in distribution,
    without compiling a QR decomposition per layer, over the tree
    :func:`mlp_param_shapes` describes (no trace of ``init``). The Nature CNN uses
    flax's own init.
    """
    if net.torso != "mlp":
        return jax.jit(lambda k, x: net.init(k, x)["params"])(key, dummy)
    shapes = mlp_param_shapes(net, dummy.shape[1:])
    rng = np.random.default_rng(np.random.SeedSequence([seed, 0xAC]))

    def fill(path: tuple[Any, ...], leaf: Any) -> Any:
        names = [str(getattr(p, "key", p)) for p in path]
        if names[-1] == "log_std":
            return jax.device_put(np.full(leaf.shape, net.log_std_init, leaf.dtype))
        if names[-1] == "bias":
            return jax.device_put(np.zeros(leaf.shape, leaf.dtype))
        gain = {"pi_head": 0.01, "v_head": 1.0}.get(names[0], math.sqrt(2.0))
        return jax.device_put(_orthogonal(rng, tuple(leaf.shape), gain))

    return jax.tree_util.tree_map_with_path(fill, shapes)


class FlatParams:
    """A parameter pytree as one flat float32 vector ``theta``, and back.

    The optimiser (gradient clipping, Adam or RMSprop) runs on ``theta``: its update is a
    handful of elementwise operations on one array instead of the same operations for
    every weight and bias, which makes the compiled update several times smaller and
    quicker to compile, for the same arithmetic (the global gradient norm included).
    """

    def __init__(self, params: Any) -> None:
        leaves, self.treedef = jax.tree_util.tree_flatten(params)
        self.shapes = [tuple(x.shape) for x in leaves]
        self.sizes = [int(np.prod(sh)) for sh in self.shapes]
        self.size = int(sum(self.sizes))

    def ravel(self, params: Any) -> np.ndarray:
        """The tree as one float32 numpy vector (on the host: nothing is compiled)."""
        leaves = jax.tree_util.tree_leaves(jax.device_get(params))
        return np.concatenate([np.asarray(x, np.float32).reshape(-1) for x in leaves])

    def unravel(self, theta: Any) -> Any:
        """The tree back from ``theta``: slices of it (views, for a numpy ``theta``)."""
        out, i = [], 0
        for sh, n in zip(self.shapes, self.sizes, strict=True):
            out.append(theta[i : i + n].reshape(sh))
            i += n
        return jax.tree_util.tree_unflatten(self.treedef, out)


_COMPILED: dict[Any, tuple[Any, ...]] = {}


class OnPolicyAgent(OnPolicyBookkeeping, Predictor):
    """The agent contract for on-policy actor-critic learners; subclasses add the loss."""

    Config: ClassVar[type] = OnPolicyConfig
    algo: ClassVar[str] = "on-policy"
    on_eval: Callable[[int, EvalResult], None] | None = None  # markovrl.engine's best/

    def __init__(
        self, env: Any = None, config: Any = None, *, preset: str | None = None, **settings: Any
    ) -> None:
        env, config = preset_settings(type(self), self.algo, env, config, preset, settings)
        if isinstance(env, str):
            from markovrl.envs.make import make_env

            env = make_env(env)
        self.config = config if config is not None else self.Config()
        if not isinstance(self.config, self.Config):
            raise ConfigError(f"{type(self).__name__} needs a {self.Config.__name__}")
        cfg: Any = self.config
        from markovrl.deep.atari import atari_setup

        # raw ALE screens: train on the Nature preprocessing, evaluate on whole games
        self._atari = atari_setup(env, cfg.atari)
        self._eval_env: Any = None
        if self._atari is not None:
            env = self._atari.envs[0]
            if cfg.torso != "nature_cnn":
                raise ConfigError(
                    f"{self.algo.upper()} on Atari frames needs torso='nature_cnn' "
                    "(--set torso=nature_cnn)"
                )
        self.env = env
        self._check_config(cfg)
        self._action_space(env.action_space)
        self._encode, obs_shape = _encoder(env.observation_space)
        self._obs_shape = obs_shape
        if cfg.torso == "nature_cnn" and len(obs_shape) != 3:
            raise EnvironmentMismatch(
                f"torso nature_cnn needs image observations (H, W, C); got shape {obs_shape}"
            )
        self.obs_rms = RunningMeanStd(obs_shape) if cfg.normalize_obs else None
        self._networks(obs_shape)
        self.steps = 0
        self.updates = 0
        self._episodes_done = 0
        self.last_eval: dict[str, Any] | None = None
        self._venv: Any = None
        self._collector: RolloutCollector | None = None
        self._restore: tuple[list[dict[str, Any]], dict[str, np.ndarray]] | None = None
        self._recent: list[float] = []  # returns of the last 100 episodes
        self._stop = False  # set by SIGINT/SIGTERM during learn: stop after this update
        self._row_returns: list[float] = []  # episodes ended since the last metrics row
        self._row_lengths: list[int] = []
        self._build_functions()

    def _action_space(self, space: Any) -> None:
        """Categorical actions for a ``Discrete`` space, Gaussian ones for a 1-D ``Box``."""
        if isinstance(space, spaces.Discrete):
            self.discrete, self.action_dim = True, int(space.n)
            self._action_start = int(space.start)
            self._clip: tuple[np.ndarray, np.ndarray] | None = None
        elif isinstance(space, spaces.Box) and len(space.shape) == 1:
            self.discrete, self.action_dim = False, int(space.shape[0])
            self._action_start = 0
            self._clip = (space.low.astype(np.float32), space.high.astype(np.float32))
        else:
            raise EnvironmentMismatch(
                f"{self.algo.upper()} needs a Discrete or 1-D Box action space; got {space}"
            )

    def _networks(self, obs_shape: tuple[int, ...]) -> None:
        """The actor-critic network, theta from the seed, the optimiser and the keys."""
        cfg: Any = self.config
        self.net = ActorCritic(
            self.action_dim,
            self.discrete,
            cfg.torso,
            tuple(cfg.net_arch),
            cfg.activation,
            cfg.shared,
            cfg.log_std_init,
        )
        # two threefry keys (raw uint32 pairs) drawn from the seed on the host: building
        # them with jax.random would compile its hash before the first update
        raw = np.random.SeedSequence([cfg.seed, 0x3E7]).generate_state(4, np.uint32)
        self._key, init_key = jax.device_put(raw[:2]), jax.device_put(raw[2:])
        # the device rollout step's key where the sampled action is discarded (values only)
        self._value_key = jax.device_put(np.zeros(2, np.uint32))
        # MLP policies act on the host (markovrl.deep.fast.host), sampling from this generator
        self._act_rng = np.random.default_rng(np.random.SeedSequence([cfg.seed, 0xAC7]))
        self._host: HostActorCritic | None = None
        self._host_theta: Any = None  # the theta self._host was built from
        dummy = np.zeros((1, *obs_shape), np.float32)
        check_network_fits(_param_shapes(self.net, init_key, dummy), 5, "the actor-critic")
        init = _init_params(self.net, init_key, dummy, cfg.seed)
        self._flat = FlatParams(init)
        self._tree: tuple[Any, Any] = (None, None)  # (theta, its parameter tree), cached
        self._theta: Any = None
        self.params = init
        self.tx = self._make_optimizer(cfg)
        # the optimisers' initial states are zeros (moments, step count): built without a compile
        shapes = jax.eval_shape(self.tx.init, jax.ShapeDtypeStruct((self._flat.size,), jnp.float32))
        self.opt_state: Any = jax.tree_util.tree_map(
            lambda x: jax.device_put(np.zeros(x.shape, x.dtype)), shapes
        )

    @property
    def params(self) -> Any:
        """The network's parameter tree (numpy views of the flat ``theta`` the agent keeps).

        The agent's state is one float32 vector ``theta`` on the device
        (:class:`FlatParams`): the update takes and returns it, so the compiled program
        does not split it into layers and join them again at every call.
        """
        theta, tree = self._tree
        if theta is not self._theta:
            tree = self._flat.unravel(np.asarray(self._theta))
            self._tree = (self._theta, tree)
        return tree

    @params.setter
    def params(self, tree: Any) -> None:
        self._theta = jax.device_put(self._flat.ravel(tree))

    # -- hooks for subclasses
    update_metrics: ClassVar[tuple[str, ...]] = ("policy_loss", "value_loss", "entropy", "loss")
    """What the update step reports (logged as ``train/<name>``)."""

    @property
    def steps_done(self) -> int:
        return self.steps

    @property
    def episodes_done(self) -> int:
        return self._episodes_done

    def _check_config(self, cfg: Any) -> None:
        """Refuse settings that do not fit together (before training starts)."""

    def _make_optimizer(self, cfg: Any) -> optax.GradientTransformation:
        raise NotImplementedError

    def _make_update(self) -> Callable[..., Any]:
        """``(theta, opt_state, batch, key, lr, extra) -> (theta, opt_state, metrics)``.

        ``theta`` is the flat parameter vector (:class:`FlatParams`; ``self._flat.unravel``
        gives the network's pytree); the function is traced inside the jitted train step.
        """
        raise NotImplementedError

    def _update_extras(self, progress_remaining: float) -> dict[str, float]:
        return {}

    def _update_uses_key(self) -> bool:
        """Whether the update draws random numbers (else the key is passed through as is)."""
        return True

    # -- shared machinery
    def _build_functions(self) -> None:
        # agents with the same settings (seed aside) and spaces share compiled functions
        cache_key = (
            type(self),
            dataclasses.replace(
                self.config,
                seed=0,
                log_interval=1,
                eval_every=0,
                periodic_eval_episodes=1,
                schedule_steps=0,
            ),
            self.discrete,
            self.action_dim,
            self._obs_shape,
        )
        found = _COMPILED.get(cache_key)
        if found is None:
            found = self._compile()
            _COMPILED[cache_key] = found
        self._policy_step, self._packed_step, self._mode_fn, self._train_step = found

    def _compile(self) -> tuple[Any, ...]:
        net, discrete, fast = self.net, self.discrete, self.config.fast
        flat = self._flat

        @jax.jit
        def policy_step(theta: Any, obs: Any, key: Any) -> tuple[Any, Any, Any]:
            params = flat.unravel(theta)
            out, value = forward(net, params, obs, fast)
            if discrete:
                a = jax.random.categorical(key, out)
                return a, losses.categorical_log_prob(out, a), value
            std = jnp.exp(params["log_std"])
            a = out + std * jax.random.normal(key, out.shape)
            return a, losses.gaussian_log_prob(out, params["log_std"], a), value

        @jax.jit
        def mode_fn(theta: Any, obs: Any) -> Any:
            out, _ = forward(net, flat.unravel(theta), obs, fast)
            return jnp.argmax(out, -1) if discrete else out

        @jax.jit
        def packed_step(theta: Any, obs: Any, key: Any) -> tuple[Any, Any]:
            key, sub = jax.random.split(key)
            a, logp, v = policy_step(theta, obs, sub)
            a = a[:, None].astype(jnp.float32) if discrete else a
            return jnp.concatenate([a, logp[:, None], v[:, None]], axis=1), key

        update = self._make_update()
        uses_key = self._update_uses_key()

        @jax.jit
        def train_step(
            theta: Any, opt_state: Any, key: Any, batch: dict[str, Any], lr: Any, extra: Any
        ) -> tuple[Any, Any, Any, Any]:
            """The algorithm's update of ``theta`` on one rollout (see :meth:`_batch`)."""
            if uses_key:
                key, sub = jax.random.split(key)
            else:
                sub = key
            theta, opt_state, metrics = update(theta, opt_state, batch, sub, lr, extra)
            return theta, opt_state, key, metrics

        return policy_step, packed_step, mode_fn, train_step

    def _batch(self, rollout: Rollout) -> dict[str, np.ndarray]:
        """A rollout as the update's flat batch, with GAE's advantages and returns (host)."""
        cfg = self.config
        rewards = rollout.rewards
        if cfg.reward_scale != 1.0:
            rewards = rewards * np.float32(cfg.reward_scale)
        adv, ret = gae(
            rewards,
            rollout.values,
            rollout.next_values,
            rollout.terminated,
            rollout.truncated,
            cfg.gamma,
            cfg.gae_lambda,
        )
        obs, actions = rollout.obs, rollout.actions
        return {
            "obs": obs.reshape(-1, *obs.shape[2:]),
            "actions": actions.reshape(-1, *actions.shape[2:]),
            "log_probs": rollout.log_probs.reshape(-1),
            "values": rollout.values.reshape(-1),
            "advantages": adv.reshape(-1),
            "returns": ret.reshape(-1),
        }

    def _ensure_collector(self) -> RolloutCollector:
        if self._collector is None:
            self._venv = make_vector_env(self.env, self.config.n_envs, fast=self.config.fast)
            if self._acts_on_host():
                policy_step: Callable[[Any, Any], tuple[Any, Any]] = lambda o, k: (  # noqa: E731
                    self._host_net().step(o, self._act_rng),
                    k,
                )
                value_fn: Callable[[Any], Any] = lambda o: self._host_net().value(o)  # noqa: E731
            else:
                policy_step = lambda o, k: self._packed_step(self._theta, o, k)  # noqa: E731
                value_fn = lambda o: self._packed_step(  # noqa: E731
                    self._theta, o, self._value_key
                )[0][:, -1]
            self._collector = RolloutCollector(
                self._venv,
                self._encode,
                policy_step,
                value_fn,
                self._to_env,
                self.obs_rms,
                continuous=not self.discrete,
            )
            restore, self._restore = self._restore, None
            if restore is not None:  # a loaded checkpoint's episodes, rebuilt by replay
                self._collector.restore(*restore)
            else:  # a fresh agent (or an old checkpoint): new episodes, seeded by the steps
                self._collector.reset(self.config.seed * 1_000_003 + self.steps)
        return self._collector

    def _acts_on_host(self) -> bool:
        """Whether the policy is evaluated in numpy on the host (``fast``, MLP policies)."""
        return bool(self.config.fast) and HostActorCritic.supports(self.net)

    def _host_net(self) -> HostActorCritic:
        """The numpy copy of the current parameters, rebuilt after each update."""
        if self._host is None or self._host_theta is not self._theta:
            # theta in one transfer; the layers are numpy views of it
            self._host = HostActorCritic(self.net, self.params)
            self._host_theta = self._theta
        return self._host

    def _to_env(self, action: np.ndarray) -> np.ndarray:
        if self.discrete:
            return action + self._action_start if self._action_start else action
        assert self._clip is not None
        return np.clip(action, *self._clip)

    def _progress_remaining(self, target: int) -> float:
        return max(0.0, 1.0 - self.steps / target)

    def _lr(self, progress_remaining: float) -> float:
        lr = float(self.config.learning_rate)
        return lr * progress_remaining if self.config.lr_schedule == "linear" else lr

    def learn(
        self,
        total_steps: int | None = None,
        *,
        episodes: int | None = None,
        run: Any = None,
        callbacks: list[Callback] | None = None,
        show_progress: bool = False,
    ) -> dict[str, Any]:
        """Train for ``total_steps`` more env steps, as Stable-Baselines3's ``learn`` does
        (the counters carry on from what earlier calls, or the checkpoint loaded, did).

        Each iteration collects ``n_envs * n_steps`` steps (the last one fewer, so that the
        run ends at ``total_steps``, or past it by less than ``n_envs`` when ``n_envs`` does
        not divide it), computes GAE advantages and updates; the linear schedules span
        ``schedule_steps`` (``total_steps`` when that is 0 or larger). Every
        ``log_interval`` steps, and once at the end of a run that reaches its horizon, a
        row goes to ``run`` (``metrics.csv`` and
        TensorBoard): ``train/episode_return`` and ``train/episode_length`` (means over
        the episodes that ended since the last row), ``train/episode_return_100``, the
        losses (``train/policy_loss``, ``train/value_loss``, ``train/entropy``,
        ``train/loss``; PPO adds ``train/approx_kl`` and ``train/clip_fraction``),
        ``train/learning_rate`` and ``time/steps_per_second`` (over the interval,
        evaluations excluded). With ``eval_every > 0`` the greedy policy plays
        ``periodic_eval_episodes`` episodes (seeds from 10000) at the first update past
        each multiple, logged as ``eval/mean_return`` and ``eval/std_return``. Every
        callback is called after each update with ``(step, metrics)`` (returning ``False``
        stops). A stop request (``self._stop``, which :mod:`markovrl.engine` sets on
        SIGINT/SIGTERM) ends it after the update under way: between rollouts, where
        :meth:`save` takes everything a resumed run needs to go on exactly.
        """
        if total_steps is None:
            if episodes is not None:
                raise ConfigError(
                    f"{self.algo} trains for a number of steps: give --steps, not --episodes"
                )
            raise ConfigError("give a budget: total_steps")
        total = self.steps_done + run_budget("total_steps", total_steps)
        return self._learn(total, run, callbacks, show_progress)

    def _learn(
        self,
        total_steps: int,
        run: Any,
        callbacks: list[Callback] | None,
        show_progress: bool,
    ) -> dict[str, Any]:
        """Collect a rollout, compute its advantages, take the algorithm's update; repeat."""
        from markovrl.runs import progress

        cfg = self.config
        collector = self._ensure_collector()
        horizon = max(cfg.schedule_steps, total_steps)  # the steps the schedules span
        log_every = max(1, cfg.log_interval // (cfg.n_envs * cfg.n_steps))
        eval_every = cfg.eval_every
        row = Row(
            next_eval=(self.steps // eval_every + 1) * eval_every if eval_every else math.inf,
            t_start=time.perf_counter(),
            steps_start=self.steps,
        )
        metrics: dict[str, Any] = {}
        stopped = False
        recent = self._recent
        with progress(total_steps, f"{self.algo} steps", show_progress) as bar:
            bar.update(self.steps)
            while self.steps < total_steps and not stopped:
                # n_envs x n_steps (the last rollout shorter: the run ends at its budget)
                n_steps = min(cfg.n_steps, -(-(total_steps - self.steps) // cfg.n_envs))
                rollout, self._key = collector.collect(n_steps, self._key)
                self._count_episodes(rollout)
                m, batch, lr = self._update(rollout, horizon)  # GAE, then the loss's step
                bar.update(self.steps, f"return {np.mean(recent):.1f}" if recent else None)
                evaluated = self._periodic_eval(row, run) if self.steps >= row.next_eval else {}
                # rows on a grid of updates, and the last, partial interval's at the end
                # (not where the budget ends before the horizon: a run meant to go on)
                last = self.steps >= total_steps and run is not None
                last = last and (total_steps >= horizon or run.metrics.rows == 0)
                if self.updates % log_every == 0 or last:
                    metrics = self._log_row(m, batch, lr, row, run)
                for cb in callbacks or []:
                    info = {
                        **metrics,
                        **evaluated,
                        "mean_return_100": np.mean(recent) if recent else None,
                    }
                    if cb(self.steps, info) is False:
                        stopped = True
                if self._stop:
                    break
        out: dict[str, Any] = {
            "steps": self.steps,
            "updates": self.updates,
            "episodes": self._episodes_done,
            "mean_return_100": float(np.mean(recent)) if recent else None,
            "stopped_early": stopped,
        }
        if self.last_eval is not None:
            out["last_eval"] = self.last_eval
        return out

    def _count_episodes(self, rollout: Rollout) -> None:
        self.steps += rollout.rewards.size  # n_envs x the rollout's steps
        self._episodes_done += len(rollout.episode_returns)
        self._recent[:] = (self._recent + rollout.episode_returns)[-100:]
        self._row_returns += rollout.episode_returns  # episodes ended since the last log row
        self._row_lengths += rollout.episode_lengths

    def _update(
        self, rollout: Rollout, total_steps: int
    ) -> tuple[dict[str, Any], dict[str, np.ndarray], float]:
        """One update of theta on the rollout: its metrics, its batch and the step size."""
        remaining = self._progress_remaining(total_steps)
        lr = self._lr(remaining)
        batch = self._batch(rollout)
        self._theta, self.opt_state, self._key, m = self._train_step(
            self._theta,
            self.opt_state,
            self._key,
            batch,
            np.float32(lr),
            {k: np.float32(v) for k, v in self._update_extras(remaining).items()},
        )
        self.updates += 1
        return m, batch, lr

    def _obs_batch(self, obs: Any) -> np.ndarray:
        arr, single = observation_batch(obs, self.env.observation_space)
        if not single:
            raise ValidationError(
                f"act takes one observation; got a batch of {len(arr)} (predict takes a batch)"
            )
        x = self._encode(arr)
        if self.obs_rms is not None:
            x = self.obs_rms.normalize(x)
        return x

    def act(self, obs: Any, explore: bool = False) -> Any:
        """The policy's mode (``explore=False``) or a sample from it, for one observation."""
        x = self._obs_batch(obs)
        if explore:
            self._key, sub = jax.random.split(self._key)
            a = np.asarray(self._policy_step(self._theta, x, sub)[0])[0]
        elif self._acts_on_host():
            a = self._host_net().mode(x)[0]
        else:
            a = np.asarray(self._mode_fn(self._theta, x))[0]
        if self.discrete:
            return int(a) + self._action_start
        assert self._clip is not None
        return np.clip(a, *self._clip)

    def close(self) -> None:
        if self._venv is not None:
            self._venv.close()
            self._venv = None
            self._collector = None
