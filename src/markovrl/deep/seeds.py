"""Deep RL (text section 5: DQN, and the actor-critic methods A2C and PPO) for N independent
agents, trained as one batched program.

Each seed is an ordinary agent built from its own seed, as a lone run builds it: its own
networks (DQN's theta and theta-, an actor-critic's theta), optimiser state, replay memory
D or rollout, environment copies (each reset from its own seed) and RNG streams, so a seed
draws the same random numbers (initial key, exploration or action draws, minibatch
indices, environment seeds) alone and in a batch. The seeds' host work (acting, stepping
the environments, storing and sampling minibatches, GAE) runs in one thread per seed
(:func:`side_by_side`); their updates meet in :class:`UpdateBatch`, which stacks the seeds'
inputs (DQN's device tuple ``(theta, theta-, optimiser state, updates)`` and minibatches, an
actor-critic's theta, optimiser state, key and rollout batch) along a leading seed axis and
takes every seed's update in one compiled call of ``jax.vmap`` over the one-seed update
(:mod:`markovrl.deep.dqn_update`, :mod:`markovrl.deep.actor_critic_update`), equal to the
lone update up to float32 reassociation. On XLA:CPU a vmapped update of the presets' MLPs
has measured no faster than the seeds' own compiled updates called one after another
(``benchmarks/seeds_cartpole.py --updates``), so there ``update="auto"`` calls each seed's
own update at the meeting point instead (``"separate"``: bit for bit the lone run's
numbers), and vmaps on a GPU. A stop request (:meth:`UpdateBatch.request_stop`, which the
batched run engine calls on SIGINT/SIGTERM) stops every seed after the same update, so a
batch's checkpoints all hold the same step.
"""

from __future__ import annotations

import dataclasses
import threading
from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import Any, TypeVar

from markovrl.deep import actor_critic_update, dqn_update
from markovrl.errors import ConfigError

__all__ = [
    "UPDATE_MODES",
    "UpdateBatch",
    "batchable",
    "batched_call",
    "learn_together",
    "seed_agents",
    "side_by_side",
    "update_mode",
]

T = TypeVar("T")
Update = Callable[..., Any]


def _hooks(agent: Any) -> tuple[Callable[[Any], Update], Callable[[Any, Update], None]] | None:
    """How to take ``agent``'s one-seed update out and put another in; ``None``: no way."""
    from markovrl.deep.actor_critic import OnPolicyAgent
    from markovrl.deep.dqn import DQN

    if isinstance(agent, DQN):
        return dqn_update.train_phase, dqn_update.use_train_phase
    # the Nature CNN's PPO update loops in Python over jitted minibatch steps: no vmap
    if isinstance(agent, OnPolicyAgent) and agent.config.torso == "mlp":
        return actor_critic_update.train_step, actor_critic_update.use_train_step
    return None


def batchable(agent: Any) -> bool:
    """Whether ``agent`` has an update :class:`UpdateBatch` can batch (DQN; A2C, PPO on an MLP)."""
    return _hooks(agent) is not None


UPDATE_MODES = ("auto", "vmap", "separate")


def update_mode(mode: str) -> str:
    """``vmap`` or ``separate`` for ``mode`` (``auto``: separate on XLA:CPU, else vmap).

    Raises:
        ConfigError: ``mode`` is not one of :data:`UPDATE_MODES`.
    """
    if mode not in UPDATE_MODES:
        raise ConfigError(f"seed updates must be one of {', '.join(UPDATE_MODES)}; got {mode!r}")
    if mode != "auto":
        return mode
    import jax

    return "separate" if jax.default_backend() == "cpu" else "vmap"


def _separately(fn: Update) -> Callable[[tuple[tuple[Any, ...], ...]], tuple[Any, ...]]:
    """Each seed's own compiled update, dispatched one after another (bit for bit a lone run's)."""

    def call(members: tuple[tuple[Any, ...], ...]) -> tuple[Any, ...]:
        return tuple(fn(*args) for args in members)

    return call


def _vmapped(fn: Update) -> Callable[[tuple[tuple[Any, ...], ...]], tuple[Any, ...]]:
    """One compiled call: stack N seeds' arguments, ``vmap(fn)`` over the seed axis, unstack."""
    import jax
    import jax.numpy as jnp

    over_seeds = jax.vmap(fn)

    def stack(*xs: Any) -> Any:
        return jnp.stack(xs)

    @jax.jit
    def call(members: tuple[tuple[Any, ...], ...]) -> tuple[Any, ...]:
        args = [jax.tree.map(stack, *column) for column in zip(*members, strict=True)]
        out = over_seeds(*args)
        return tuple(
            jax.tree.map(lambda x, i=i: x[i], out)  # type: ignore[misc]
            for i in range(len(members))
        )

    return call


def batched_call(
    fn: Update, update: str = "auto"
) -> Callable[[tuple[tuple[Any, ...], ...]], tuple[Any, ...]]:
    """``members -> results``: ``fn`` on each member's arguments, as ``update`` says
    (one ``vmap``-ed call, or ``fn`` on each in turn; see :func:`update_mode`)."""
    return _vmapped(fn) if update_mode(update) == "vmap" else _separately(fn)


class UpdateBatch:
    """The meeting point of N agents' updates: one ``vmap``-ed call for all of them.

    Each agent's one-seed update is replaced by a member function that hands in the
    seed's arguments and waits; once every member still learning has handed its update
    in, the last to arrive runs them all as one call and each gets its own result back. A
    member that stops learning :meth:`leave` s, so the others never wait for it. Agents
    must be of one class and share one network and update rule (one seed's config apart).
    ``update`` says how the met updates run (:func:`update_mode`): one ``vmap``-ed call,
    or each seed's own update (``separate``).

    Raises:
        ConfigError: no agents, an agent that cannot be batched, agents whose updates
            differ, or an unknown ``update``.
    """

    def __init__(self, agents: Sequence[Any], update: str = "auto") -> None:
        self.mode = update_mode(update)
        if not agents:
            raise ConfigError("a batch of seeds needs at least one agent")
        hooks = _hooks(agents[0])
        if hooks is None:
            raise ConfigError(
                f"{type(agents[0]).__name__} has no batched update; DQN, A2C and PPO on an MLP have"
            )
        take, put = hooks
        fn = take(agents[0])
        if any(type(a) is not type(agents[0]) or take(a) is not fn for a in agents):
            raise ConfigError("the seeds of a batch must share one network and update rule")
        self.agents = list(agents)
        self._call = batched_call(fn, self.mode)
        self._cond = threading.Condition()
        self._active = set(range(len(agents)))
        self._queue: dict[int, tuple[Any, ...]] = {}
        self._results: dict[int, tuple[bool, Any]] = {}
        self.stop_requested = False
        self.phases = 0  # batched calls made
        for i, a in enumerate(agents):
            put(a, self._member(i))

    def _member(self, i: int) -> Update:
        def update(*args: Any) -> Any:
            return self._submit(i, args)

        return update

    def _submit(self, i: int, args: tuple[Any, ...]) -> Any:
        with self._cond:
            self._queue[i] = args
            self._run_when_complete()
            while i not in self._results:
                self._cond.wait()
            ok, value = self._results.pop(i)
        if not ok:
            raise value
        return value

    def _run_when_complete(self) -> None:
        """(Lock held.) Run the queued updates once every active member has handed one in."""
        if not self._queue or set(self._queue) != self._active:
            return
        members = sorted(self._queue)
        queued, self._queue = self._queue, {}
        try:
            outs = self._call(tuple(queued[m] for m in members))
            for m, out in zip(members, outs, strict=True):
                self._results[m] = (True, out)
        except Exception as exc:  # every waiting member raises the batch's error
            for m in members:
                self._results[m] = (False, exc)
        self.phases += 1
        if self.stop_requested:  # every seed stops after this same update
            for m in members:
                self.agents[m]._stop = True
        self._cond.notify_all()

    def leave(self, i: int) -> None:
        """Member ``i`` takes no more updates (its learning ended or failed)."""
        with self._cond:
            self._active.discard(i)
            self._run_when_complete()
            self._cond.notify_all()

    def request_stop(self) -> None:
        """Stop every seed after the next batched update (at once if none has run yet)."""
        with self._cond:
            self.stop_requested = True
            if self.phases == 0:
                for a in self.agents:
                    a._stop = True


def side_by_side(batch: UpdateBatch, works: Sequence[Callable[[], T]]) -> list[T]:
    """Run ``works[i]`` (member ``i``'s whole job) in one thread each; their results in order.

    The calling thread only waits (in short slices, so that signal handlers installed in
    it run). A work that raises leaves the batch, the others go on to their end, and the
    first error is raised once all have ended.
    """
    if len(works) != len(batch.agents):
        raise ConfigError(f"{len(works)} jobs for a batch of {len(batch.agents)} seeds")
    results: list[Any] = [None] * len(works)
    errors: list[BaseException | None] = [None] * len(works)

    def target(i: int) -> None:
        try:
            results[i] = works[i]()
        except BaseException as exc:
            errors[i] = exc
        finally:
            batch.leave(i)

    threads = [
        threading.Thread(target=target, args=(i,), name=f"seed-{i}", daemon=True)
        for i in range(len(works))
    ]
    for t in threads:
        t.start()
    for t in threads:
        while t.is_alive():
            t.join(0.1)
    for e in errors:
        if e is not None:
            raise e
    return results


def seed_agents(
    agent_cls: Any,
    env_id: str,
    config: Any,
    seeds: Iterable[int],
    env_kwargs: Mapping[str, Any] | None = None,
) -> list[Any]:
    """One ``agent_cls`` per seed, each built as a lone run with that seed builds it."""
    from markovrl.envs.make import make_env

    return [
        agent_cls(
            make_env(env_id, **dict(env_kwargs or {})), dataclasses.replace(config, seed=int(s))
        )
        for s in seeds
    ]


def learn_together(
    agents: Sequence[Any], total_steps: int, update: str = "auto"
) -> list[dict[str, Any]]:
    """``agent.learn(total_steps)`` for every agent, their updates met (see :class:`UpdateBatch`)."""
    batch = UpdateBatch(agents, update)

    def job(agent: Any) -> Callable[[], dict[str, Any]]:
        return lambda: agent.learn(total_steps)  # type: ignore[no-any-return]

    return side_by_side(batch, [job(a) for a in agents])
