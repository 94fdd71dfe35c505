"""The exact, steppable model of an environment, for compiled tabular learning (text 1.3, 4).

A compiled learner runs whole episodes inside numba, so it needs the environment's
dynamics as flat arrays and the environment's own rule for turning its random numbers
into next states. :func:`steppable_model` finds both:

- markovrl's grids (``env.unwrapped.dynamics``): a row with one entry draws nothing; a
  row with several draws one ``rng.random()`` scaled by the row total and inverted
  through the running sum (the first entry whose running sum exceeds it, clamped to the
  last), as :meth:`markovrl.mdp.TabularMDP.step` does; ``reset`` puts the agent on the
  start state without a draw.
- Gymnasium's toy-text environments (FrozenLake, CliffWalking, and Taxi without the
  fickle passenger): every step and every reset draws one ``rng.random()`` and takes
  ``argmax(cumsum(p) > u)`` over the raw list ``env.unwrapped.P[s][a]`` (duplicates
  not merged), as ``gymnasium.envs.toy_text.utils.categorical_sample`` does.
- any other environment exposing ``env.unwrapped.mdp`` (a :class:`TabularMDP`) and
  declaring ``steps_like_mdp = True``.

Anything else, or any wrapper beyond Gymnasium's bookkeeping ones (time limit, order
enforcing, the passive checker), has no steppable model and takes the generic path.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from markovrl.agent import time_limit_of
from markovrl.mdp import TabularMDP

__all__ = ["RULE_MDP", "RULE_TOY_TEXT", "SteppableModel", "steppable_model"]

RULE_MDP = 0
RULE_TOY_TEXT = 1

# Wrappers that neither change what the environment returns nor draw random numbers.
_NEUTRAL_WRAPPERS = ("TimeLimit", "OrderEnforcing", "PassiveEnvChecker", "EnvChecker")


@dataclass(frozen=True, eq=False)
class SteppableModel:
    """CSR arrays a compiled learner steps, plus the environment's sampling rules.

    Entry ``k`` of row ``s * A + a`` (``indptr[row] <= k < indptr[row + 1]``) leads to
    ``next_state[k]`` with reward ``reward[k]``; ``done[k]`` says whether that transition
    terminates; ``cum[k]`` is the running sum of the row's probabilities. ``rule`` is
    :data:`RULE_MDP` or :data:`RULE_TOY_TEXT`; ``deterministic`` says every row has one
    entry under :data:`RULE_MDP` (so a step draws nothing and entry ``s * A + a`` is the
    transition). Resets start at ``start`` when
    ``reset_draws`` is false, else draw ``argmax(init_cum > rng.random())``.
    """

    indptr: np.ndarray
    next_state: np.ndarray
    cum: np.ndarray
    reward: np.ndarray
    done: np.ndarray
    rule: int
    deterministic: bool  # every row one entry and RULE_MDP: no draw, entry row = s * A + a
    reset_draws: bool
    init_cum: np.ndarray
    start: int
    time_limit: int  # 0: none
    n_states: int
    n_actions: int
    source: str

    def kernel_arrays(self, time_limit: int) -> tuple[Any, ...]:
        """The model as :mod:`markovrl.tabular.kernels` takes it, episodes cut after
        ``time_limit`` steps (0: never)."""
        return (
            self.indptr, self.next_state, self.cum, self.reward, self.done, self.rule,
            self.deterministic, self.reset_draws, self.init_cum, self.start, int(time_limit),
        )  # fmt: skip


def _wrappers_neutral(env: Any) -> bool:
    e = env
    while hasattr(e, "env") and e is not getattr(e, "unwrapped", e):
        if type(e).__name__ not in _NEUTRAL_WRAPPERS:
            return False
        e = e.env
    return True


def _running_sum(probs: np.ndarray, indptr: np.ndarray) -> np.ndarray:
    cum = np.empty_like(probs)
    for row in range(indptr.size - 1):
        lo, hi = int(indptr[row]), int(indptr[row + 1])
        cum[lo:hi] = np.cumsum(probs[lo:hi])
    return cum


def _one_entry_rows(indptr: np.ndarray) -> bool:
    return bool(np.all(np.diff(indptr) == 1))


def _from_grid(u: Any, limit: int) -> SteppableModel:
    dyn = u.dynamics
    S, A = int(dyn.n_states), int(dyn.n_actions)
    nxt = np.ascontiguousarray(dyn.indices, dtype=np.int64)
    indptr = np.ascontiguousarray(dyn.indptr, dtype=np.int64)
    return SteppableModel(
        indptr=indptr,
        next_state=nxt,
        cum=np.ascontiguousarray(dyn.cumprobs, dtype=np.float64),
        reward=np.ascontiguousarray(dyn.rewards, dtype=np.float64),
        done=np.ascontiguousarray(np.asarray(dyn.terminal)[nxt], dtype=np.bool_),
        rule=RULE_MDP,
        deterministic=_one_entry_rows(indptr),
        reset_draws=False,
        init_cum=np.zeros(1),
        start=int(dyn.start_state),
        time_limit=limit,
        n_states=S,
        n_actions=A,
        source="dynamics",
    )


def _from_mdp(mdp: TabularMDP, start: int, limit: int) -> SteppableModel:
    P = mdp.P
    indptr = np.ascontiguousarray(P.indptr, dtype=np.int64)
    nxt = np.ascontiguousarray(P.indices, dtype=np.int64)
    return SteppableModel(
        indptr=indptr,
        next_state=nxt,
        cum=_running_sum(np.asarray(P.data, dtype=np.float64), indptr),
        reward=np.ascontiguousarray(mdp.transition_rewards, dtype=np.float64),
        done=np.ascontiguousarray(mdp.terminal[nxt], dtype=np.bool_),
        rule=RULE_MDP,
        deterministic=_one_entry_rows(indptr),
        reset_draws=False,
        init_cum=np.zeros(1),
        start=start,
        time_limit=limit,
        n_states=mdp.n_states,
        n_actions=mdp.n_actions,
        source="mdp",
    )


def _from_toy_text(u: Any, limit: int) -> SteppableModel:
    S = int(u.observation_space.n)
    A = int(u.action_space.n)
    lens = np.zeros(S * A, dtype=np.int64)
    nxt: list[int] = []
    probs: list[float] = []
    rews: list[float] = []
    done: list[bool] = []
    for s in range(S):
        for a in range(A):
            trans = u.P[s][a]
            lens[s * A + a] = len(trans)
            for p, s2, r, d in trans:
                probs.append(float(p))
                nxt.append(int(s2))
                rews.append(float(r))
                done.append(bool(d))
    indptr = np.zeros(S * A + 1, dtype=np.int64)
    np.cumsum(lens, out=indptr[1:])
    p_arr = np.asarray(probs, dtype=np.float64)
    return SteppableModel(
        indptr=indptr,
        next_state=np.asarray(nxt, dtype=np.int64),
        cum=_running_sum(p_arr, indptr),
        reward=np.asarray(rews, dtype=np.float64),
        done=np.asarray(done, dtype=np.bool_),
        rule=RULE_TOY_TEXT,
        deterministic=False,  # categorical_sample draws even for a one-entry row
        reset_draws=True,
        init_cum=np.cumsum(np.asarray(u.initial_state_distrib, dtype=np.float64)),
        start=0,
        time_limit=limit,
        n_states=S,
        n_actions=A,
        source="toy-text",
    )


def steppable_model(env: Any) -> tuple[SteppableModel | None, str]:
    """The steppable model of ``env``, or ``None`` and the reason there is none."""
    u = getattr(env, "unwrapped", env)
    if not _wrappers_neutral(env):
        return None, "a wrapper around the environment may change what it returns"
    limit = time_limit_of(env)
    dyn = getattr(u, "dynamics", None)
    if dyn is not None and all(
        hasattr(dyn, k) for k in ("indptr", "indices", "cumprobs", "rewards", "terminal")
    ):
        if getattr(u, "obs_mode", "index") != "index":
            return None, "observations are not state indices"
        return _from_grid(u, limit), ""
    name = type(u).__name__
    if name in ("FrozenLakeEnv", "CliffWalkingEnv", "TaxiEnv") and isinstance(
        getattr(u, "P", None), dict
    ):
        if name == "TaxiEnv" and getattr(u, "fickle_passenger", False):
            return None, "Taxi's fickle passenger draws random numbers outside its model"
        return _from_toy_text(u, limit), ""
    mdp = getattr(u, "mdp", None)
    if isinstance(mdp, TabularMDP) and getattr(u, "steps_like_mdp", False):
        start = int(np.argmax(mdp.initial))
        if mdp.initial[start] != 1.0:
            return None, "its start state is random and its reset rule is unknown"
        return _from_mdp(mdp, start, limit), ""
    return None, f"{name} exposes no exact model markovrl knows how to step"


def exact_mdp(env: Any, gamma: float) -> TabularMDP | None:
    """The environment's exact MDP at discount ``gamma`` (``None`` when it has none)."""
    u = getattr(env, "unwrapped", env)
    model = getattr(u, "model", None)
    if callable(model) and getattr(u, "dynamics", None) is not None:
        m = model(gamma)
        if isinstance(m, TabularMDP):
            return m
    try:
        return TabularMDP.from_gymnasium(env, gamma=gamma)
    except (TypeError, ValueError):
        return None
