"""The tabular learner: a Q-table, epsilon-greedy acting, and the text's algorithm flow (4.1-4.3).

:class:`TabularLearner` carries what every model-free tabular control method shares:
the Q-table ``Q(s, a)`` (an ``(S, A)`` array, zeros by default, kept across episodes),
the epsilon-greedy behaviour policy of 4.1 with its schedule, the learning rate (constant,
scheduled or ``1/N(s, a)``), policy extraction ``pi(s) = argmax_a Q(s, a)`` at any time,
the two ways of running episodes, and saving and loading.

Two paths, one result. When the environment's exact model is known
(:func:`markovrl.tabular.steppable.steppable_model`: markovrl's grids, FrozenLake,
CliffWalking, Taxi) the compiled path runs whole episodes in numba, stepping the model's
arrays with the environment's own generator; otherwise the generic path steps any
Gymnasium environment with Discrete spaces through ``env.step``. Both consume the
learner's generator and the environment's in the same order, so with the same seed they
give the same Q-table. The learner's generator and the environment's seed both come
from ``SeedSequence(config.seed)``; a checkpoint holds both generators' states.

``learn`` logs a row into the run's ``metrics.csv`` every ``log_every`` episodes of the
learner's life, and one more at the end of a run for the episodes since the last (unless
the budget ends before the config's ``horizon``, a run meant to be resumed, so that the
resumed run's rows are the unbroken run's); where a model exists, each row holds
``||Q - Q*||_inf`` and the greedy policy's exact value against the optimum
(``truth/q_error_inf``, ``truth/v_greedy_s0``).
"""

from __future__ import annotations

import dataclasses
import operator
import time
from collections.abc import Callable, Iterator
from itertools import chain
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from markovrl.agent import (
    Callback,
    EvalResult,
    Predictor,
    evaluate_policy_in_env,
    preset_settings,
    run_budget,
    time_limit_of,
)
from markovrl.checkpoint import (
    COUNTER,
    check_arrays,
    check_state,
    config_in,
    restore_rng,
    save_checkpoint,
)
from markovrl.envs.make import copy_env
from markovrl.errors import CheckpointError, ConfigError, EnvironmentMismatch, ValidationError
from markovrl.planning.truth import GroundTruth
from markovrl.policies import greedy, greedy_actions
from markovrl.tabular.config import TabularConfig
from markovrl.tabular.steppable import SteppableModel, exact_mdp, steppable_model

if TYPE_CHECKING:
    from markovrl.runs import Run

__all__ = ["TabularLearner", "Uniforms", "check_discrete_env", "epsilon_greedy_action"]

_BIG = 2**62
_KERNEL_EPISODES = 2**17
_CALL_SECONDS = 0.25  # the longest a call of episodes should run before a stop check


def _env_name(env: Any) -> str:
    spec = getattr(env, "spec", None)
    return str(getattr(spec, "id", None) or type(getattr(env, "unwrapped", env)).__name__)


def check_discrete_env(env: Any, algo: str) -> tuple[int, int]:
    """``(S, A)`` of an environment with Discrete observation and action spaces.

    Raises:
        EnvironmentMismatch: either space is not ``Discrete``; the message names the space
            and points to DQN for other observation spaces.
    """
    from gymnasium import spaces

    obs, act = env.observation_space, env.action_space
    if not isinstance(act, spaces.Discrete):
        raise EnvironmentMismatch(
            f"{algo} needs a Discrete action space; {_env_name(env)} has {act}"
        )
    if not isinstance(obs, spaces.Discrete):
        raise EnvironmentMismatch(
            f"{algo} needs a Discrete observation space (a table of states); {_env_name(env)} "
            f"has {obs}: use dqn (markovrl train dqn --env {_env_name(env)}) for such spaces"
        )
    if int(obs.start) != 0 or int(act.start) != 0:
        raise EnvironmentMismatch(
            f"{algo} needs Discrete spaces starting at 0; {_env_name(env)} has {obs}, {act}"
        )
    return int(obs.n), int(act.n)


def _check_config(cfg: Any, cls: type, name: str) -> Any:
    if not isinstance(cfg, cls):
        raise ConfigError(f"{name} needs a {cls.__name__}; got {type(cfg).__name__}")
    return cfg


def _write_rows(table: np.ndarray, rows: list[list[Any]]) -> None:
    """Copy Python-list rows back into ``table`` (flat, far faster than from nested lists)."""
    flat = np.fromiter(chain.from_iterable(rows), dtype=table.dtype, count=table.size)
    table[...] = flat.reshape(table.shape)


class Uniforms:
    """``rng.random()`` drawn in blocks and handed out one at a time, for the generic loops.

    ``next()`` returns the same numbers, in the same order, as successive ``rng.random()``
    calls would (numpy fills ``rng.random(n)`` with the same stream), at a fraction of a
    Python-level call's cost. :meth:`close` puts the generator back to the state one draw
    per number handed out leaves it in, so the learner's generator (and the parity with
    the compiled path) is exactly as if each number had been drawn alone.
    """

    def __init__(self, rng: np.random.Generator, block: int = 2048) -> None:
        self.rng = rng
        self.block = block
        self._state: Any = None
        self._it: Any = None
        self.next: Callable[[], float] = chain.from_iterable(self._blocks()).__next__

    def _blocks(self) -> Iterator[Iterator[float]]:
        bg = self.rng.bit_generator
        while True:
            self._state = bg.state
            self._it = iter(self.rng.random(self.block).tolist())
            yield self._it

    def close(self) -> None:
        """Rewind the generator to just after the numbers handed out."""
        if self._state is None:
            return
        used = self.block - operator.length_hint(self._it)
        self.rng.bit_generator.state = self._state
        if used:
            self.rng.random(used)
        self._state = None
        self.next = _closed


def _joined(chunks: list[np.ndarray]) -> np.ndarray:
    """The chunks' episodes as one array (an empty float array when there are none)."""
    return np.concatenate(chunks) if chunks else np.zeros(0)


def _closed() -> float:
    raise RuntimeError("the uniform stream of a finished run of generic episodes was used")


def epsilon_greedy_action(
    row: list[float], epsilon: float, draw: Callable[[], float], tie_random: bool
) -> int:
    """Epsilon-greedy (text 4.1) on one row of action values, drawing from ``draw``.

    One ``u = draw()``; below ``epsilon`` the action is ``int(draw() * A)``, else the
    greedy one, and with ``tie_random`` a tie among ``k > 1`` maxima is broken by
    ``j = int(draw() * k)``, the ``j``-th maximum (else the first). The compiled kernels
    of :mod:`markovrl.tabular.kernels` draw exactly the same way.
    """
    if draw() < epsilon:
        return int(draw() * len(row))
    m = max(row)
    if tie_random and (k := row.count(m)) > 1:
        j = int(draw() * k)
        if k == len(row):  # every action ties
            return j
        a = row.index(m)
        while j:
            a = row.index(m, a + 1)
            j -= 1
        return a
    return row.index(m)


class TabularLearner(Predictor):
    """Base of the tabular control methods; see the module docstring.

    Args:
        env: a Gymnasium environment (or its id) with Discrete observation and action spaces.
        config: the learner's :class:`TabularConfig` (default settings when ``None``).

    Attributes:
        q: the Q-table, ``(S, A)``.
        episodes_done, steps_done: counters over every ``learn`` call.
        backend: ``"compiled"`` or ``"generic"``, the path ``learn`` takes.
    """

    Config: ClassVar[type] = TabularConfig
    name: ClassVar[str] = "tabular"
    method: ClassVar[int] = 0
    on_eval: Callable[[int, EvalResult], None] | None = None  # markovrl.engine's best/

    def __init__(
        self, env: Any = None, config: Any = None, *, preset: str | None = None, **settings: Any
    ) -> None:
        env, config = preset_settings(type(self), self.name, env, config, preset, settings)
        if isinstance(env, str):
            from markovrl.envs.make import make_env

            env = make_env(env)
        cfg: Any = _check_config(
            self.Config() if config is None else config, self.Config, self.name
        )
        self.env = env
        self.config: Any = cfg
        self.n_states, self.n_actions = check_discrete_env(env, self.name)
        S, A = self.n_states, self.n_actions
        self.q = np.full((S, A), float(cfg.q_init))
        self.counts = np.zeros((S, A), dtype=np.int64)
        seeds = np.random.SeedSequence(int(cfg.seed)).spawn(2)
        self.rng = np.random.default_rng(seeds[0])
        self.env_seed = int(seeds[1].generate_state(1)[0])
        self.episodes_done = 0
        self.steps_done = 0
        self._env_seeded = False
        self._stop = False  # set by SIGINT/SIGTERM (markovrl.engine): stop between calls
        self._call_episodes = 16  # episodes per call of the loop, grown to _CALL_SECONDS
        # the episodes since the last metrics row, as the chunks' arrays (a list of Python
        # numbers would cost more to build than a compiled chunk takes to run)
        self._row_returns: list[np.ndarray] = []
        self._row_lengths: list[np.ndarray] = []
        self._row_t0, self._row_steps = time.perf_counter(), 0
        self._eps = cfg.epsilon_schedule_obj()
        self._alpha = cfg.alpha_schedule_obj()
        self._tie_random = cfg.tie_break == "random"
        self._gamma = float(cfg.gamma)
        self._truth: GroundTruth | None = None
        self._truth_failed = False
        self.model: SteppableModel | None
        self.model, why = steppable_model(env)
        if cfg.backend == "compiled" and self.model is None:
            raise ConfigError(f"backend='compiled' needs an exact model: {_env_name(env)}: {why}")
        self.backend = (
            "compiled" if (self.model is not None and cfg.backend != "generic") else "generic"
        )
        limits = [x for x in (time_limit_of(env), cfg.max_episode_steps) if x > 0]
        self.time_limit = min(limits) if limits else 0

    # ------------------------------------------------------------------ the policy
    def policy(self) -> np.ndarray:
        """The greedy policy ``pi(s) = argmax_a Q(s, a)`` as an ``(S, A)`` array (text 4.2)."""
        return greedy(self.q)

    def greedy_actions(self) -> np.ndarray:
        """``argmax_a Q(s, a)`` for every state (ties to the lowest index)."""
        return greedy_actions(self.q)

    def epsilon_at(self, episode: int) -> float:
        """The exploration rate of episode ``episode`` (0-based, over the learner's life)."""
        return float(self._eps(episode))

    def alpha_at(self, episode: int) -> float:
        """The scheduled learning rate of episode ``episode`` (``1/N`` is per pair instead)."""
        return float(self._alpha(episode))

    def _table_for_acting(self) -> np.ndarray:
        return self.q

    def select_action(self, s: int, epsilon: float) -> int:
        """Epsilon-greedy action in ``s`` (text 4.1), drawing from the learner's generator.

        One ``u = rng.random()``; below ``epsilon`` the action is ``int(rng.random() * A)``,
        else the greedy one, a tie among ``k`` maxima broken by ``int(rng.random() * k)``
        (with ``tie_break="random"``). The compiled path draws exactly the same way.
        """
        return epsilon_greedy_action(
            self._row_for_acting(s), epsilon, self.rng.random, self._tie_random
        )

    def _row_for_acting(self, s: int) -> list[float]:
        if self._acting is not None:
            return self._acting[s]
        return list(self._table_for_acting()[s].tolist())

    def _action_index(self, a: Any) -> int:
        """``a`` as a column of the table: an integer in ``0..n_actions-1`` (a negative one
        would silently index from the end)."""
        if isinstance(a, bool) or not isinstance(a, (int, np.integer)):
            raise ValidationError(
                f"action {a!r} is not an action of this table: actions are the integers "
                f"0..{self.n_actions - 1}"
            )
        if not 0 <= int(a) < self.n_actions:
            raise ValidationError(f"action {a!r} is not in 0..{self.n_actions - 1}")
        return int(a)

    def _state_index(self, obs: Any) -> int:
        """``obs`` as a row of the table: an integer (Python's, numpy's, or a 0-d integer
        array, as Gymnasium's ``Discrete`` holds them) in ``0..n_states-1``."""
        integral = isinstance(obs, (int, np.integer)) or (
            isinstance(obs, np.ndarray) and obs.shape == () and np.issubdtype(obs.dtype, np.integer)
        )
        if not integral:
            raise ValidationError(
                f"state {obs!r} is not a state of this table: states are the integers "
                f"0..{self.n_states - 1}"
            )
        s = int(obs)
        if not 0 <= s < self.n_states:
            raise ValidationError(f"state {obs!r} is not in 0..{self.n_states - 1}")
        return s

    def act(self, obs: Any, explore: bool = False) -> int:
        """The greedy action in state ``obs`` (epsilon-greedy with the current epsilon if ``explore``)."""
        s = self._state_index(obs)
        if explore:
            return self.select_action(s, self.epsilon_at(self.episodes_done))
        return int(np.argmax(self._table_for_acting()[s]))

    # ------------------------------------------------------------------ ground truth
    def ground_truth(self) -> GroundTruth | None:
        """``Q*`` and ``V*`` of the environment at this learner's gamma (``None`` without a model)."""
        if self._truth is None and not self._truth_failed:
            mdp = exact_mdp(self.env, self.config.gamma)
            if mdp is None or mdp.n_states != self.n_states or mdp.n_actions != self.n_actions:
                self._truth_failed = True
                return None
            try:
                self._truth = GroundTruth(mdp)
            except (ArithmeticError, ValueError, RuntimeError):
                self._truth_failed = True
        return self._truth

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
        """Train for ``episodes`` episodes or ``total_steps`` environment steps (whichever ends first).

        Returns a summary: episodes, steps, backend, seconds, updates per second, and with
        a model the last ``q_error_inf``, ``v_greedy_s0`` and ``v_star_s0``.

        Raises:
            ValidationError: no budget, or a non-positive one.
        """
        if total_steps is None and episodes is None:
            raise ValidationError("give a budget: total_steps or episodes")
        ep_budget = run_budget("episodes", episodes) if episodes is not None else _BIG
        step_budget = run_budget("total_steps", total_steps) if total_steps is not None else _BIG
        ep0, st0 = self.episodes_done, self.steps_done
        every = self._row_every(episodes, ep0 + ep_budget)
        truth = self.ground_truth() if (self.config.track_truth and run is not None) else None
        from markovrl.runs import progress

        t0 = time.perf_counter()
        last: dict[str, Any] = {}
        # the bar counts over the learner's life: a resumed run's starts where it stopped
        total = ep0 + ep_budget if episodes is not None else st0 + step_budget
        # steps per second over the interval since the last row, the row's own work (ground
        # truth, logging) included: the kernel alone runs far faster
        self._row_t0 = t0

        def counted() -> int:
            return self.episodes_done if episodes is not None else self.steps_done

        with progress(total, f"{self.name} ({self.backend})", enabled=show_progress) as bar:
            bar.update(counted())
            stop = False  # a callback's request
            while (
                self.episodes_done - ep0 < ep_budget
                and self.steps_done - st0 < step_budget
                and not self._stop
            ):
                ran = self._chunk_to_row(every, ep0 + ep_budget - self.episodes_done,
                                         step_budget - (self.steps_done - st0))  # fmt: skip
                ended = (
                    self.episodes_done - ep0 >= ep_budget or self.steps_done - st0 >= step_budget
                )
                row = self._rows_due(ran, every, ended and self._last_row_due(total, run), truth)
                if not row:
                    continue
                last.update(row)
                if run is not None:
                    run.log(self.steps_done, **row)
                stop = any([cb(self.steps_done, row) is False for cb in callbacks or []])  # all run
                bar.update(
                    counted(), f"return {last.get('train/episode_return', float('nan')):.2f}"
                )
                if stop:
                    break
            if stop and self._row_returns and not self._stop and self._last_row_due(total, run):
                row = self._train_row(truth)  # a callback ended the run after an eval-only row
                last.update(row)
                if run is not None:
                    run.log(self.steps_done, **row)
            bar.update(counted())
        return self._learn_summary(ep0, st0, time.perf_counter() - t0, last)

    def _row_every(self, episodes: int | None, end: int) -> int:
        """The episodes between two metrics rows. Rows fall on a grid of episode counts over
        the learner's life, so a resumed run logs exactly the rows an unbroken one does (the
        episodes since the last row are kept in the checkpoint)."""
        cfg = self.config
        if cfg.log_every > 0:
            return int(cfg.log_every)
        if episodes is not None:
            return max(1, (cfg.horizon or end) // 100)
        return 1000

    def _chunk_to_row(self, every: int, episodes_left: int, steps_left: int) -> bool:
        """Run the episodes up to the next row or evaluation (within the budget); whether
        any episode ran. Their returns and lengths join those of the current row."""
        e, ev = self.episodes_done, self.config.eval_every
        to_row = every - e % every
        if ev > 0:
            to_row = min(to_row, ev - e % ev)
        # an episode takes at least one step; cap the per-call schedule arrays
        n = min(to_row, episodes_left, steps_left, 1_000_000)
        steps_before = self.steps_done
        rets, lens = self._run_chunk(n, steps_left)
        self._row_steps += self.steps_done - steps_before
        if len(rets):
            self._row_returns.append(np.asarray(rets, dtype=np.float64))
            self._row_lengths.append(np.asarray(lens, dtype=np.int64))
        return bool(len(rets))

    def _rows_due(
        self, ran: bool, every: int, last: bool, truth: GroundTruth | None
    ) -> dict[str, Any]:
        """The row due after a chunk: the training row on the grid (or the run's last,
        partial interval's, when ``last``) and the periodic evaluation when that is due."""
        e, ev = self.episodes_done, self.config.eval_every
        row: dict[str, Any] = {}
        if ran and (e % every == 0 or last):
            row = self._train_row(truth)
        if ran and ev > 0 and e % ev == 0:
            res = self._periodic_eval()
            row["eval/mean_return"] = res.mean_return
            row["eval/std_return"] = res.std_return
            if self.on_eval is not None:
                self.on_eval(self.steps_done, res)
        return row

    def _learn_summary(
        self, ep0: int, st0: int, seconds: float, last: dict[str, Any]
    ) -> dict[str, Any]:
        steps = self.steps_done - st0
        summary: dict[str, Any] = {
            "episodes": self.episodes_done - ep0,
            "steps": steps,
            "episodes_total": self.episodes_done,
            "steps_total": self.steps_done,
            "backend": self.backend,
            "learn_seconds": seconds,
            "updates_per_second": steps / seconds if seconds > 0 else float("nan"),
        }
        for k in ("truth/q_error_inf", "truth/v_greedy_s0", "truth/v_star_s0"):
            if k in last:
                summary[k.split("/")[1]] = last[k]
        if "train/episode_return" in last:
            summary["mean_return"] = last["train/episode_return"]
        return summary

    def _last_row_due(self, total: int, run: Run | None) -> bool:
        """Whether the end of a run at ``total`` (its budget, in the budget's unit) logs the
        last, partial interval's row (the caller checks that episodes are left unlogged).

        Every run that ends logs one (a stop request, SIGINT/SIGTERM, ends none), unless
        its budget ends before the config's ``horizon`` (a run meant to be resumed to it:
        its rows stay those of the unbroken run), and then only when it has no row yet.
        """
        horizon = int(self.config.horizon)
        return not horizon or total >= horizon or (run is not None and run.metrics.rows == 0)

    def _train_row(self, truth: GroundTruth | None) -> dict[str, Any]:
        """The metrics row of the episodes since the last one (which it then forgets)."""
        rets, lens = _joined(self._row_returns), _joined(self._row_lengths)
        now = time.perf_counter()
        secs, steps = now - self._row_t0, self._row_steps
        row: dict[str, Any] = {
            "train/episodes": self.episodes_done,
            "train/epsilon": self.epsilon_at(max(0, self.episodes_done - 1)),
            "train/episode_return": float(np.mean(rets)) if len(rets) else float("nan"),
            "train/episode_length": float(np.mean(lens)) if len(lens) else float("nan"),
            "train/mean_q": float(np.mean(self.q)),
            "time/steps_per_second": steps / secs if secs > 0 else float("nan"),
        }
        if truth is not None:
            row.update({f"truth/{k}": v for k, v in truth.measure(self.q).items()})
        self._row_returns, self._row_lengths = [], []
        self._row_t0, self._row_steps = now, 0
        return row

    def metric_columns(self) -> tuple[str, ...]:
        """The ``metrics.csv`` columns ``learn`` fills (names of :data:`markovrl.runs.VOCABULARY`)."""
        cols = [
            "train/episodes",
            "train/epsilon",
            "train/episode_return",
            "train/episode_length",
            "train/mean_q",
        ]
        if self.config.track_truth and self.ground_truth() is not None:
            cols += [
                "truth/q_error_inf",
                "truth/v_greedy_s0",
                "truth/v_star_s0",
                "truth/greedy_gap",
            ]
        if self.config.eval_every > 0:
            cols += ["eval/mean_return", "eval/std_return"]
        return (*cols, "time/steps_per_second")

    def _first_state(self) -> int:
        """Seed the environment on the very first episode (both paths do this in Python)."""
        if not self._env_seeded:
            obs, _ = self.env.reset(seed=self.env_seed)
            self._env_seeded = True
            return int(obs)
        return -1

    def _schedules(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        e0 = self.episodes_done
        if self._eps.kind == "constant":
            eps = np.full(n, float(self._eps.start))
        else:
            eps = np.array([self._eps(e0 + i) for i in range(n)], dtype=np.float64)
        if self._alpha.kind == "constant":
            alpha = np.full(n, float(self._alpha.start))
        else:
            alpha = np.array([self._alpha(e0 + i) for i in range(n)], dtype=np.float64)
        return eps, alpha

    def _run_chunk(self, n: int, max_steps: int) -> tuple[np.ndarray, np.ndarray]:
        """Up to ``n`` episodes within ``max_steps`` steps, in calls sized to last well under
        a second each (numba cannot be interrupted, and a Python loop checks nothing), so
        that a stop request (``self._stop``, set by SIGINT/SIGTERM) is honoured between two
        calls within about a second. The size of the calls does not change the results:
        every call goes on with the same generators, counters and tables."""
        compiled = self.backend == "compiled"
        rets_l: list[np.ndarray] = []
        lens_l: list[np.ndarray] = []
        done, st0 = 0, self.steps_done
        if not compiled:
            self._uniforms = Uniforms(self.rng)
            self._begin_generic()
        try:
            while done < n and self.steps_done - st0 < max_steps and not self._stop:
                k = min(n - done, self._call_episodes)
                left = max_steps - (self.steps_done - st0)
                t0 = time.perf_counter()
                if compiled:
                    rets, lens = self._compiled_chunk(k, left)
                else:
                    g_rets, g_lens = self._generic_chunk(k, left)
                    self.episodes_done += len(g_rets)
                    self.steps_done += int(sum(g_lens))
                    rets = np.asarray(g_rets, dtype=np.float64)
                    lens = np.asarray(g_lens, dtype=np.int64)
                self._size_calls(k, len(rets), time.perf_counter() - t0)
                rets_l.append(rets)
                lens_l.append(lens)
                done += len(rets)
                if len(rets) == 0:
                    break
        finally:
            if not compiled:
                self._end_generic()
                self._uniforms.close()
        if not rets_l:
            return np.zeros(0), np.zeros(0, dtype=np.int64)
        if len(rets_l) == 1:
            return rets_l[0], lens_l[0]
        return np.concatenate(rets_l), np.concatenate(lens_l)

    def _size_calls(self, k: int, ran: int, dt: float) -> None:
        """Size the next call from this one (``k`` episodes asked, ``ran`` run, ``dt``
        seconds): aim at half of ``_CALL_SECONDS``, growing at most 64-fold at a time (a
        first call of 16 episodes mostly measures the call's own cost, so doubling from it
        spends a short run's time in a dozen calls), halving when a call ran too long."""
        if dt > _CALL_SECONDS:
            self._call_episodes = max(1, self._call_episodes // 2)
        elif dt < _CALL_SECONDS / 4 and ran == k:
            grow = min(64.0, _CALL_SECONDS / 2 / max(dt, 1e-9))
            self._call_episodes = max(self._call_episodes, min(int(k * grow), _KERNEL_EPISODES))

    _rows: list[Any] | None = None  # the tables as list rows during generic episodes
    _crows: list[Any] | None = None  # their visit counts, likewise (empty unless 1/N)
    _acting: list[Any] | None = None  # the rows the behaviour policy reads, likewise

    def _tables_list(self) -> list[np.ndarray]:
        """The Q-table(s) a generic loop reads and writes as Python-list rows."""
        return [self.q]

    def _counts_list(self) -> list[np.ndarray]:
        """The visit counts ``N(s, a)`` beside each table of :meth:`_tables_list`."""
        return [self.counts]

    def _begin_generic(self) -> None:
        """Before a run of generic episodes: switch to Python-list rows (one list per state),
        which cost far less per step than indexing an ndarray."""
        self._rows = [t.tolist() for t in self._tables_list()]
        # N(s, a) changes only under alpha = 1/N; otherwise the loops leave it alone
        one_over_n = self.config.alpha_schedule == "1/N"
        self._crows = [c.tolist() if one_over_n else [] for c in self._counts_list()]
        self._acting = self._acting_rows()

    def _acting_rows(self) -> list[Any]:
        """The rows epsilon-greedy reads during generic episodes: the Q-table's own."""
        assert self._rows is not None
        return self._rows[0]  # type: ignore[no-any-return]

    def _end_generic(self) -> None:
        """After a run of generic episodes: write the rows back into the tables."""
        rows, crows = self._rows, self._crows
        self._rows = self._crows = self._acting = None
        if rows is not None:
            for t, r in zip(self._tables_list(), rows, strict=True):
                _write_rows(t, r)
        if crows is not None:
            for c, r in zip(self._counts_list(), crows, strict=True):
                if r:
                    _write_rows(c, r)

    def _episode_start(self) -> int:
        """The first state of a generic episode: the very first one seeds the environment."""
        if not self._env_seeded:
            obs, _ = self.env.reset(seed=self.env_seed)
            self._env_seeded = True
        else:
            obs, _ = self.env.reset()
        return int(obs)

    def _generic_chunk(self, n: int, max_steps: int) -> tuple[list[float], list[int]]:
        """Up to ``n`` episodes through ``env.step`` within ``max_steps`` steps: their returns
        and lengths. Exploration draws come from ``self._uniforms.next`` (the learner's
        generator, in blocks) in exactly the order the compiled kernel draws them."""
        eps, alpha = (x.tolist() for x in self._schedules(n))
        rets: list[float] = []
        lens: list[int] = []
        left = max_steps
        episode = self._generic_episode
        for e in range(n):
            if left <= 0:
                break
            stop = min(self.time_limit, left) if self.time_limit > 0 else left
            ret, t = episode(eps[e], alpha[e], stop)
            rets.append(float(ret))
            lens.append(t)
            left -= t
        return rets, lens

    def _generic_episode(self, epsilon: float, alpha: float, stop: int) -> tuple[float, int]:
        """One episode through ``env.step`` on the list rows, cut after ``stop`` steps at
        the latest (the time limit or the budget): its return and length."""
        raise NotImplementedError  # pragma: no cover - abstract

    def _compiled_chunk(self, n: int, max_steps: int) -> tuple[np.ndarray, np.ndarray]:
        """Up to ``n`` episodes within ``max_steps`` steps in the compiled kernel."""
        raise NotImplementedError  # pragma: no cover - abstract

    def _kernel_args(self, n: int, max_steps: int) -> tuple[tuple[Any, ...], tuple[Any, ...]]:
        """The ``model`` and ``run`` tuples of :mod:`markovrl.tabular.kernels` for ``n`` episodes."""
        assert self.model is not None
        s0 = self._first_state()
        eps, alpha = self._schedules(n)
        run = (
            s0, self._gamma, eps, alpha, self.config.alpha_schedule == "1/N", self._tie_random,
            int(max_steps), self.rng, self.env.unwrapped.np_random,
            np.zeros(n), np.zeros(n, dtype=np.int64),
        )  # fmt: skip
        return self.model.kernel_arrays(self.time_limit), run

    def _kernel_done(
        self, run: tuple[Any, ...], episodes: int, steps: int
    ) -> tuple[np.ndarray, np.ndarray]:
        """Count a kernel call's episodes and steps; their returns and lengths."""
        self.episodes_done += int(episodes)
        self.steps_done += int(steps)
        rets, lens = run[-2:]
        return rets[:episodes], lens[:episodes]

    # ------------------------------------------------------------------ evaluation
    def _periodic_eval(self) -> EvalResult:
        """Greedy episodes on a separate copy of the env, so training's RNG streams are untouched."""
        if getattr(self, "_eval_env", None) is None:
            has_spec = getattr(self.env, "spec", None) is not None
            self._eval_env = copy_env(self.env) if has_spec else self.env
        return evaluate_policy_in_env(
            self._eval_env,
            self.act,
            episodes=self.config.periodic_eval_episodes,
            seed=1_000_000,
            max_episode_steps=self.time_limit or None,
        )

    def evaluate(self, episodes: int = 10, seed: int = 0) -> EvalResult:
        """Greedy episodes in the environment (mean, std and success rate of the return)."""
        return evaluate_policy_in_env(
            self.env,
            self.act,
            episodes=episodes,
            seed=seed,
            max_episode_steps=self.time_limit or None,
        )

    # ------------------------------------------------------------------ the Q-table
    @property
    def q(self) -> np.ndarray:
        """The Q-table ``Q(s, a)``: a row per state, a column per action (float64)."""
        return self._q

    @q.setter
    def q(self, value: Any) -> None:
        self._q = self._checked_table(value)

    def _checked_table(self, value: Any) -> np.ndarray:
        """``value`` as a float64 copy, refused unless it is this learner's shape
        (``n_states x n_actions``) and finite: a table the learner can bootstrap from.

        Raises:
            ValidationError: the shape or an entry is wrong (named).
        """
        try:
            table = np.array(value, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise ValidationError(f"a Q-table holds numbers: {exc}") from None
        want = (self.n_states, self.n_actions)
        if table.shape != want:
            raise ValidationError(
                f"a Q-table here has shape {want} ({want[0]} states x {want[1]} actions); "
                f"got {table.shape}"
            )
        bad = np.argwhere(~np.isfinite(table))
        if len(bad):
            s, a = (int(i) for i in bad[0])
            raise ValidationError(f"a Q-table holds finite numbers; Q({s}, {a}) is {table[s, a]}")
        return table

    # ------------------------------------------------------------------ persistence
    def _arrays(self) -> dict[str, np.ndarray]:
        return {"q": self.q, "counts": self.counts}

    def _set_arrays(self, arrays: dict[str, np.ndarray]) -> None:
        self.q = np.array(arrays["q"], dtype=np.float64)
        self.counts = np.array(arrays["counts"], dtype=np.int64)

    _STATE_SCHEMA: ClassVar[dict[str, Any]] = {
        "algo": str,
        "config": dict,
        "episodes_done": COUNTER,
        "steps_done": COUNTER,
        "env_seeded": bool,
        "rng": dict,
        "env_rng": (dict, type(None)),
        "row_returns": list,
        "row_lengths": list,
        "n_states": COUNTER,
        "n_actions": COUNTER,
    }

    def save(self, directory: str | Path) -> Path:
        """Write the Q-table(s), visit counts, counters, config and RNG states (safetensors + JSON).

        Both generators are saved, the learner's and the environment's ``np_random``
        (training stops between episodes, so nothing else of the environment is under
        way): :meth:`load` then goes on with exactly the streams an unbroken run uses.
        """
        env_rng = None
        if self._env_seeded:
            env_rng = self.env.unwrapped.np_random.bit_generator.state
        state = {
            "algo": self.name,
            "config": dataclasses.asdict(self.config),
            "episodes_done": self.episodes_done,
            "steps_done": self.steps_done,
            "env_seeded": self._env_seeded,
            "rng": self.rng.bit_generator.state,
            "env_rng": env_rng,
            "row_returns": _joined(self._row_returns).tolist(),
            "row_lengths": _joined(self._row_lengths).tolist(),
            "n_states": self.n_states,
            "n_actions": self.n_actions,
            "env_id": getattr(getattr(self.env, "spec", None), "id", None),
        }
        return save_checkpoint(directory, self._arrays(), state)

    @classmethod
    def load(cls, directory: str | Path, env: Any = None) -> TabularLearner:
        """Load a learner saved by :meth:`save`; it acts, and trains on, exactly as the saved one.

        Raises:
            CheckpointError: the checkpoint is of another learner, or a field or array is
                missing or of the wrong type, shape or dtype (the message names it).
        """
        from markovrl.api import env_of, read_checkpoint_of

        directory, env, arrays, state = read_checkpoint_of(directory, env, cls.name)
        env = env_of(state, env, directory)
        check_state(state, cls._STATE_SCHEMA, directory)
        cfg: Any = config_in(state, cls.Config, directory)
        agent = cls(env, cfg)
        if (agent.n_states, agent.n_actions) != (state["n_states"], state["n_actions"]):
            raise CheckpointError(
                f"{directory} was trained with {state['n_states']} states and "
                f"{state['n_actions']} actions; this environment has {agent.n_states} and "
                f"{agent.n_actions}"
            )
        check_arrays(arrays, agent._arrays(), directory)
        agent._set_arrays(arrays)
        agent.episodes_done = int(state["episodes_done"])
        agent.steps_done = int(state["steps_done"])
        restore_rng(agent.rng, state["rng"], "rng", directory)
        rets = np.asarray([float(x) for x in state["row_returns"]], dtype=np.float64)
        lens = np.asarray([int(x) for x in state["row_lengths"]], dtype=np.int64)
        agent._row_returns, agent._row_lengths = ([rets], [lens]) if len(rets) else ([], [])
        if state["env_seeded"] and state["env_rng"] is not None:
            # a fresh env object: reset it once, then give it the saved generator
            agent.env.reset(seed=0)
            restore_rng(agent.env.unwrapped.np_random, state["env_rng"], "env_rng", directory)
            agent._env_seeded = True
        return agent
