"""Tests of markovrl.policies: greedy and epsilon-greedy policies (text 1.3, 4.1), schedules."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from markovrl.errors import InvalidPolicy, ValidationError
from markovrl.policies import (
    Schedule,
    deterministic,
    epsilon_greedy,
    greedy,
    greedy_actions,
    uniform,
)


def test_greedy_ties_go_to_the_lowest_action() -> None:
    q = np.array([[0.0, 1.0, 1.0, 0.5], [2.0, 2.0, 2.0, 2.0], [-1.0, -3.0, -2.0, -1.0]])
    assert greedy_actions(q).tolist() == [1, 0, 0]
    np.testing.assert_array_equal(greedy(q), deterministic([1, 0, 0], 4))


def test_greedy_uniform_ties_share_the_probability() -> None:
    q = np.array([[0.0, 1.0, 1.0, 0.5], [2.0, 2.0, 2.0, 2.0]])
    pi = greedy(q, ties="uniform")
    np.testing.assert_allclose(pi, [[0, 0.5, 0.5, 0], [0.25, 0.25, 0.25, 0.25]])
    # atol widens the tie
    np.testing.assert_allclose(
        greedy(np.array([[1.0, 0.95, 0.0]]), ties="uniform", atol=0.1), [[0.5, 0.5, 0]]
    )
    with pytest.raises(InvalidPolicy, match="ties must be 'first' or 'uniform'"):
        greedy(q, ties="random")  # type: ignore[arg-type]


@settings(max_examples=100, deadline=None)
@given(
    arrays(np.float64, st.tuples(st.integers(1, 6), st.integers(1, 6)), elements=st.floats(-5, 5)),
    st.floats(0.0, 1.0),
)
def test_epsilon_greedy_probabilities(q: np.ndarray, eps: float) -> None:
    pi = epsilon_greedy(q, eps)
    A = q.shape[1]
    np.testing.assert_allclose(pi.sum(axis=1), 1.0)
    best = greedy_actions(q)
    rows = np.arange(q.shape[0])
    # the greedy action: 1 - eps + eps/|A|; every other: eps/|A|
    np.testing.assert_allclose(pi[rows, best], 1 - eps + eps / A)
    others = np.ones_like(pi, dtype=bool)
    others[rows, best] = False
    np.testing.assert_allclose(pi[others], eps / A)
    # the greedy action is still the most likely one (or tied with all when eps = 1)
    assert np.all(pi[rows, best] >= pi.max(axis=1) - 1e-15)


def test_epsilon_greedy_text_numbers_and_checks() -> None:
    pi = epsilon_greedy(np.array([[0.0, 0.0, 0.0, 1.0]]), 0.1)
    np.testing.assert_allclose(pi, [[0.025, 0.025, 0.025, 0.925]])
    np.testing.assert_allclose(epsilon_greedy(np.zeros((2, 4)), 1.0), uniform(2, 4))
    with pytest.raises(InvalidPolicy, match=r"epsilon=1.5 is outside \[0, 1\]"):
        epsilon_greedy(np.zeros((1, 2)), 1.5)
    with pytest.raises(InvalidPolicy, match=r"Q must have shape \(S, A\)"):
        epsilon_greedy(np.zeros(3), 0.1)


def test_uniform_and_deterministic_checks() -> None:
    np.testing.assert_allclose(uniform(3, 5), np.full((3, 5), 0.2))
    with pytest.raises(InvalidPolicy, match="n_actions >= 1"):
        uniform(3, 0)
    with pytest.raises(InvalidPolicy, match=r"action 4 in state 1 is not in 0\.\.3"):
        deterministic([0, 4, 1], 4)
    assert deterministic([2, 0], 3).tolist() == [[0, 0, 1], [1, 0, 0]]


def test_schedules() -> None:
    assert Schedule("constant", 0.3)(10_000) == 0.3
    lin = Schedule("linear", 1.0, 0.05, duration=100)
    assert lin(0) == 1.0 and lin(100) == 0.05 and lin(10**6) == 0.05
    assert lin(50) == pytest.approx(0.525)
    assert lin(-5) == 1.0
    exp = Schedule("exponential", 1.0, 0.01, decay=0.9)
    assert exp(2) == pytest.approx(0.81)
    assert exp(10**4) == 0.01
    for s in (lin, exp, Schedule("constant", 0.5)):
        np.testing.assert_allclose(s.values(300), [s(t) for t in range(300)], atol=1e-12)


@pytest.mark.parametrize(
    ("kwargs", "needle"),
    [
        ({"kind": "cosine"}, "schedule kind 'cosine' is unknown"),
        ({"kind": "linear", "duration": 0}, "duration >= 1"),
        ({"kind": "exponential", "decay": 1.5}, r"decay must be in \(0, 1\]"),
    ],
)
def test_schedule_validation(kwargs: dict[str, object], needle: str) -> None:
    with pytest.raises(ValidationError, match=needle):
        Schedule(**kwargs)  # type: ignore[arg-type]
