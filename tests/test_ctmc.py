"""Tests of markovrl.ctmc: generators, P(t) = expm(Qt), stationary and jump chains."""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import pytest
import scipy.sparse as sp

from markovrl.ctmc import ContinuousTimeMarkovChain
from markovrl.errors import ChainFileError, InvalidTransitionMatrix, ValidationError


@pytest.mark.parametrize(
    ("Q", "needle"),
    [
        ([[-1, 1, 0]], "square"),
        ([[-1, 1], [-2, 2]], r"off-diagonal rates must be >= 0: row 2 \(state 1\), column 1 is -2"),
        ([[-1, 1], [2, -1]], r"must sum to 0: row 2 \(state 1\) sums to 1"),
        ([[-1, 1], [np.nan, 0]], "NaN or infinite"),
        ([["a"]], "numbers"),
    ],
)
def test_bad_generators_are_refused(Q: object, needle: str) -> None:
    with pytest.raises(InvalidTransitionMatrix, match=needle):
        ContinuousTimeMarkovChain(Q)


def test_two_state_transition_matrix_closed_form() -> None:
    a, b = 1.5, 0.5  # rates 0 -> 1 and 1 -> 0
    c = ContinuousTimeMarkovChain([[-a, a], [b, -b]])
    for t in (0.0, 0.3, 2.0, 50.0):
        e = np.exp(-(a + b) * t)
        expected = np.array([[b + a * e, a - a * e], [b - b * e, a + b * e]]) / (a + b)
        np.testing.assert_allclose(c.transition_matrix(t), expected, atol=1e-14)
    # Chapman-Kolmogorov: P(s + t) = P(s) P(t)
    np.testing.assert_allclose(
        c.transition_matrix(0.7), c.transition_matrix(0.3) @ c.transition_matrix(0.4), atol=1e-14
    )
    np.testing.assert_allclose(c.stationary_distribution(), [b / (a + b), a / (a + b)])
    with pytest.raises(ValidationError, match="t must be a finite time"):
        c.transition_matrix(-1)


def test_queue_stationary_is_geometric() -> None:
    # M/M/1/K: arrivals lam, service mu, capacity K: pi_k proportional to (lam / mu)^k
    lam, mu, K = 2.0, 3.0, 30
    Q = np.zeros((K + 1, K + 1))
    for k in range(K):
        Q[k, k + 1] = lam
        Q[k + 1, k] = mu
    np.fill_diagonal(Q, -Q.sum(axis=1))
    pi = ContinuousTimeMarkovChain(Q).stationary_distribution()
    rho = (lam / mu) ** np.arange(K + 1)
    np.testing.assert_allclose(pi, rho / rho.sum(), rtol=1e-12)
    np.testing.assert_allclose(pi @ Q, 0, atol=1e-14)
    # and P(t) tends to it
    np.testing.assert_allclose(
        ContinuousTimeMarkovChain(Q).transition_matrix(200)[0], pi, atol=1e-10
    )


def test_embedded_jump_chain_and_absorbing_states() -> None:
    Q = [[-3, 1, 2], [4, -4, 0], [0, 0, 0]]
    c = ContinuousTimeMarkovChain(Q, states=["a", "b", "dead"])
    J = c.embedded_chain()
    np.testing.assert_allclose(J.dense(), [[0, 1 / 3, 2 / 3], [1, 0, 0], [0, 0, 1]])
    assert J.absorbing_states == ("dead",)
    (pi,) = c.stationary_distributions()
    np.testing.assert_array_equal(pi, [0, 0, 1])
    assert [cl.states for cl in c.communicating_classes()] == [("a", "b"), ("dead",)]
    # QuantEcon's generator case: (4/7, 3/7)
    np.testing.assert_allclose(
        ContinuousTimeMarkovChain([[-3, 3], [4, -4]]).stationary_distribution(), [4 / 7, 3 / 7]
    )


def test_generator_from_json_and_csv(tmp_path: Path) -> None:
    (tmp_path / "q.json").write_text(json.dumps({"Q": [[-1, 1], [2, -2]], "states": ["on", "off"]}))
    c = ContinuousTimeMarkovChain.from_file(tmp_path / "q.json")
    assert c.states == ("on", "off")
    np.testing.assert_allclose(c.stationary_distribution(), [2 / 3, 1 / 3])
    (tmp_path / "q.csv").write_text("-1,1\n2,-1\n")
    with pytest.raises(ChainFileError, match=r"q.csv: every row of a generator Q must sum to 0"):
        ContinuousTimeMarkovChain.from_file(tmp_path / "q.csv")


def test_shipped_queue_example() -> None:
    path = Path(__file__).resolve().parents[1] / "examples" / "queue_generator_chain.json"
    pi = ContinuousTimeMarkovChain.from_file(path).stationary_distribution()
    rho = (2 / 3) ** np.arange(4)
    np.testing.assert_allclose(pi, rho / rho.sum(), rtol=1e-13)


def test_large_sparse_queue_stays_sparse() -> None:
    # M/M/1/K with K = 10^5 and load 0.9 given sparse: pi_k proportional to 0.9^k
    K, lam, mu = 100_000, 0.9, 1.0
    up, down = np.full(K, lam), np.full(K, mu)
    out = np.r_[up, 0.0] + np.r_[0.0, down]
    Q = sp.diags([-out, up, down], [0, 1, -1], format="csr")
    c = ContinuousTimeMarkovChain(Q)
    assert c.is_sparse and c.uniformized().is_sparse and c.embedded_chain().is_sparse
    pi = c.stationary_distribution()
    k = np.arange(K + 1)
    log_pi = k * np.log(lam / mu) + np.log(1 - lam / mu) - np.log1p(-((lam / mu) ** (K + 1)))
    seen = log_pi > np.log(1e-290)
    np.testing.assert_allclose(np.log(pi[seen]), log_pi[seen], atol=1e-9)
    with pytest.raises(ValidationError, match="use distribution_at"):
        c.transition_matrix(1.0)
    # a short time from the empty queue: at most a few customers, as the dense P(t) says
    small = ContinuousTimeMarkovChain(Q[:6, :6] - sp.diags([0, 0, 0, 0, 0, -lam]))
    np.testing.assert_allclose(
        small.distribution_at(0, 0.7), small.transition_matrix(0.7)[0], atol=1e-12
    )


def test_rates_beyond_the_float_range_apart_keep_the_chain_irreducible() -> None:
    # I + Q / lambda divides 1e-200 by 2e200: it underflowed to 0, and state 0, which the
    # chain leaves and returns to, was called transient. The jump chain divides each rate by
    # its own row's exit rate, so its pattern is Q's; pi_i ~ nu_i / q_i (true pi_0 = 1e-400)
    c = ContinuousTimeMarkovChain([[-1e200, 1e200], [1e-200, -1e-200]])
    (cls,) = c.communicating_classes()
    assert cls.recurrent and cls.indices == (0, 1) and cls.period == 1
    assert c.stationary_distribution().tolist() == [0.0, 1.0]
    # within the range the weighting is the exact ratio: pi_0 / pi_1 = 1e-150 / 1e150
    pi = ContinuousTimeMarkovChain([[-1e150, 1e150], [1e-150, -1e-150]]).stationary_distribution()
    assert pi[0] == pytest.approx(1e-300, rel=1e-12) and pi[1] == 1.0


@pytest.mark.parametrize("seed", range(5))
def test_pi_from_the_jump_chain_is_the_uniformised_chains(seed: int) -> None:
    rng = np.random.default_rng(seed)
    R = rng.random((6, 6)) * (rng.random((6, 6)) < 0.6) * 10.0 ** rng.integers(-3, 4, (6, 1))
    np.fill_diagonal(R, 0.0)
    R[np.arange(6), (np.arange(6) + 1) % 6] += 0.5  # a cycle: irreducible
    Q = R - np.diag(R.sum(axis=1))
    c = ContinuousTimeMarkovChain(Q)
    pi = c.stationary_distribution()
    np.testing.assert_allclose(pi, c.uniformized().stationary_distribution(), rtol=1e-9)
    np.testing.assert_allclose(pi @ Q, 0.0, atol=1e-12 * np.abs(Q).max())


def test_a_long_time_gives_the_long_run_rows_and_comes_at_once() -> None:
    # expm(Q t) turned into NaN at t = 1e100 (and overflowed beyond 1.8e308 / ||Q||), and
    # distribution_at took 43 s at t = 1e5: its Taylor steps grow with ||Q|| t
    c = ContinuousTimeMarkovChain([[-2, 2, 0], [3, -5, 2], [0, 3, -3]])
    pi = c.stationary_distribution()
    for t in (1e5, 1e100, 1.7e308):
        start = time.perf_counter()
        np.testing.assert_allclose(c.transition_matrix(t), np.vstack([pi] * 3), rtol=1e-12)
        np.testing.assert_allclose(c.distribution_at(1, t), pi, rtol=1e-12)
        assert time.perf_counter() - start < 2.0
    two = ContinuousTimeMarkovChain([[-1, 1], [2, -2]])  # closed form, e^(-3t) mixing
    for t in (3.0, 40.0):
        p01 = (1 - np.exp(-3 * t)) / 3
        np.testing.assert_allclose(two.transition_matrix(t)[0], [1 - p01, p01], rtol=1e-13)
