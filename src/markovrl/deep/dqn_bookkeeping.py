"""DQN's run-facing half: environments, acting for users, evaluation, metrics, checkpoints.

None of this is the text's algorithm (that is :mod:`markovrl.deep.dqn`); it is what a
run needs around it. :class:`DQNBookkeeping` is the part of :class:`~markovrl.deep.dqn.DQN`
that sets up the environments it steps, answers ``act``, ``q_values`` and the step and
episode counters, evaluates the greedy policy (periodically during ``learn`` and on
demand), writes GIFs of it, fills ``metrics.csv`` rows in the vocabulary of
:mod:`markovrl.runs` (with ``||Q - Q*||_inf`` where the env has an exact model), watches
the loss for NaN, and saves and loads checkpoints: the parameters, optimiser state,
replay memory, counters, every RNG state and the episodes under way, so a resumed run
continues bit for bit. :class:`Due` is when each periodic task of a ``learn`` call is
next due.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from markovrl.agent import (
    Callback,
    EvalResult,
    evaluate_policy_in_env,
    evaluation_counts,
    observation_batch,
)
from markovrl.checkpoint import (
    COUNTER,
    check_arrays,
    check_state,
    config_in,
    flatten_tree,
    restore_rng,
    save_checkpoint,
)
from markovrl.config import config_to_dict
from markovrl.deep.collector import StepCollector
from markovrl.deep.dqn_config import DQNConfig, q_spaces
from markovrl.deep.fast.dqn import host_greedy
from markovrl.engine import CHECKPOINT
from markovrl.envs.make import copy_env
from markovrl.errors import CheckpointError, ConfigError, MarkovRLError, TrainingDiverged

if TYPE_CHECKING:
    from collections import deque
    from collections.abc import Callable

    from markovrl.runs import Run

__all__ = ["DQNBookkeeping", "Due"]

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
_POLICY_SCHEMA: dict[str, Any] = {"config": dict, "counters": dict}
_COUNTERS_SCHEMA: dict[str, Any] = {
    "num_timesteps": COUNTER,
    "n_calls": COUNTER,
    "n_updates": COUNTER,
    "episodes": COUNTER,
    "target_dirty": bool,
}


@dataclass
class Due:
    """The env step at which each periodic task of a ``learn`` call is next due (inf: never)."""

    log: float
    checkpoint: float
    eval: float
    bar: int
    t_start: float
    steps_start: int
    logged: int = -1  # the env step of the last metrics row this call logged

    @classmethod
    def after(cls, now: int, cfg: DQNConfig) -> Due:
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


def _tree_from(like: Any, arrays: dict[str, np.ndarray], prefix: str) -> Any:
    """``like``'s tree with each leaf taken from ``arrays`` under its flattened name."""
    import jax
    import jax.numpy as jnp

    def leaf(path: Any, _: Any) -> Any:
        return jnp.asarray(arrays["/".join([prefix, *(str(k.key) for k in path)])])

    return jax.tree_util.tree_map_with_path(leaf, like)


class DQNBookkeeping:
    """Evaluation, metrics, the loss check and checkpoints of :class:`~markovrl.deep.dqn.DQN`."""

    # the agent's attributes this half reads and writes (set by DQN.__init__)
    config: DQNConfig
    env: Any
    net: Any
    params: Any
    target_params: Any
    opt_state: Any
    buffer: Any
    collector: StepCollector
    rng: np.random.Generator
    num_timesteps: int
    n_calls: int
    n_updates: int
    one_hot: int
    n_actions: int
    obs_shape: tuple[int, ...]
    obs_dtype: Any
    on_eval: Callable[[int, EvalResult], None] | None
    _act_rng: np.random.Generator
    _key: Any
    _atari: Any
    _eval_env: Any
    _target_dirty: bool
    _last_loss: float | None
    _last_finite: tuple[int, float] | None
    _pending: list[tuple[int, int, Any]]
    _row_episodes: int
    _truth: Any
    _stop: bool
    _fns: dict[str, Any]
    _greedy_cache: tuple[Any, Any] | None
    last_eval: dict[str, Any] | None
    eval_history: list[tuple[int, float]]

    def epsilon(self, t: int, total: int) -> float:  # pragma: no cover - DQN defines it
        raise NotImplementedError

    # ------------------------------------------------------------------ environments
    def _environments(self, env: Any, network: Any) -> list[Any]:
        """The envs to step (Nature's wrappers on raw ALE screens), and the spaces' shapes."""
        from markovrl.deep.atari import atari_setup

        cfg = self.config
        self._atari = atari_setup(env, cfg.atari, cfg.n_envs)
        if self._atari is not None:
            env = self._atari.envs[0]
            if cfg.torso == "mlp" and network is None:
                raise ConfigError(
                    "DQN on Atari frames needs torso='nature_cnn' "
                    "(--preset nature, or --set torso=nature_cnn)"
                )
        self.env = env
        self.obs_shape, self.obs_dtype, self.one_hot, self.n_actions = q_spaces(env)
        self._eval_env: Any = None
        if self._atari is not None:
            return list(self._atari.envs)
        return [env] + [copy_env(env) for _ in range(cfg.n_envs - 1)]

    def _start_envs(self) -> None:
        """First reset (env i seeded ``seed * 1000 + i``), or rebuild the saved episodes."""
        obs = self.collector.start(self.config.seed if self.num_timesteps == 0 else None)
        sync = getattr(self.buffer, "sync_episodes", None)
        if sync is not None:  # frame replay: an episode cut here has no next frame
            sync(obs)

    # ------------------------------------------------------------------ counters and the greedy policy
    @property
    def steps_done(self) -> int:
        return self.num_timesteps

    @property
    def episodes_done(self) -> int:
        return self.collector.episodes

    @property
    def episodes(self) -> int:
        """Episodes ended in training."""
        return self.collector.episodes

    @property
    def recent_returns(self) -> deque[float]:
        """The returns of the last 100 training episodes."""
        return self.collector.recent_returns

    def _as_batch(self, obs: Any) -> tuple[np.ndarray, bool]:
        """``obs`` as a batch, and whether it was one observation (a batch of one)."""
        arr, single = observation_batch(obs, self.env.observation_space)
        return np.asarray(arr, dtype=self.obs_dtype), single

    def q_values(self, obs: Any) -> np.ndarray:
        """``Q(s, . ; theta)`` for one observation or a batch of them."""
        arr, single = self._as_batch(obs)
        q = np.asarray(self._fns["q_values"](self.params, arr))
        return q[0] if single else q

    def act(self, obs: Any, explore: bool = False, epsilon: float | None = None) -> Any:
        """``argmax_a Q(s, a; theta)`` (or epsilon-greedy with ``explore``) for one obs or a batch."""
        arr, single = self._as_batch(obs)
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
                self._eval_env = copy_env(self.env)
            except ConfigError:
                self._eval_env = self.env  # no spec: the training episode restarts after
        return self._eval_env

    def evaluate(
        self, episodes: int = 10, seed: int = 0, epsilon: float | None = None
    ) -> EvalResult:
        """Greedy return over ``episodes`` episodes (seeds ``seed .. seed+episodes-1``)."""
        episodes, seed = evaluation_counts(episodes, seed)
        env = self._evaluation_env()
        greedy = self._greedy_fn(self.params)
        dtype = self.obs_dtype

        def act(o: Any) -> int:
            return int(greedy(np.asarray(o, dtype=dtype)[None])[0])

        if epsilon is None:  # Atari: the Nature protocol's epsilon 0.05; else greedy
            from markovrl.deep.atari import EVAL_EPSILON

            epsilon = EVAL_EPSILON if self._atari is not None else 0.0
        if epsilon == 0.0 and env is not self.env:
            lockstep = self._lockstep_evaluation(env, episodes, seed)
            if lockstep is not None:
                return lockstep
        result = evaluate_policy_in_env(
            env,
            act,
            episodes=episodes,
            seed=seed,
            epsilon=epsilon,
            rng=np.random.default_rng(seed),
        )
        if env is self.env:
            self.collector.obs = None
        return result

    def _lockstep_evaluation(self, env: Any, episodes: int, seed: int) -> EvalResult | None:
        """The same greedy evaluation with its episodes in lockstep, where the env and the
        network allow it (:mod:`markovrl.deep.fast.evaluation`), else None."""
        from markovrl.deep.fast.dqn import host_greedy
        from markovrl.deep.fast.evaluation import lockstep_evaluation

        rows = host_greedy(self.net, self.params, rows=True) if self.config.fast else None
        if rows is None or self.obs_dtype != np.float32:
            return None
        return lockstep_evaluation(env, rows, episodes=episodes, seed=seed)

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

    # ------------------------------------------------------------------ periodic tasks
    def _report(self, due: Due, horizon: int, run: Run | None, callbacks: list[Callback]) -> bool:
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
                run.log(now, **self._metrics(horizon, seconds, now - due.steps_start))
                due.logged = now
        if now >= due.checkpoint:
            due.checkpoint += cfg.checkpoint_every
            if run is not None:
                self._check_losses()
                self.save(Path(run.path) / CHECKPOINT)
        if callbacks:
            m = {"episodes": self.collector.episodes, "n_updates": self.n_updates}
            return any(cb(now, m) is False for cb in callbacks)
        return False

    def _periodic_eval(self, now: int, run: Run | None) -> None:
        res = self.evaluate(self.config.periodic_eval_episodes, seed=10_000)
        self.last_eval = {"step": now, **res.as_dict()}
        self.eval_history.append((now, res.mean_return))
        if self.collector.obs is None:  # evaluated in the training env itself
            self._start_envs()
        if run is not None:
            run.log(now, **{"eval/mean_return": res.mean_return, "eval/std_return": res.std_return})
        if self.on_eval is not None:
            self.on_eval(now, res)

    def _summary(
        self, due: Due, total: int, horizon: int, run: Run | None, stopped_by_callback: bool
    ) -> dict[str, Any]:
        self._check_losses()
        seconds = time.perf_counter() - due.t_start
        steps = self.num_timesteps - due.steps_start
        if run is not None and self._last_row_due(due, total, horizon, run):
            run.log(self.num_timesteps, **self._metrics(horizon, seconds, steps))
        returns = self.collector.recent_returns
        out: dict[str, Any] = {
            "steps": self.num_timesteps,
            "episodes": self.collector.episodes,
            "n_updates": self.n_updates,
            "steps_per_second": steps / seconds if seconds > 0 else None,
            "mean_return_last_100": float(np.mean(returns)) if returns else None,
            "last_loss": self._last_loss,
            "stopped_early": stopped_by_callback,
        }
        if self.last_eval is not None:
            out["last_eval"] = self.last_eval
        return out

    def _last_row_due(self, due: Due, total: int, horizon: int, run: Run) -> bool:
        """Whether the run's end logs the last, partial interval's row.

        Every run that ends (its budget used up, an episode budget reached, a callback's
        stop) logs one, unless its last row is at this step already; a stop request
        (SIGINT/SIGTERM) does not, nor does a run whose budget ends before its schedules'
        horizon (one meant to be resumed: its rows stay those of the unbroken run), unless
        it has logged no row at all.
        """
        if (self._stop and self.num_timesteps < total) or due.logged == self.num_timesteps:
            return False
        return run.metrics.rows == 0 or total >= horizon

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

    # ------------------------------------------------------------------ metrics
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

    def _metrics(self, horizon: int, seconds: float, steps: int) -> dict[str, Any]:
        c = self.collector
        m: dict[str, Any] = {
            "train/epsilon": self.epsilon(self.num_timesteps, horizon)
            if self.num_timesteps >= self.config.learning_starts
            else 1.0,
            "train/episodes": c.episodes,
            "train/n_updates": self.n_updates,
            "time/steps_per_second": steps / seconds if seconds > 0 else 0.0,
        }
        if self._last_loss is not None:
            m["train/loss"] = self._last_loss
        # the episodes that ended since the last row (at most the last 100 are kept)
        k = min(c.episodes - self._row_episodes, len(c.recent_returns))
        self._row_episodes = c.episodes
        if k > 0:
            m["train/episode_return"] = float(np.mean(list(c.recent_returns)[-k:]))
            m["train/episode_length"] = float(np.mean(list(c.recent_lengths)[-k:]))
        if c.recent_returns:
            m["train/episode_return_100"] = float(np.mean(c.recent_returns))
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
        if self.collector.obs is not None:
            q = self.q_values(self.collector.obs)
            return {"train/mean_q": float(np.mean(np.max(q, axis=-1)))}
        return {}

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

        c = self.collector
        arrays = self._model_arrays()
        arrays.update(self.buffer.state_arrays())
        starts, env_arrays = c.episode_state()
        arrays.update(env_arrays)
        state = {
            "algo": "dqn",
            "env_id": getattr(getattr(self.env, "spec", None), "id", None),
            "config": config_to_dict(self.config),
            "counters": self._counters(),
            "rng": self.rng.bit_generator.state,
            "act_rng": self._act_rng.bit_generator.state,
            "replay": self.buffer.state_dict(),
            "envs": starts,
            "recent_returns": list(c.recent_returns),
            "recent_lengths": list(c.recent_lengths),
            "last_loss": self._last_loss,
            "last_eval": self.last_eval,
            "eval_history": self.eval_history,
            "n_opt_leaves": len(jax.tree.leaves(self.opt_state)),
        }
        return save_checkpoint(directory, arrays, state)

    def _counters(self) -> dict[str, Any]:
        return {
            "num_timesteps": self.num_timesteps,
            "n_calls": self.n_calls,
            "n_updates": self.n_updates,
            "episodes": self.collector.episodes,
            "target_dirty": self._target_dirty,
            "row_episodes": self._row_episodes,
        }

    def save_policy(self, directory: str | Path) -> Path:
        """Write what evaluating the greedy policy needs: theta, the settings and the counters.

        The engine's ``best/`` is such a checkpoint (no theta-minus, optimiser state,
        replay memory, RNG states or episodes): :meth:`load` gives an agent that acts
        and evaluates as this one; training it again starts those afresh.
        """
        import jax

        arrays = flatten_tree(jax.device_get(self.params), "params")
        state = {
            "algo": "dqn",
            "policy_only": True,
            "env_id": getattr(getattr(self.env, "spec", None), "id", None),
            "config": config_to_dict(self.config),
            "counters": self._counters(),
            "last_eval": self.last_eval,
        }
        return save_checkpoint(directory, arrays, state)

    @classmethod
    def load(cls, directory: str | Path, env: Any = None) -> Any:
        """Rebuild an agent from :meth:`save`'s (or :meth:`save_policy`'s) checkpoint.

        ``env`` defaults to the environment id the checkpoint names.
        """
        from markovrl.api import env_of, read_checkpoint_of

        directory, env, arrays, state = read_checkpoint_of(directory, env, "dqn")
        policy_only = state.get("policy_only") is True
        check_state(state, _POLICY_SCHEMA if policy_only else _STATE_SCHEMA, directory)
        check_state(state["counters"], _COUNTERS_SCHEMA, f"{directory} counters")
        cfg = config_in(state, DQNConfig, directory)
        agent = cls(env_of(state, env, directory), cfg)  # type: ignore[call-arg]
        if policy_only:
            agent._restore_policy(arrays, state, directory)
            return agent
        # every array as this agent's own, exactly: nothing is reshaped or cast
        check_arrays(arrays, agent._model_arrays(), directory)
        try:
            agent._restore_model(arrays)
            agent._restore_run(arrays, state, directory)
        except KeyError as exc:
            raise CheckpointError(f"checkpoint {directory} is missing {exc}") from None
        return agent

    def _restore_policy(
        self, arrays: dict[str, np.ndarray], state: dict[str, Any], directory: str | Path
    ) -> None:
        import jax

        check_arrays(arrays, flatten_tree(jax.device_get(self.params), "params"), directory)
        self.params = self.target_params = _tree_from(self.params, arrays, "params")
        c = state["counters"]
        self.num_timesteps, self.n_calls = int(c["num_timesteps"]), int(c["n_calls"])
        self.n_updates, self.collector.episodes = int(c["n_updates"]), int(c["episodes"])
        self.last_eval = state.get("last_eval")

    def _restore_model(self, arrays: dict[str, np.ndarray]) -> None:
        import jax
        import jax.numpy as jnp

        self.params = _tree_from(self.params, arrays, "params")
        self.target_params = _tree_from(self.target_params, arrays, "target")
        treedef: Any = jax.tree.structure(self.opt_state)
        leaves = [jnp.asarray(arrays[f"opt/{i}"]) for i in range(treedef.num_leaves)]
        self.opt_state = jax.tree.unflatten(treedef, leaves)
        self._key = jnp.asarray(arrays["jax_key"])

    def _restore_run(
        self, arrays: dict[str, np.ndarray], state: dict[str, Any], directory: str | Path
    ) -> None:
        c = state["counters"]
        self.num_timesteps = int(c["num_timesteps"])
        self.n_calls = int(c["n_calls"])
        self.n_updates = int(c["n_updates"])
        self.collector.episodes = int(c["episodes"])
        self._target_dirty = bool(c["target_dirty"])
        restore_rng(self.rng, state["rng"], "rng", directory)
        restore_rng(self._act_rng, state["act_rng"], "act_rng", directory)
        self.buffer.load_state(arrays, state["replay"])
        self.collector.recent_returns.extend(float(x) for x in state.get("recent_returns", []))
        self.collector.recent_lengths.extend(int(x) for x in state.get("recent_lengths", []))
        self._row_episodes = int(c.get("row_episodes", self.collector.episodes))
        self._last_loss = state.get("last_loss")
        self.last_eval = state.get("last_eval")
        self.eval_history = [(int(a), float(b)) for a, b in state.get("eval_history", [])]
        if state.get("envs"):
            self.collector.restore(state["envs"], arrays)
