"""Deep Q-Learning (text section 5): an online network theta, a target network theta-minus, replay.

The text's algorithm, and where each line of it is below:

    for t = 1, 2, ...                                               (DQN._learn)
        a_t = uniform with probability epsilon, else argmax_a Q(s_t, a; theta)
                                                                    (DQN._epsilon_greedy)
        step the env: r_{t+1}, s_{t+1}; store (s_t, a_t, r_{t+1}, s_{t+1}) in D
                                                                    (StepCollector.step, D.add)
        every train_freq steps: sample minibatches from D           (DQN._train)
            y = r + gamma (1 - terminated) max_a' Q(s', a'; theta^-)
            L(theta) = E[(y - Q(s, a; theta))^2]                    (td_loss_fn)
            theta <- optimiser step on grad L(theta)                (update_fn)
        every C updates (or C env steps): theta^- <- theta          (update_fn, DQN._update_target)

The target comes from :func:`markovrl.bellman.q_learning_target` (or
:func:`markovrl.deep.losses.double_dqn_target` for Double DQN), the loss from
:func:`markovrl.deep.losses.td_loss`, squared or Huber (Mnih et al. 2015 clip the error,
which is the Huber loss). theta-minus starts equal to theta; ``tau < 1`` gives Polyak
averaging; ``target_update_unit = "env_steps"`` counts C in environment steps as
Stable-Baselines3 does. Epsilon decays linearly. :mod:`markovrl.deep.dqn_update`
compiles the update (a training phase's ``gradient_steps`` updates run as one jitted
``lax.scan``); the speed work of :mod:`markovrl.deep.fast.dqn` (the greedy action on the
host, a phase's targets at once) is on with ``fast=True`` and computes the same numbers. The settings are :class:`~markovrl.deep.dqn_config.DQNConfig`;
evaluation, metrics and checkpoints (a resumed run continues bit for bit) are the
agent's run-facing half, :class:`~markovrl.deep.dqn_bookkeeping.DQNBookkeeping`.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any, ClassVar, Literal

import numpy as np

from markovrl.agent import Callback, EvalResult, Predictor, preset_settings, run_budget
from markovrl.deep import dqn_update
from markovrl.deep.collector import StepCollector
from markovrl.deep.dqn_bookkeeping import DQNBookkeeping, Due
from markovrl.deep.dqn_config import DQNConfig, replay_memory
from markovrl.deep.memory import check_network_fits
from markovrl.deep.replay import ReplaySample
from markovrl.errors import ConfigError

if TYPE_CHECKING:
    from markovrl.runs import Run

__all__ = ["DQN", "DQNConfig", "td_loss_fn", "update_fn"]


# --------------------------------------------------------------------------- the update
def td_loss_fn(
    q_values: Callable[[Any, Any], Any], loss_kind: Literal["huber", "squared"], double_q: bool
) -> Callable[..., Any]:
    """``L(theta)`` on one minibatch, ``y = r + gamma (1 - terminated) max_a' Q(s', a'; theta-)``."""
    from markovrl.bellman import q_learning_target
    from markovrl.deep import losses

    def loss_fn(params: Any, target: Any, b: ReplaySample, q_next: Any) -> Any:
        """``(loss, TD errors)``; ``q_next`` is ``Q(s', . ; theta-)`` where had at once, else None."""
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

    return loss_fn


def update_fn(
    loss_fn: Callable[..., Any],
    opt: Any,
    polyak: Callable[[Any, Any], Any],
    target_network: bool,
    per_update_target: bool,
    interval: int,
) -> Callable[..., Any]:
    """One optimiser step on ``L(theta)``; every C updates (if counted so) ``theta- <- theta``."""
    import jax
    import optax

    grad_fn = jax.value_and_grad(loss_fn, has_aux=True)

    def one_update(state: Any, xs: tuple[ReplaySample, Any], lr_scale: Any = None) -> Any:
        """``(theta, theta-, optimiser state, updates)`` after one minibatch, and its losses."""
        b, q_next = xs
        params, target, opt_state, n = state
        (loss, delta), grads = grad_fn(params, target if target_network else params, b, q_next)
        updates, opt_state = opt.update(grads, opt_state, params)
        if lr_scale is not None:  # a scheduled step size: Adam's and RMSProp's steps scale with it
            updates = jax.tree.map(lambda u: u * lr_scale, updates)
        params = optax.apply_updates(params, updates)
        n = n + 1
        if target_network and per_update_target:
            due = (n % interval) == 0  # theta- <- theta only then: the other updates skip it
            target = jax.lax.cond(due, polyak, lambda t, _p: t, target, params)
        return (params, target, opt_state, n), (loss, delta)

    return one_update


# --------------------------------------------------------------------------- the agent
class DQN(DQNBookkeeping, Predictor):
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
        **settings: Any,
    ) -> None:
        from markovrl.deep._jax import enable_compilation_cache

        enable_compilation_cache()  # persistent XLA cache, before the first compile
        env, config = preset_settings(type(self), "dqn", env, config, preset, settings)
        if isinstance(env, str):
            from markovrl.envs.make import make_env

            env = make_env(env)
        self.config = cfg = config if config is not None else DQNConfig()
        if not isinstance(cfg, DQNConfig):
            raise ConfigError(f"config must be a DQNConfig; got {type(cfg).__name__}")
        envs = self._environments(env, network)
        self._networks(network)
        self.buffer: Any = replay_memory(
            cfg, self.obs_shape, self.obs_dtype, atari=self._atari is not None
        )  # the replay memory D
        self.collector = StepCollector(envs, self.obs_shape, self.obs_dtype)
        self.num_timesteps = 0  # env steps t, summed over envs
        self.n_calls = 0  # collection iterations (one step of every env)
        self.n_updates = 0  # gradient updates
        self._target_dirty = False  # theta changed since the last env-step target copy
        self._last_loss: float | None = None
        self._last_finite: tuple[int, float] | None = None
        self._pending: list[tuple[int, int, Any]] = []  # (step, updates before, losses)
        self._row_episodes = 0  # episodes ended by the last metrics row
        self._truth: Any = None  # GroundTruth and every state's observation, once computed
        self.last_eval: dict[str, Any] | None = None
        self.eval_history: list[tuple[int, float]] = []  # (step, greedy mean return)
        self._stop = False
        self._greedy_cache: tuple[Any, Any] | None = None
        self._state: Any = None  # (theta, theta-, optimiser state, updates) while learning

    def _networks(self, network: Any) -> None:
        """theta (initialised from the seed), theta^- = theta, the optimiser, the RNGs."""
        import jax

        from markovrl.deep.networks import QNetwork

        cfg = self.config
        self.net = (
            network
            if network is not None
            else QNetwork(
                n_actions=self.n_actions,
                torso=cfg.torso,
                features=tuple(cfg.net_arch),
                dueling=cfg.dueling,
            )
        )
        self._fns = dqn_update.functions(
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
        s_agent, s_act, s_jax = np.random.SeedSequence(cfg.seed).spawn(3)
        self.rng = np.random.default_rng(s_agent)
        self._act_rng = np.random.default_rng(s_act)
        key = jax.random.PRNGKey(int(s_jax.generate_state(1)[0]))
        self._key, init_key = jax.random.split(key)
        dummy = np.zeros((1, *self.obs_shape), dtype=self.obs_dtype)
        x = jax.nn.one_hot(dummy, self.one_hot) if self.one_hot else dummy
        shapes = jax.eval_shape(self.net.init, init_key, x)  # theta's sizes, before theta
        check_network_fits(shapes, 5, "the Q-network")
        self.params = self.net.init(init_key, x)
        self.target_params = jax.tree.map(lambda a: a, self.params)
        self.opt_state = self._fns["opt"].init(self.params)

    # ------------------------------------------------------------------ acting
    def epsilon(self, t: int, total: int) -> float:
        """The exploration rate at env step ``t`` of schedules spanning ``total`` steps."""
        c = self.config  # linear from the initial to the final value over the decay's span
        span = max(c.exploration_steps or c.exploration_fraction * total, 1e-12)
        eps0, eps1 = c.exploration_initial_eps, c.exploration_final_eps
        return eps0 + (eps1 - eps0) * min(1.0, t / span)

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
        """Train for ``total_steps`` more env steps, as Stable-Baselines3's ``learn`` does
        (the counters carry on from what earlier calls, or the checkpoint loaded, did).

        ``episodes`` stops earlier once that many more episodes have ended. Epsilon's (and
        beta's) schedule spans ``schedule_steps``, or the steps done at the end of this call
        when that is 0 or larger. With ``run``, metrics go to ``run.log`` every
        ``log_interval`` steps, and once at the end of a run that reaches its horizon (see
        :meth:`_last_row_due`), and checkpoints to ``run.path / "checkpoint"`` (every
        ``checkpoint_every`` steps). A stop request (``self._stop``, which
        :mod:`markovrl.engine` sets on SIGINT/SIGTERM) ends it after the env step under
        way, where :meth:`save` takes everything a resumed run needs.
        """
        if total_steps is None:
            raise ConfigError(
                "DQN needs a step budget (--steps N): its epsilon schedule spans the run"
            )
        total = self.steps_done + run_budget("total_steps", total_steps)
        if episodes is not None:
            episodes = self.episodes_done + run_budget("episodes", episodes)
        self.config = self.config.for_run(self.config.horizon(total))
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

        cfg, envs = self.config, self.collector
        horizon = cfg.horizon(total)  # the steps epsilon's (and beta's) schedule spans
        if envs.obs is None:
            self._start_envs()
        self._set_state(self._device_state())
        due = Due.after(self.num_timesteps, cfg)
        stopped_by_callback = False
        with progress(total, "dqn", enabled=show_progress) as bar:
            bar.update(self.num_timesteps)
            while self.num_timesteps < total:
                if episodes is not None and envs.episodes >= episodes:
                    break
                actions = self._epsilon_greedy(horizon)  # a_t, epsilon-greedy in Q(s_t, . ; theta)
                self.buffer.add(*envs.step(actions))  # r_t, s_t+1; (s, a, r, s') into D
                self.num_timesteps += len(actions)
                self.n_calls += 1
                if self._target_due():  # theta- <- theta every C env steps (SB3's unit)
                    self._update_target()
                if self.n_calls % cfg.train_freq == 0 and self.num_timesteps > cfg.learning_starts:
                    self._train(horizon)  # minibatch from D, y, L(theta), optimiser step
                if self._report(due, horizon, run, callbacks):
                    stopped_by_callback = True
                    break
                if self.num_timesteps >= due.bar:
                    due.bar += 1000
                    r = envs.recent_returns
                    bar.update(self.num_timesteps, info=f"return {np.mean(r):.1f}" if r else "")
                if self._stop:
                    break
            bar.update(self.num_timesteps)
        return self._summary(due, total, horizon, run, stopped_by_callback)

    def _epsilon_greedy(self, horizon: int) -> list[int]:
        """Each env's action: uniform with probability epsilon (always before learning), else greedy."""
        n, n_actions = len(self.collector.envs), self.n_actions
        # one draw per env for "explore?", one for the random action: uniform on
        # 0..A-1 as floor(A * U) (A * U may round to A). Python floats: a handful
        # of numpy calls on one-element arrays would cost more than the env step.
        draws = self.rng.random(2 * n).tolist()
        uniform = [min(int(draws[n + i] * n_actions), n_actions - 1) for i in range(n)]
        if self.num_timesteps < self.config.learning_starts:
            return uniform
        eps = self.epsilon(self.num_timesteps, horizon)
        explore = [draws[i] < eps for i in range(n)]
        if all(explore):
            return uniform
        greedy = self._greedy_fn(self.params)(self.collector.obs).tolist()
        return [uniform[i] if explore[i] else greedy[i] for i in range(n)]

    def _target_due(self) -> bool:
        """Whether theta- is copied now: every C env steps (counted per env) once theta moved."""
        cfg = self.config
        if not cfg.target_network or cfg.target_update_unit != "env_steps":
            return False  # no target network, or copied inside the update every C updates
        every = max(cfg.target_update_interval // len(self.collector.envs), 1)
        return self.n_calls % every == 0 and (self._target_dirty or cfg.tau < 1.0)

    def _update_target(self) -> None:
        """``theta- <- theta`` (or Polyak's ``tau theta + (1 - tau) theta-``)."""
        params, target, opt_state, n = self._state
        self._set_state((params, self._fns["polyak"](target, params), opt_state, n))
        self._target_dirty = False

    def _train(self, horizon: int) -> None:
        """``gradient_steps`` minibatches from D, each one optimiser step on L(theta)."""
        cfg, buf = self.config, self.buffer
        beta = None
        if buf.prioritized:  # importance-sampling exponent, annealed to 1 over the run
            beta = cfg.priority_beta + (1.0 - cfg.priority_beta) * min(
                1.0, self.num_timesteps / horizon
            )
        batch = buf.sample(self.rng, cfg.batch_size, n_batches=cfg.gradient_steps, beta=beta)
        # SB3's linear schedule: lr x (1 - t/T), T the schedules' horizon, fixed within a phase
        scale = None
        if cfg.lr_schedule == "linear":
            scale = np.float32(max(0.0, 1.0 - self.num_timesteps / horizon))
        state, (losses, deltas) = self._fns["train_phase"](self._state, batch, scale)
        self._set_state(state)
        if buf.prioritized:
            buf.update_priorities(batch.indices, np.asarray(deltas))
        self.n_updates += cfg.gradient_steps
        self._target_dirty = True
        self._pending.append((self.num_timesteps, self.n_updates - cfg.gradient_steps, losses))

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
