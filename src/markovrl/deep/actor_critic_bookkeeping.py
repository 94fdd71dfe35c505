"""A2C's and PPO's run-facing half: metrics rows, evaluation and checkpoints.

None of this is the text's algorithm (that is :mod:`markovrl.deep.actor_critic`,
:mod:`markovrl.deep.a2c` and :mod:`markovrl.deep.ppo`); it is what a run needs around it.
:class:`OnPolicyBookkeeping` is the part of
:class:`~markovrl.deep.actor_critic.OnPolicyAgent` that fills ``metrics.csv`` rows in the
vocabulary of :mod:`markovrl.runs` (the update's losses, the critic's explained variance,
episode returns; a non-finite one is divergence), evaluates the policy's mode
(periodically during ``learn`` and on demand), and saves and loads checkpoints that
resume exactly. :class:`Row` is the clock of the current metrics row.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import jax
import jax.numpy as jnp
import numpy as np

from markovrl.agent import EvalResult, evaluate_policy_in_env, evaluation_counts
from markovrl.checkpoint import (
    COUNTER,
    check_arrays,
    check_state,
    config_in,
    flatten_tree,
    restore_rng,
    save_checkpoint,
    unflatten_tree,
)
from markovrl.config import config_to_dict
from markovrl.envs.make import copy_env
from markovrl.errors import CheckpointError, TrainingDiverged

__all__ = ["OnPolicyBookkeeping", "Row", "explained_variance"]

_POLICY_SCHEMA: dict[str, Any] = {
    "config": dict,
    "steps": COUNTER,
    "updates": COUNTER,
    "episodes": COUNTER,
}
_STATE_SCHEMA: dict[str, Any] = {
    "config": dict,
    "steps": COUNTER,
    "updates": COUNTER,
    "episodes": COUNTER,
    "envs": (list, type(None)),
    "recent_returns": list,
    "act_rng": (dict, type(None)),
}


def explained_variance(values: np.ndarray, returns: np.ndarray) -> float:
    """``1 - Var(G - V) / Var(G)``: how much of the returns' variance the critic explains."""
    var = float(np.var(returns))
    return float(1.0 - np.var(returns - values) / (var + 1e-8))


@dataclass
class Row:
    """When the next periodic evaluation is due, and the clock of the current metrics row."""

    next_eval: float
    t_start: float
    steps_start: int
    eval_seconds: float = 0.0


def _restore_policy(agent: Any, arrays: dict[str, np.ndarray], state: dict[str, Any]) -> None:
    """Put the parameters, observation statistics and counters of a checkpoint back."""
    agent.params = unflatten_tree(arrays, "params")  # numpy: the setter ravels it on the host
    if agent.obs_rms is not None:
        agent.obs_rms.mean = np.asarray(arrays["obs_rms/mean"], np.float64)
        agent.obs_rms.var = np.asarray(arrays["obs_rms/var"], np.float64)
        agent.obs_rms.count = float(state.get("obs_rms_count") or 1e-4)
    agent.steps = int(state["steps"])
    agent.updates = int(state["updates"])
    agent._episodes_done = int(state.get("episodes", 0))
    agent.last_eval = state.get("last_eval")


class OnPolicyBookkeeping:
    """Metrics rows, evaluation and checkpoints of :class:`~markovrl.deep.actor_critic.OnPolicyAgent`."""

    # the agent's attributes this half reads and writes (set by OnPolicyAgent.__init__)
    Config: ClassVar[type]
    algo: ClassVar[str]
    update_metrics: ClassVar[tuple[str, ...]]
    config: Any
    env: Any
    obs_rms: Any
    discrete: bool
    _encode: Callable[[Any], np.ndarray]
    _action_start: int
    opt_state: Any
    steps: int
    updates: int
    last_eval: dict[str, Any] | None
    on_eval: Callable[[int, EvalResult], None] | None
    _key: Any
    _act_rng: np.random.Generator
    _atari: Any
    _eval_env: Any
    _collector: Any
    _restore: Any
    _episodes_done: int
    _recent: list[float]
    _row_returns: list[float]
    _row_lengths: list[int]

    @property
    def params(self) -> Any:  # pragma: no cover - OnPolicyAgent defines it
        raise NotImplementedError

    def act(self, obs: Any, explore: bool = False) -> Any:  # pragma: no cover - the agent's
        raise NotImplementedError

    def _acts_on_host(self) -> bool:  # pragma: no cover - the agent's
        raise NotImplementedError

    def _host_net(self) -> Any:  # pragma: no cover - the agent's
        raise NotImplementedError

    def metric_columns(self) -> tuple[str, ...]:
        """The ``metrics.csv`` columns ``learn`` fills (names of :data:`markovrl.runs.VOCABULARY`)."""
        cols = [f"train/{k}" for k in self.update_metrics]
        cols += [
            "train/explained_variance",
            "train/learning_rate",
            "train/episodes",
            "train/episode_return",
            "train/episode_length",
            "train/episode_return_100",
        ]
        if self.config.eval_every:
            cols += ["eval/mean_return", "eval/std_return"]
        return (*cols, "time/steps_per_second")

    def _periodic_eval(self, row: Row, run: Any) -> dict[str, float]:
        while row.next_eval <= self.steps:
            row.next_eval += self.config.eval_every
        t_eval = time.perf_counter()
        res = self.evaluate(self.config.periodic_eval_episodes, seed=10_000)
        row.eval_seconds += time.perf_counter() - t_eval
        evaluated = {"eval/mean_return": res.mean_return, "eval/std_return": res.std_return}
        self.last_eval = {"step": self.steps, **res.as_dict()}
        if run is not None:
            run.log(self.steps, **evaluated)
        if self.on_eval is not None:
            self.on_eval(self.steps, res)
        return evaluated

    def _log_row(
        self, m: dict[str, Any], batch: dict[str, np.ndarray], lr: float, row: Row, run: Any
    ) -> dict[str, Any]:
        """The update's metrics as a ``metrics.csv`` row; a non-finite one is divergence."""
        metrics = {f"train/{k}": float(v) for k, v in m.items()}
        metrics["train/explained_variance"] = explained_variance(batch["values"], batch["returns"])
        if not all(math.isfinite(v) for v in metrics.values()):
            bad = [k for k, v in metrics.items() if not math.isfinite(v)]
            raise TrainingDiverged(
                f"{self.algo} diverged at step {self.steps}: {', '.join(bad)} not finite"
            )
        now = time.perf_counter()
        busy = now - row.t_start - row.eval_seconds
        metrics["train/learning_rate"] = lr
        metrics["train/episodes"] = self._episodes_done
        metrics["time/steps_per_second"] = (
            (self.steps - row.steps_start) / busy if busy > 0 else 0.0
        )
        row.t_start, row.steps_start, row.eval_seconds = now, self.steps, 0.0
        if self._row_returns:
            metrics["train/episode_return"] = float(np.mean(self._row_returns))
            metrics["train/episode_length"] = float(np.mean(self._row_lengths))
            self._row_returns.clear()
            self._row_lengths.clear()
        if self._recent:
            metrics["train/episode_return_100"] = float(np.mean(self._recent))
        if run is not None:
            run.log(self.steps, **metrics)
        return metrics

    def evaluate(self, episodes: int = 10, seed: int = 0) -> EvalResult:
        """Greedy (mode) evaluation in a copy of the environment.

        An Atari agent plays whole games with raw scores and the Nature protocol's
        epsilon 0.05 (:data:`markovrl.deep.atari.EVAL_EPSILON`).
        """
        episodes, seed = evaluation_counts(episodes, seed)
        if self._eval_env is None:
            if self._atari is not None:
                self._eval_env = self._atari.make_eval()
            elif getattr(self.env, "spec", None) is not None:
                self._eval_env = copy_env(self.env)
        env = self._eval_env if self._eval_env is not None else self.env
        if self._atari is None:
            if env is not self.env:
                lockstep = self._lockstep_evaluation(env, episodes, seed)
                if lockstep is not None:
                    return lockstep
            return evaluate_policy_in_env(env, self.act, episodes=episodes, seed=seed)
        from markovrl.deep.atari import EVAL_EPSILON

        # the Nature protocol's epsilon: a mode that never presses FIRE would stall a game
        return evaluate_policy_in_env(
            env,
            self.act,
            episodes=episodes,
            seed=seed,
            epsilon=EVAL_EPSILON,
            rng=np.random.default_rng(seed),
        )

    def _lockstep_evaluation(self, env: Any, episodes: int, seed: int) -> EvalResult | None:
        """The same greedy evaluation with its episodes in lockstep, where the env and the
        policy allow it (:mod:`markovrl.deep.fast.evaluation`: a discrete MLP policy acting
        on the host), else None."""
        if not (self.discrete and self._acts_on_host()):
            return None
        from markovrl.deep.fast.evaluation import lockstep_evaluation

        host, encode, rms, start = self._host_net(), self._encode, self.obs_rms, self._action_start

        def rows(obs: np.ndarray) -> np.ndarray:
            x = encode(obs)
            return host.mode_rows(x if rms is None else rms.normalize(x)) + start  # type: ignore[no-any-return]

        return lockstep_evaluation(env, rows, episodes=episodes, seed=seed)

    # -- checkpoints
    def _model_arrays(self) -> dict[str, np.ndarray]:
        """Parameters, optimiser state, JAX key and observation statistics as named arrays."""
        arrays: dict[str, Any] = flatten_tree(jax.device_get(self.params), "params")
        for i, leaf in enumerate(jax.tree_util.tree_leaves(self.opt_state)):
            arrays[f"opt/{i}"] = np.asarray(leaf)
        arrays["rng/key"] = np.asarray(self._key)
        if self.obs_rms is not None:
            arrays["obs_rms/mean"] = self.obs_rms.mean
            arrays["obs_rms/var"] = self.obs_rms.var
        return arrays

    def _policy_arrays(self) -> dict[str, np.ndarray]:
        """What acting needs: the parameters and the observation statistics."""
        arrays: dict[str, Any] = flatten_tree(jax.device_get(self.params), "params")
        if self.obs_rms is not None:
            arrays["obs_rms/mean"] = self.obs_rms.mean
            arrays["obs_rms/var"] = self.obs_rms.var
        return arrays

    def save_policy(self, directory: str | Path) -> Path:
        """Write what evaluating the policy needs: theta, the observation statistics, the
        settings and the counters (the engine's ``best/``); :meth:`load` reads it."""
        state = {**self._saved_state(), "policy_only": True}
        return save_checkpoint(directory, self._policy_arrays(), state)

    def _saved_state(self) -> dict[str, Any]:
        """What both kinds of checkpoint say: the algorithm, settings, counters and env id."""
        spec = getattr(self.env, "spec", None)
        return {
            "algo": self.algo,
            "config": config_to_dict(self.config),
            "steps": self.steps,
            "updates": self.updates,
            "episodes": self._episodes_done,
            "obs_rms_count": self.obs_rms.count if self.obs_rms is not None else None,
            "env_id": spec.id if spec is not None else None,
            "last_eval": self.last_eval,
        }

    def save(self, directory: str | Path) -> Path:
        """Write a checkpoint (safetensors + JSON, atomic) that :meth:`load` resumes exactly.

        It holds the parameters, the optimiser state, the JAX key, the acting generator,
        the observation statistics, the counters (the step count is the schedules'
        progress), the last 100 episode returns and, once training has started, the
        episodes under way in each environment: how each began (its reset seed, or its env's generator state
        before an autoreset) and the actions taken since. :meth:`load` followed by
        ``learn`` rebuilds those episodes by replaying the actions and goes on from there,
        so on one machine (CPU, same versions) N steps, save, load and N more steps give
        bit for bit the weights of 2N steps in one go, when the linear schedules' horizon
        (``schedule_steps``, else the learn target) is the same and the env's randomness
        is all in its ``np_random``. Saves happen between rollouts (``learn`` returns and stops there).
        """
        arrays: dict[str, Any] = self._model_arrays()
        episodes = None
        if self._collector is not None:
            episodes = self._collector.episode_state()
        elif self._restore is not None:  # loaded, not yet trained: keep what was loaded
            episodes = self._restore
        starts: list[dict[str, Any]] | None = None
        if episodes is not None:
            starts, env_arrays = episodes
            arrays.update(env_arrays)
        state = {
            **self._saved_state(),
            "envs": starts,
            "recent_returns": list(self._recent),
            "row_returns": list(self._row_returns),
            "row_lengths": list(self._row_lengths),
            "act_rng": self._act_rng.bit_generator.state,
        }
        return save_checkpoint(directory, arrays, state)

    @classmethod
    def load(cls, directory: str | Path, env: Any = None) -> Any:
        """Rebuild an agent from :meth:`save`'s directory (``env`` defaults to the saved id).

        The saved episodes under way are rebuilt, by replaying their actions, when the
        agent next trains; a checkpoint without them (saved before training began) starts
        new episodes, seeded by the step count.
        """
        from markovrl.api import env_of, read_checkpoint_of

        directory, env, arrays, state = read_checkpoint_of(directory, env, cls.algo)
        policy_only = state.get("policy_only") is True
        check_state(state, _POLICY_SCHEMA if policy_only else _STATE_SCHEMA, directory)
        cfg: Any = config_in(state, cls.Config, directory)
        agent: Any = cls(env_of(state, env, directory), cfg)  # type: ignore[call-arg]
        # every array as this agent's own, exactly: nothing is reshaped or cast
        check_arrays(
            arrays, agent._policy_arrays() if policy_only else agent._model_arrays(), directory
        )
        _restore_policy(agent, arrays, state)
        if policy_only:
            return agent
        treedef: Any = jax.tree_util.tree_structure(agent.opt_state)
        agent.opt_state = jax.tree_util.tree_unflatten(
            treedef, [jnp.asarray(arrays[f"opt/{i}"]) for i in range(treedef.num_leaves)]
        )
        agent._key = jnp.asarray(arrays["rng/key"])
        if state.get("act_rng") is not None:
            restore_rng(agent._act_rng, state["act_rng"], "act_rng", directory)
        agent._recent = [float(x) for x in state.get("recent_returns", [])]
        agent._row_returns = [float(x) for x in state.get("row_returns", [])]
        agent._row_lengths = [int(x) for x in state.get("row_lengths", [])]
        if state.get("envs"):
            starts = list(state["envs"])
            names = [f"env/{i}/actions" for i in range(len(starts))]
            names += ["env/obs", "env/episode_return", "env/episode_length"]
            missing = [k for k in names if k not in arrays]
            if missing:
                raise CheckpointError(f"{directory} is missing {', '.join(missing)}")
            agent._restore = (starts, {k: arrays[k] for k in names})
        return agent
