"""DQN (Mnih et al. 2015) on the JAX-native MinAtar Breakout, compiled end to end.

The algorithm of :mod:`markovrl.deep.dqn` (text: experience replay, the target network
theta-minus, the target ``y = r + gamma max_a' Q(s', a'; theta-)`` of
:func:`markovrl.bellman.q_learning_target`) with the Python loop replaced by one
``lax.scan`` over a chunk of env steps: each step acts epsilon-greedily (uniformly at
random before ``learning_starts``, as the reference loop), steps
:func:`markovrl.envs.minatar_jax.auto_reset_step`, writes the transition into a ring
buffer of ``jnp`` arrays (uint8 frames), and after ``learning_starts`` samples a
minibatch uniformly and takes the reference DQN's update on it
(:func:`markovrl.deep.dqn.update_fn` on :func:`markovrl.deep.dqn.td_loss_fn`, with the
optimiser of :func:`markovrl.deep.dqn_config.make_optimizer`), the target network copied
(or Polyak-averaged with ``tau``) every ``target_update_interval`` updates. What is its
own is the loop and ``Q(s, . ; theta)`` by matrix products (:meth:`ScanDQN.q_values`). It
reads a :class:`~markovrl.deep.dqn.DQNConfig` (e.g. the ``minatar`` preset, Young & Tian
2019) and refuses the settings it does not implement.
"""

from __future__ import annotations

import time
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from markovrl.deep import losses
from markovrl.deep.dqn import DQNConfig, td_loss_fn, update_fn
from markovrl.deep.dqn_config import make_optimizer
from markovrl.deep.networks import QNetwork, q_forward
from markovrl.deep.replay import ReplaySample
from markovrl.envs import minatar_jax as mj
from markovrl.envs.minatar import BREAKOUT_CHANNELS, BREAKOUT_MAX_STEPS, MinAtarBreakoutEnv
from markovrl.errors import ConfigError

__all__ = [
    "Carry",
    "Replay",
    "ScanDQN",
    "StepLog",
    "TrainResult",
    "greedy_evaluation",
    "train",
    "train_with_evals",
]

_OBS_SHAPE = (mj.SIZE, mj.SIZE, len(BREAKOUT_CHANNELS))


class Replay(NamedTuple):
    """The replay memory D as a ring of ``capacity`` rows; row ``t % capacity`` holds step t."""

    obs: Any  # (capacity, 10, 10, 4) uint8
    actions: Any  # (capacity,) int32
    rewards: Any  # (capacity,) float32
    next_obs: Any  # (capacity, 10, 10, 4) uint8: the state the step produced
    terminated: Any  # (capacity,) bool: the ball was lost (a time limit is not termination)


class Carry(NamedTuple):
    """Everything the loop carries from one env step to the next."""

    params: Any  # theta
    target: Any  # theta-minus
    opt_state: Any
    env: mj.BreakoutState
    obs: Any  # the observation the agent acts on
    replay: Replay
    t: Any  # int32 env steps taken
    updates: Any  # int32 gradient updates taken
    episode_return: Any  # float32 return of the running episode so far
    key: Any


class StepLog(NamedTuple):
    """One row per env step, stacked over a chunk."""

    loss: Any  # the update's loss, NaN on a step without an update
    ended: Any  # an episode ended on this step
    episode_return: Any  # its return when it ended (NaN otherwise)


class TrainResult(NamedTuple):
    carry: Carry
    losses: np.ndarray  # one per update, in order
    episode_returns: np.ndarray  # one per finished episode, in order
    steps_per_s: float  # env steps per second, compilation excluded


def _refuse_unsupported(cfg: DQNConfig) -> None:
    wanted = {
        "torso": "minatar_cnn",
        "gradient_steps": 1,
        "double_q": False,
        "dueling": False,
        "n_step": 1,
        "prioritized": False,
        "n_envs": 1,
        "target_update_unit": "updates",
    }
    for name, value in wanted.items():
        got = getattr(cfg, name)
        if got != value:
            raise ConfigError(
                f"the compiled MinAtar loop supports {name} = {value!r} only; got {got!r}"
            )


class ScanDQN:
    """The compiled loop's pieces for one config: :meth:`init` and the jitted :meth:`run_chunk`.

    Args:
        config: the DQN settings (see :func:`markovrl.config.load_preset` for ``minatar``).
        total_steps: the run's length, for the epsilon schedule when ``exploration_steps``
            is 0 (``exploration_fraction`` of the run), as the reference loop.
        chunk: env steps per compiled call.
        sticky_action_prob: the env's (the paper's 0.1).
        minimal_action_set: three actions instead of the paper's six.
        max_steps: the episode time limit (the registered id's 10,000).
    """

    def __init__(
        self,
        config: DQNConfig,
        total_steps: int,
        chunk: int = 1000,
        sticky_action_prob: float = 0.1,
        minimal_action_set: bool = False,
        max_steps: int = BREAKOUT_MAX_STEPS,
    ) -> None:
        _refuse_unsupported(config)
        if chunk < 1:
            raise ConfigError(f"chunk must be >= 1; got {chunk!r}")
        if total_steps < 1:
            raise ConfigError(f"total_steps must be >= 1; got {total_steps!r}")
        if not 0.0 <= sticky_action_prob <= 1.0:
            raise ConfigError(
                f"sticky_action_prob must be a probability in [0, 1]; got {sticky_action_prob!r}"
            )
        self.config = config
        self.chunk = chunk
        self.sticky_action_prob = float(sticky_action_prob)
        self.minimal_action_set = minimal_action_set
        self.max_steps = max_steps
        self.n_actions = mj.n_actions(minimal_action_set)
        self.net = QNetwork(self.n_actions, torso="minatar_cnn")
        c = config
        self.eps_span = float(
            max(c.exploration_steps or c.exploration_fraction * total_steps, 1e-12)
        )
        self.opt = make_optimizer(c.optimizer, float(c.learning_rate), float(c.max_grad_norm))
        self._loss = td_loss_fn(self.q_values, c.loss, double_q=False)
        self._one_update = update_fn(
            self._loss,
            self.opt,
            lambda t, p: losses.polyak_update(t, p, float(c.tau)),
            c.target_network,
            True,  # theta- follows every C updates (target_update_unit = "updates")
            c.target_update_interval,
        )
        self.run_chunk = jax.jit(self._run_chunk, donate_argnums=0)
        self.jit_q_values = jax.jit(self.q_values)  # compiled once for every evaluation

    # ------------------------------------------------------------------ pieces
    def q_values(self, params: Any, obs: Any) -> Any:
        """``Q(s, . ; theta)`` of a batch of observations: ``net.apply`` by matrix products
        (:func:`~markovrl.deep.networks.q_forward`, the convolution as one product of its
        3x3 patches with the kernel), as the Python loop's fast path computes it."""
        return q_forward(self.net, params, obs)

    def sample(self, batch: Replay) -> ReplaySample:
        """The minibatch as the reference DQN's: termination folded into the discount."""
        discounts = self.config.gamma * (1.0 - batch.terminated.astype(jnp.float32))
        return ReplaySample(
            obs=batch.obs,
            actions=batch.actions,
            rewards=batch.rewards,
            discounts=discounts,
            next_obs=batch.next_obs,
            weights=None,  # type: ignore[arg-type]  # uniform replay: no importance weights
            indices=None,  # type: ignore[arg-type]
        )

    def loss(self, params: Any, target: Any, batch: Replay) -> Any:
        """The reference DQN's ``L(theta)`` (Huber or squared TD error) against theta-minus."""
        return self._loss(params, target, self.sample(batch), None)[0]

    def init(self, key: Any | None = None) -> Carry:
        """The start of a run: fresh network (theta- = theta), empty replay, a new game."""
        c = self.config
        key = jax.random.key(c.seed) if key is None else key
        k_net, k_env, key = jax.random.split(key, 3)
        params = self.net.init(k_net, jnp.zeros((1, *_OBS_SHAPE), dtype=jnp.uint8))
        env, obs = mj.reset(k_env)
        n = c.buffer_size
        replay = Replay(
            obs=jnp.zeros((n, *_OBS_SHAPE), dtype=jnp.uint8),
            actions=jnp.zeros((n,), dtype=jnp.int32),
            rewards=jnp.zeros((n,), dtype=jnp.float32),
            next_obs=jnp.zeros((n, *_OBS_SHAPE), dtype=jnp.uint8),
            terminated=jnp.zeros((n,), dtype=bool),
        )
        carry = Carry(
            params=params,
            target=params,
            opt_state=self.opt.init(params),
            env=env,
            obs=obs,
            replay=replay,
            t=jnp.int32(0),
            updates=jnp.int32(0),
            episode_return=jnp.float32(0.0),
            key=key,
        )
        # every leaf its own buffer: the carry is donated to each chunk
        return jax.tree.map(jnp.copy, carry)

    def update(self, learner: tuple[Any, Any, Any, Any], batch: Replay) -> Any:
        """The reference DQN's update on ``batch``; theta- follows every C updates."""
        learner, (loss, _delta) = self._one_update(learner, (self.sample(batch), None))
        return learner, loss

    def _step(self, carry: Carry, _: Any) -> tuple[Carry, StepLog]:
        c = self.config
        key, k_explore, k_random, k_env, k_batch = jax.random.split(carry.key, 5)
        t = carry.t
        eps = c.exploration_initial_eps + (c.exploration_final_eps - c.exploration_initial_eps) * (
            jnp.minimum(1.0, t / self.eps_span)
        )
        explore = (t < c.learning_starts) | (jax.random.uniform(k_explore) < eps)
        random_action = jax.random.randint(k_random, (), 0, self.n_actions)
        greedy = jnp.argmax(self.q_values(carry.params, carry.obs[None])[0]).astype(jnp.int32)
        action = jnp.where(explore, random_action, greedy)
        out = mj.auto_reset_step(
            carry.env,
            action,
            k_env,
            self.sticky_action_prob,
            self.minimal_action_set,
            self.max_steps,
        )
        row = t % c.buffer_size
        r = carry.replay
        replay = Replay(
            obs=r.obs.at[row].set(carry.obs),
            actions=r.actions.at[row].set(action),
            rewards=r.rewards.at[row].set(out.reward),
            next_obs=r.next_obs.at[row].set(out.next_obs),
            terminated=r.terminated.at[row].set(out.terminated),
        )
        ended = out.terminated | out.truncated
        ep_return = carry.episode_return + out.reward
        carry = carry._replace(
            env=out.state,
            obs=out.obs,
            replay=replay,
            t=t + 1,
            episode_return=jnp.where(ended, 0.0, ep_return),
            key=key,
        )
        learn = ((t + 1) % c.train_freq == 0) & (t + 1 > c.learning_starts)
        # the minibatch is gathered outside the branch, which then carries only the
        # learner (a branch that carried the replay memory would copy it every step)
        idx = jax.random.randint(k_batch, (c.batch_size,), 0, jnp.minimum(t + 1, c.buffer_size))
        batch = jax.tree.map(lambda x: x[idx], replay)
        learner = (carry.params, carry.target, carry.opt_state, carry.updates)
        learner, loss = jax.lax.cond(
            learn,
            self.update,
            lambda lr, _b: (lr, jnp.float32(jnp.nan)),
            learner,
            batch,
        )
        params, target, opt_state, n_updates = learner
        carry = carry._replace(params=params, target=target, opt_state=opt_state, updates=n_updates)
        return carry, StepLog(loss, ended, jnp.where(ended, ep_return, jnp.nan))

    def _run_chunk(self, carry: Carry) -> tuple[Carry, StepLog]:
        return jax.lax.scan(self._step, carry, None, length=self.chunk)


def train(
    config: DQNConfig,
    steps: int,
    chunk: int = 1000,
    sticky_action_prob: float = 0.1,
    minimal_action_set: bool = False,
    max_steps: int = BREAKOUT_MAX_STEPS,
) -> TrainResult:
    """``steps`` env steps (rounded up to whole chunks) of compiled DQN from ``config.seed``."""
    if config.learning_starts >= steps:
        raise ConfigError(
            f"learning_starts {config.learning_starts} is beyond the run of {steps} steps"
        )
    chunk = min(chunk, steps)
    algo = ScanDQN(config, steps, chunk, sticky_action_prob, minimal_action_set, max_steps)
    carry = algo.init()
    n_chunks = -(-steps // chunk)
    logs = []
    carry, log = algo.run_chunk(carry)  # the first call compiles; it is timed apart
    jax.block_until_ready(carry)
    logs.append(jax.device_get(log))
    start = time.perf_counter()
    for _ in range(n_chunks - 1):
        carry, log = algo.run_chunk(carry)
        logs.append(jax.device_get(log))
    jax.block_until_ready(carry)
    elapsed = time.perf_counter() - start
    loss = np.concatenate([np.asarray(g.loss) for g in logs])
    ended = np.concatenate([np.asarray(g.ended) for g in logs])
    returns = np.concatenate([np.asarray(g.episode_return) for g in logs])
    timed = (n_chunks - 1) * chunk
    return TrainResult(
        carry=carry,
        losses=loss[~np.isnan(loss)],
        episode_returns=returns[ended],
        steps_per_s=timed / elapsed if timed else float("nan"),
    )


def greedy_evaluation(algo: ScanDQN, params: Any, episodes: int, seed: int) -> Any:
    """``argmax_a Q(s, a; theta)`` played in ``markovrl/MinAtar-Breakout-v0`` (the numpy env,
    the loop's sticky actions and action set), as ``agent.evaluate`` plays the Python loop's."""
    from markovrl.agent import evaluate_policy_in_env

    def act(obs: Any) -> int:
        return int(np.argmax(np.asarray(algo.jit_q_values(params, np.asarray(obs)[None]))[0]))

    env = MinAtarBreakoutEnv(algo.sticky_action_prob, algo.minimal_action_set)
    return evaluate_policy_in_env(env, act, episodes, seed, max_episode_steps=algo.max_steps)


def train_with_evals(
    config: DQNConfig,
    steps: int,
    every: int,
    eval_episodes: int = 0,
    eval_seed: int = 100_000,
    on_point: Any = None,
) -> dict[str, Any]:
    """``steps`` env steps of compiled DQN in calls of ``every`` steps, a curve point after each.

    Each point holds the frames so far, the mean return of the last 100 finished training
    episodes (the MinAtar paper's curve), the episodes, the last loss, the stretch's
    steps/s and, with ``eval_episodes``, the greedy return (:func:`greedy_evaluation`,
    episodes seeded ``eval_seed`` on). ``on_point(point)`` is called with each. Returns the
    curve, the final carry and the seconds of the whole call.
    """
    if every < 1 or steps % every:
        raise ConfigError(
            f"the compiled loop runs whole calls of --eval-every steps: {steps} steps is not "
            f"a multiple of {every}"
        )
    t_start = time.perf_counter()
    algo = ScanDQN(config, steps, chunk=every)
    carry = algo.init()
    returns: list[float] = []
    curve: list[dict[str, Any]] = []
    for done in range(every, steps + 1, every):
        t0 = time.perf_counter()
        carry, log = algo.run_chunk(carry)
        log = jax.device_get(log)
        seconds = time.perf_counter() - t0
        ended = np.asarray(log.ended)
        returns.extend(np.asarray(log.episode_return)[ended].tolist())
        losses = np.asarray(log.loss)
        losses = losses[~np.isnan(losses)]
        point: dict[str, Any] = {
            "frames": done,
            "mean_return_100": float(np.mean(returns[-100:])) if returns else None,
            "episodes": len(returns),
            "loss": float(losses[-1]) if losses.size else None,
            "steps_per_second": every / seconds,
        }
        if eval_episodes:
            res = greedy_evaluation(algo, carry.params, eval_episodes, eval_seed)
            point["greedy_return"] = res.mean_return
        curve.append(point)
        if on_point is not None:
            on_point(point)
    return {
        "curve": curve,
        "carry": carry,
        "algo": algo,
        "seconds": time.perf_counter() - t_start,
    }
