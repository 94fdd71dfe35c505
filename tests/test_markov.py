"""Tests of markovrl.markov: the text's chain (section 1.2), validation, walks and analysis."""

from __future__ import annotations

import json
import re
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest
import scipy.sparse as sp
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from markovrl.errors import IllConditioned, InvalidTransitionMatrix, ValidationError
from markovrl.gth import gth_solve, gth_solve_banded, gth_solve_reference, to_band
from markovrl.markov import MarkovChain, row_sum_tolerance

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
TEXT_P = [[1 / 4, 1 / 2, 1 / 4], [1 / 3, 0, 2 / 3], [1 / 4, 0, 1 / 2]]
CORRECTED_P = [[1 / 4, 1 / 2, 1 / 4], [1 / 3, 0, 2 / 3], [1 / 2, 0, 1 / 2]]


@pytest.fixture
def text_chain() -> MarkovChain:
    return MarkovChain(CORRECTED_P, states=[1, 2, 3])


# ----------------------------------------------------------------- the text's matrix
def test_text_matrix_is_refused_naming_row_3_and_its_sum() -> None:
    with pytest.raises(InvalidTransitionMatrix) as exc:
        MarkovChain(TEXT_P)
    assert "row 3 (state 2) sums to 0.75, not 1" in str(exc.value)
    assert "row 1" not in str(exc.value) and "row 2" not in str(exc.value)


def test_text_matrix_with_text_labels_names_row_once() -> None:
    with pytest.raises(InvalidTransitionMatrix, match=r"row 3 sums to 0\.75, not 1"):
        MarkovChain(TEXT_P, states=[1, 2, 3])


def test_labels_named_where_they_differ_from_position() -> None:
    with pytest.raises(InvalidTransitionMatrix, match=r"row 2 \(state rain\) sums to 0\.9, not 1"):
        MarkovChain([[0.5, 0.5], [0.3, 0.6]], states=["sun", "rain"])


def test_text_reading_of_p12_is_a_slip(text_chain: MarkovChain) -> None:
    # the text reads P(S1 = 2 | S0 = 1) as 1/3; its matrix (rows "from") gives 1/2
    assert text_chain.transition_probability(1, 2) == 0.5
    assert text_chain.transition_probability(2, 1) == pytest.approx(1 / 3)


def test_text_sequences_have_the_probabilities_the_matrix_implies(text_chain: MarkovChain) -> None:
    p1 = text_chain.sequence_probability([1, 2, 3, 3, 1])
    p2 = text_chain.sequence_probability([1, 1, 3, 1])
    assert p1 == pytest.approx(
        float(Fraction(1, 2) * Fraction(2, 3) * Fraction(1, 2) * Fraction(1, 2))
    )
    assert p1 == pytest.approx(1 / 12)
    assert p2 == pytest.approx(1 / 32)
    # a path through a zero entry (2 -> 2) is impossible
    assert text_chain.sequence_probability([1, 2, 2]) == 0.0
    # with an initial distribution, P(S0 = 1) multiplies in
    assert text_chain.sequence_probability([1, 2], initial=[0.5, 0.25, 0.25]) == pytest.approx(0.25)


def test_text_chain_stationary_is_exact(text_chain: MarkovChain) -> None:
    (pi,) = text_chain.stationary_distributions()
    np.testing.assert_allclose(pi, [6 / 16, 3 / 16, 7 / 16], atol=1e-12)
    assert text_chain.is_irreducible and text_chain.period == 1
    # the distribution after many steps converges to it (aperiodic, irreducible)
    np.testing.assert_allclose(text_chain.distribution_after(1, 60), pi, atol=1e-12)


# ----------------------------------------------------------------- validation
def test_float32_rows_normalised_by_numpy_pass() -> None:
    rng = np.random.default_rng(0)
    for n in (3, 100, 2000):
        x = rng.random((n, n)).astype(np.float32)
        P = x / x.sum(axis=1, keepdims=True)
        assert P.dtype == np.float32
        MarkovChain(P)  # no error
    assert row_sum_tolerance(np.float32, 2000) < 1e-4


@pytest.mark.parametrize(
    ("P", "needle"),
    [
        ([[0.5, 0.5, 0.0]], "square"),
        ([[np.nan, 1.0], [0.0, 1.0]], r"row 1 \(state 0\), column 1"),
        ([[1.5, -0.5], [0.0, 1.0]], "negative"),
        ([[1.0, 0.0], [0.0, np.inf]], "NaN or infinite"),
        ([["a", "b"], ["c", "d"]], "numbers"),
        ([[1 + 0j, 0], [0, 1]], "real numbers; got dtype complex128"),
    ],
)
def test_malformed_matrices_are_refused(P: object, needle: str) -> None:
    with pytest.raises(InvalidTransitionMatrix, match=needle):
        MarkovChain(P)


def test_label_count_and_distinctness_checked() -> None:
    with pytest.raises(InvalidTransitionMatrix, match="2 state labels for a 3x3"):
        MarkovChain(CORRECTED_P, states=[1, 2])
    with pytest.raises(InvalidTransitionMatrix, match="distinct"):
        MarkovChain(CORRECTED_P, states=[1, 1, 2])


@st.composite
def _stochastic_with_bad_rows(draw: st.DrawFn) -> tuple[np.ndarray, set[int]]:
    n = draw(st.integers(1, 8))
    w = draw(arrays(np.float64, (n, n), elements=st.floats(0.0, 10.0)))
    w[:, 0] += 1e-3  # no all-zero rows
    P = w / w.sum(axis=1, keepdims=True)
    bad = draw(st.sets(st.integers(0, n - 1), max_size=n))
    for i in bad:
        factor = draw(st.sampled_from([0.5, 0.75, 0.99, 1.01, 1.5, 2.0]))
        P[i] *= factor
    return P, bad


@settings(max_examples=60, deadline=None)
@given(_stochastic_with_bad_rows(), st.booleans())
def test_exactly_the_bad_rows_are_named(case: tuple[np.ndarray, set[int]], sparse: bool) -> None:
    P, bad = case
    n = P.shape[0]
    arg = sp.csr_matrix(P) if sparse else P
    if not bad:
        chain = MarkovChain(arg)
        assert chain.n_states == n
        return
    with pytest.raises(InvalidTransitionMatrix) as exc:
        MarkovChain(arg)
    msg = str(exc.value)
    named = {int(k) - 1 for k in re.findall(r"row (\d+) ", msg)}
    assert named == set(list(sorted(bad))[:10])
    for i in sorted(bad)[:10]:
        assert f"sums to {P[i].sum():.6g}, not 1" in msg


# ----------------------------------------------------------------- random walks
def test_same_seed_same_walk(text_chain: MarkovChain) -> None:
    a = text_chain.sample(1, 50, np.random.default_rng(7))
    b = text_chain.sample(1, 50, np.random.default_rng(7))
    assert a == b and len(a) == 51 and a[0] == 1
    many = text_chain.sample_many(1, 50, 4, np.random.default_rng(7))
    assert many.shape == (4, 51)
    assert many[0].tolist() == a  # the first of many is the single walk
    assert not np.array_equal(many, text_chain.sample_many(1, 50, 4, np.random.default_rng(8)))
    # every sampled transition is possible under P
    for walk in many:
        assert text_chain.sequence_probability(list(walk)) > 0


def test_sampled_transition_frequencies_match_P() -> None:
    rng = np.random.default_rng(0)
    P = np.array(
        [[0.1, 0.6, 0.3, 0.0], [0.25, 0.25, 0.25, 0.25], [0.0, 0.0, 0.5, 0.5], [0.7, 0.0, 0.0, 0.3]]
    )
    for arg in (P, sp.csr_matrix(P)):
        chain = MarkovChain(arg)
        walks = chain.sample_many(0, 200, 500, np.random.default_rng(42))
        counts = np.zeros((4, 4))
        np.add.at(counts, (walks[:, :-1].ravel(), walks[:, 1:].ravel()), 1)
        for i in range(4):
            support = P[i] > 0
            assert counts[i, ~support].sum() == 0
            n_i = counts[i].sum()
            expected = n_i * P[i, support]
            chi2 = float(((counts[i, support] - expected) ** 2 / expected).sum())
            # chi-square with <= 3 degrees of freedom: P(chi2 > 21.1) < 1e-4
            assert chi2 < 21.1, (i, chi2)
    del rng


def test_unknown_start_is_named(text_chain: MarkovChain) -> None:
    with pytest.raises(ValidationError, match="'7' is not a state"):
        text_chain.sample("7", 3, np.random.default_rng(0))
    assert text_chain.sample("2", 0, np.random.default_rng(0)) == [2]  # text labels match


# ----------------------------------------------------------------- n steps
def test_n_step_is_matrix_power_and_chapman_kolmogorov(text_chain: MarkovChain) -> None:
    P = np.asarray(CORRECTED_P)
    np.testing.assert_allclose(text_chain.n_step(3), P @ P @ P)
    np.testing.assert_allclose(text_chain.n_step(0), np.eye(3))
    sparse = MarkovChain(sp.csr_matrix(P))
    np.testing.assert_allclose(sparse.n_step(5).toarray(), np.linalg.matrix_power(P, 5))
    p0 = np.array([0.2, 0.3, 0.5])
    np.testing.assert_allclose(
        text_chain.distribution_after(p0, 4), p0 @ np.linalg.matrix_power(P, 4)
    )
    with pytest.raises(ValidationError, match="sum to 1"):
        text_chain.distribution_after([0.5, 0.5, 0.5], 1)


# ----------------------------------------------------------------- stationary
@st.composite
def _random_chain(draw: st.DrawFn) -> np.ndarray:
    n = draw(st.integers(1, 9))
    mask = draw(arrays(np.bool_, (n, n)))
    w = draw(arrays(np.float64, (n, n), elements=st.floats(0.01, 1.0)))
    w = np.where(mask, w, 0.0)
    empty = w.sum(axis=1) == 0
    w[empty, np.flatnonzero(empty) % n] = 1.0  # an all-zero row becomes a self-loop
    return w / w.sum(axis=1, keepdims=True)


@settings(max_examples=80, deadline=None)
@given(_random_chain())
def test_every_stationary_distribution_is_invariant_and_on_its_class(P: np.ndarray) -> None:
    chain = MarkovChain(P)
    classes = [c for c in chain.communicating_classes() if c.recurrent]
    dists = chain.stationary_distributions()
    assert len(dists) == len(classes) >= 1
    for c, pi in zip(classes, dists, strict=True):
        np.testing.assert_allclose(pi @ P, pi, atol=1e-10)
        assert pi.sum() == pytest.approx(1.0) and pi.min() >= 0
        outside = np.setdiff1d(np.arange(P.shape[0]), c.indices)
        assert np.all(pi[outside] == 0)
        assert np.all(pi[list(c.indices)] > 0)
    # classes partition the states; transient + recurrent = all
    allidx = sorted(i for c in chain.communicating_classes() for i in c.indices)
    assert allidx == list(range(P.shape[0]))
    assert len(chain.recurrent_states) + len(chain.transient_states) == P.shape[0]
    # absorption rows sum to 1
    ab = chain.absorption_probabilities()
    if ab.transient:
        np.testing.assert_allclose(ab.probabilities.sum(axis=1), 1.0, atol=1e-9)


def test_several_recurrent_classes() -> None:
    P = [[1, 0, 0, 0], [0.2, 0.3, 0.5, 0], [0, 0, 0, 1], [0, 0, 1, 0]]
    chain = MarkovChain(P, states=["a", "b", "c", "d"])
    assert [c.states for c in chain.communicating_classes()] == [("a",), ("b",), ("c", "d")]
    assert chain.absorbing_states == ("a",)
    assert chain.recurrent_states == ("a", "c", "d")
    assert chain.transient_states == ("b",)
    assert [c.period for c in chain.communicating_classes()] == [1, 1, 2]
    pis = chain.stationary_distributions()
    np.testing.assert_allclose(pis[0], [1, 0, 0, 0])
    np.testing.assert_allclose(pis[1], [0, 0, 0.5, 0.5])
    with pytest.raises(ValidationError, match="2 recurrent classes"):
        chain.stationary_distribution()
    # the period of a reducible chain is the lcm of its recurrent classes' (1 and 2)
    assert chain.period == 2 and not chain.is_aperiodic
    ab = chain.absorption_probabilities()
    # from b: stay w.p. 0.3 each step, then a w.p. 0.2/0.7, {c, d} w.p. 0.5/0.7
    assert ab.probability("b", "a") == pytest.approx(2 / 7)
    assert ab.probability("b", "d") == pytest.approx(5 / 7)


def test_periods_of_cycles() -> None:
    cycle = np.roll(np.eye(6), 1, axis=1)  # 0 -> 1 -> ... -> 5 -> 0
    assert MarkovChain(cycle).period == 6
    two_cycles = np.zeros((5, 5))  # 0->1->0 and 0->2->3->0 and 3->4? keep gcd(2,3)=1
    two_cycles[0, 1] = two_cycles[0, 2] = 0.5
    two_cycles[1, 0] = 1.0
    two_cycles[2, 3] = 1.0
    two_cycles[3, 0] = 0.5
    two_cycles[3, 4] = 0.5
    two_cycles[4, 2] = 1.0  # cycle 2->3->4->2 of length 3 with 0->1->0 of length 2
    assert MarkovChain(two_cycles).period == 1
    # a transient state without a self-loop cannot return: period 0
    c = MarkovChain([[0, 1], [0, 1]]).communicating_classes()
    assert (c[0].period, c[0].recurrent, c[1].absorbing) == (0, False, True)


# ----------------------------------------------------------------- gambler's ruin
@pytest.mark.parametrize(("N", "p"), [(5, 0.5), (8, 0.4), (10, 0.7)])
def test_gamblers_ruin_closed_form(N: int, p: float) -> None:
    P = np.zeros((N + 1, N + 1))
    P[0, 0] = P[N, N] = 1.0
    for i in range(1, N):
        P[i, i + 1] = p
        P[i, i - 1] = 1 - p
    chain = MarkovChain(P)
    assert chain.absorbing_states == (0, N)
    ab = chain.absorption_probabilities()
    assert ab.transient == tuple(range(1, N))
    i = np.arange(1, N)
    if p == 0.5:
        win = i / N
        duration = i * (N - i)
    else:
        r = (1 - p) / p
        win = (1 - r**i) / (1 - r**N)
        duration = i / (1 - 2 * p) - N / (1 - 2 * p) * win
    np.testing.assert_allclose(ab.probabilities[:, 1], win, atol=1e-10)
    np.testing.assert_allclose(ab.probabilities[:, 0], 1 - win, atol=1e-10)
    h = chain.expected_hitting_times([0, N])
    np.testing.assert_allclose(h[1:N], duration, rtol=1e-9)
    assert h[0] == h[N] == 0.0
    # the goal alone is reached with probability < 1 from every transient state: infinite
    assert np.all(np.isinf(chain.expected_hitting_times(N)[:N]))


def test_hitting_times_of_the_text_chain(text_chain: MarkovChain) -> None:
    h = text_chain.expected_hitting_times(3)
    # h1 = 1 + h1/4 + h2/2, h2 = 1 + h1/3 -> h1 = 18/7, h2 = 13/7
    np.testing.assert_allclose(h, [18 / 7, 13 / 7, 0.0])
    # mean return time to state i is 1 / pi_i (Kac): 1 + sum_j P[i, j] h_j(i)
    pi = text_chain.stationary_distribution()
    P = np.asarray(CORRECTED_P)
    for i, s in enumerate((1, 2, 3)):
        hi = text_chain.expected_hitting_times(s)
        assert 1 + P[i] @ hi == pytest.approx(1 / pi[i])


# ----------------------------------------------------------------- files
def test_csv_and_json_round_trips(tmp_path: Path, text_chain: MarkovChain) -> None:
    for writer, name in ((text_chain.to_csv, "c.csv"), (text_chain.to_json, "c.json")):
        path = writer(tmp_path / name)
        back = MarkovChain.from_file(path)
        assert back.states == (1, 2, 3)
        np.testing.assert_array_equal(back.dense(), text_chain.dense())
    plain = MarkovChain(np.eye(2))
    back = MarkovChain.from_file(plain.to_csv(tmp_path / "p.csv"))
    assert back.states == (0, 1)
    (tmp_path / "bare.json").write_text(json.dumps([["1/2", 0.5], [0, 1]]))
    assert MarkovChain.from_file(tmp_path / "bare.json").P.tolist() == [[0.5, 0.5], [0.0, 1.0]]
    (tmp_path / "named.csv").write_text("sun,rain\n0.9,0.1\n1/2,1/2\n")
    assert MarkovChain.from_file(tmp_path / "named.csv").states == ("sun", "rain")


def test_file_errors_name_the_cell(tmp_path: Path) -> None:
    (tmp_path / "x.csv").write_text("1/2,1/2\n0,one\n")
    with pytest.raises(
        InvalidTransitionMatrix, match=r"x.csv: row 2, column 2: 'one' is not a number"
    ):
        MarkovChain.from_file(tmp_path / "x.csv")
    (tmp_path / "r.csv").write_text("1/2,1/2\n1\n")
    with pytest.raises(InvalidTransitionMatrix, match="row 2 has 1 entries"):
        MarkovChain.from_file(tmp_path / "r.csv")
    (tmp_path / "k.json").write_text('{"Q": []}')
    with pytest.raises(InvalidTransitionMatrix, match="needs a key 'P'"):
        MarkovChain.from_file(tmp_path / "k.json")


def test_shipped_examples() -> None:
    with pytest.raises(InvalidTransitionMatrix, match=r"row 3 \(state 2\) sums to 0\.75"):
        MarkovChain.from_file(EXAMPLES / "text_chain.csv")
    a = MarkovChain.from_file(EXAMPLES / "text_chain_corrected.csv")
    b = MarkovChain.from_file(EXAMPLES / "text_chain_corrected.json")
    assert a.states == b.states == (1, 2, 3)
    np.testing.assert_allclose(a.dense(), CORRECTED_P)
    np.testing.assert_array_equal(a.dense(), b.dense())
    oz = MarkovChain.from_file(EXAMPLES / "land_of_oz_chain.csv")
    assert oz.states == ("R", "N", "S")
    np.testing.assert_allclose(oz.dense(), OZ)
    np.testing.assert_allclose(
        MarkovChain.from_file(EXAMPLES / "drunkards_walk_chain.csv").dense(), DRUNKARD
    )


# ----------------------------------------------------------------- scale
def _random_sparse_chain(n: int, k: int, seed: int) -> sp.csr_matrix:
    rng = np.random.default_rng(seed)
    rows = np.repeat(np.arange(n), k)
    cols = rng.integers(0, n, n * k)
    cols[::k] = (np.arange(n) + 1) % n  # a Hamiltonian cycle: irreducible
    W = sp.csr_matrix((rng.random(n * k) + 0.01, (rows, cols)), shape=(n, n))
    return sp.csr_matrix(sp.diags(1.0 / np.asarray(W.sum(axis=1)).ravel()) @ W)


def test_ten_thousand_state_sparse_chain() -> None:
    n = 10_000
    P = _random_sparse_chain(n, 5, seed=1)
    # plus an absorbing trap reachable from state 0 only, making 0..n-1 transient
    P = sp.lil_matrix(sp.bmat([[P, None], [None, sp.csr_matrix([[1.0]])]]))
    P[0, 0], P[0, n] = 0.0, 0.0
    P[0] = P[0] * 0.9
    P[0, n] = 0.1
    chain = MarkovChain(sp.csr_matrix(P))
    classes = chain.communicating_classes()
    assert len(classes) == 2 and classes[1].absorbing and not classes[0].recurrent
    (pi,) = chain.stationary_distributions()
    assert pi[n] == 1.0
    ab = chain.absorption_probabilities()
    np.testing.assert_allclose(ab.probabilities, 1.0)
    # now the irreducible chain itself
    irr = MarkovChain(_random_sparse_chain(n, 5, seed=2))
    assert irr.is_irreducible and irr.period == 1
    (pi,) = irr.stationary_distributions()
    np.testing.assert_allclose(pi @ irr.P, pi, atol=1e-14)
    h = irr.expected_hitting_times(0)
    # Kac: the mean return time to 0 is 1 / pi_0
    P0 = irr.P[0].toarray().ravel()
    assert 1 + P0 @ h == pytest.approx(1 / pi[0], rel=1e-6)
    walks = irr.sample_many(0, 100, 200, np.random.default_rng(0))
    assert walks.shape == (200, 101)


def test_long_birth_death_chain_is_solved_exactly() -> None:
    n = 5000
    p = 0.4  # up, 0.6 down: pi_i proportional to (p / q)^i
    up = np.full(n - 1, p)
    down = np.full(n - 1, 1 - p)
    diag = np.zeros(n)
    diag[0], diag[-1] = 1 - p, p
    P = sp.diags([diag, up, down], [0, 1, -1], format="csr")
    (pi,) = MarkovChain(P).stationary_distributions()
    ref = (p / (1 - p)) ** np.arange(n)
    np.testing.assert_allclose(pi, ref / ref.sum(), rtol=1e-8, atol=1e-300)


def test_analysis_leaves_the_matrix_untouched() -> None:
    P = sp.csr_matrix(np.array(CORRECTED_P))
    chain = MarkovChain(P, states=[1, 2, 3])
    before = chain.dense().copy()
    chain.expected_hitting_times(3)
    chain.absorption_probabilities()
    chain.stationary_distributions()
    np.testing.assert_array_equal(chain.dense(), before)
    assert chain.sequence_probability([1, 2, 3, 3, 1]) == pytest.approx(1 / 12)


# ----------------------------------------------------------------- GTH and conditioning
def test_tiny_stationary_mass_is_exact() -> None:
    # pi_0 = 1e-20 pi_1: fixing pi_0 and solving for the rest made this singular
    (pi,) = MarkovChain([[0, 1], [1e-20, 1]]).stationary_distributions()
    assert pi[0] == pytest.approx(1e-20, rel=1e-14)
    assert pi[1] == pytest.approx(1.0, rel=1e-15)


def _birth_death(n: int, p: float, sparse: bool) -> tuple[object, np.ndarray]:
    """Reflecting birth-death chain: up p, down q = 1 - p; pi_k = r^k / sum r^j, r = p / q."""
    q = 1 - p
    diag = np.zeros(n)
    diag[0], diag[-1] = q, p
    P = sp.diags([diag, np.full(n - 1, p), np.full(n - 1, q)], [0, 1, -1], format="csr")
    logr = np.log(p / q)
    logw = np.arange(n) * logr
    log_pi = logw - (logw.max() + np.log(np.exp(logw - logw.max()).sum()))
    return (P if sparse else P.toarray()), log_pi


@pytest.mark.parametrize(
    ("n", "p", "sparse"),
    [(200, 0.9, False), (200, 0.1, False), (300, 0.05, True), (100_000, 0.9, True)],
)
def test_birth_death_with_strong_drift_to_relative_accuracy(n: int, p: float, sparse: bool) -> None:
    # pi_k geometric with ratio 9, 1/9 or 1/19: masses down to 1e-300 and below
    P, log_pi = _birth_death(n, p, sparse)
    (pi,) = MarkovChain(P).stationary_distributions()
    assert pi.min() >= 0 and pi.sum() == pytest.approx(1.0)
    seen = log_pi > np.log(1e-290)  # the representable entries, each to relative accuracy
    np.testing.assert_allclose(np.log(pi[seen]), log_pi[seen], rtol=0, atol=1e-9)
    assert np.all(pi[log_pi < -760] == 0)  # below 1e-330: underflows, as it must


def _kmr(N: int, p: float, eps: float) -> np.ndarray:
    """QuantEcon's KMR test matrix (sequential move): a second eigenvalue close to 1."""
    P = np.zeros((N + 1, N + 1))
    P[0, 0], P[0, 1] = 1 - eps / 2, eps / 2
    for n in range(1, N):
        P[n, n - 1] = (n / N) * (
            eps / 2 + (1 - eps) * (((n - 1) / (N - 1) < p) + ((n - 1) / (N - 1) == p) / 2)
        )
        P[n, n + 1] = ((N - n) / N) * (
            eps / 2 + (1 - eps) * ((n / (N - 1) > p) + (n / (N - 1) == p) / 2)
        )
        P[n, n] = 1 - P[n, n - 1] - P[n, n + 1]
    P[N, N - 1], P[N, N] = eps / 2, 1 - eps / 2
    return P


@pytest.mark.parametrize(("N", "eps"), [(27, 1e-2), (3, 1e-14)])
def test_quantecon_kmr_matrices(N: int, eps: float) -> None:
    P = _kmr(N, 1 / 3, eps)
    (pi,) = MarkovChain(P).stationary_distributions()
    assert pi.sum() == pytest.approx(1.0, abs=1e-15) and pi.min() >= 0
    np.testing.assert_allclose(pi @ P, pi, atol=1e-15)
    # the compiled elimination agrees with the numpy statement of the algorithm
    np.testing.assert_allclose(gth_solve(P), gth_solve_reference(P), rtol=1e-13)


def test_compiled_gth_agrees_with_the_reference() -> None:
    rng = np.random.default_rng(3)
    for n in (1, 2, 5, 40, 300):
        A = rng.random((n, n)) * (rng.random((n, n)) < 0.3)
        A += np.roll(np.eye(n), 1, axis=1)  # a cycle: irreducible
        A /= A.sum(axis=1, keepdims=True)
        ref = gth_solve_reference(A)
        np.testing.assert_allclose(gth_solve(A), ref, rtol=1e-12)
        np.testing.assert_allclose(ref @ A, ref, atol=1e-15)
        # banded storage of the same matrix (its full width) gives the same answer
        np.testing.assert_allclose(gth_solve_banded(to_band(A, n - 1), n - 1), ref, rtol=1e-12)
    # QuantEcon's generator case: only the off-diagonal rates are read
    np.testing.assert_allclose(gth_solve(np.array([[-3.0, 3.0], [4.0, -4.0]])), [4 / 7, 3 / 7])
    with pytest.raises(InvalidTransitionMatrix, match="irreducible"):
        gth_solve(np.eye(2))


def test_unverified_answer_is_an_error_naming_the_conditioning() -> None:
    # whatever method runs, ||pi P - pi|| is checked: with an impossible tolerance the
    # dense, banded and Krylov paths all refuse, saying how far off and how conditioned
    dense = MarkovChain(_kmr(27, 1 / 3, 1e-2))
    band, _ = _birth_death(100, 0.9, True)
    wide = MarkovChain(_random_sparse_chain(2100, 3, seed=4))
    for chain in (dense, MarkovChain(band), wide):
        with pytest.raises(IllConditioned, match=r"\|\|pi P - pi\|\|_1 <= 1e-30 by .*states"):
            chain.stationary_distributions(tol=1e-30)
    with pytest.raises(IllConditioned, match="stationary masses from"):
        MarkovChain(band).stationary_distributions(tol=1e-30)
    (pi,) = wide.stationary_distributions()  # the default tolerance is met
    assert float(np.abs(wide.P.T @ pi - pi).sum()) <= 1e-9


# ----------------------------------------------------------------- QuantEcon's chains
def _qe_reducible() -> np.ndarray:
    Q = np.zeros((6, 6))
    Q[0, 1], Q[1, 0] = 1, 1
    Q[2, [0, 3]] = 1 / 2
    Q[3, 4], Q[4, 5], Q[5, 3] = 1, 1, 1
    return Q


@pytest.mark.parametrize(
    ("P", "dists", "classes", "period", "cyclic"),
    [
        ([[0.4, 0.6], [0.2, 0.8]], [[0.25, 0.75]], [(0, 1)], 1, ((0, 1),)),
        ([[0, 1], [1, 0]], [[0.5, 0.5]], [(0, 1)], 2, ((0,), (1,))),
        (np.eye(2), [[1, 0], [0, 1]], [(0,), (1,)], 1, None),
        ([[1, 0], [1, 0]], [[1, 0]], [(0,), (1,)], 1, None),
        (
            _qe_reducible(),
            [[1 / 2, 1 / 2, 0, 0, 0, 0], [0, 0, 0, 1 / 3, 1 / 3, 1 / 3]],
            [(0, 1), (2,), (3, 4, 5)],
            6,
            None,
        ),
    ],
)
@pytest.mark.parametrize("sparse", [False, True])
def test_quantecon_markovchain_cases(
    P: object,
    dists: list[list[float]],
    classes: list[tuple[int, ...]],
    period: int,
    cyclic: tuple[tuple[int, ...], ...] | None,
    sparse: bool,
) -> None:
    chain = MarkovChain(sp.csr_matrix(np.asarray(P, dtype=float)) if sparse else P)
    np.testing.assert_allclose(chain.stationary_distributions(), dists, atol=1e-15)
    assert [c.indices for c in chain.communicating_classes()] == classes
    assert chain.period == period and chain.is_aperiodic == (period == 1)
    if cyclic is not None:
        assert chain.cyclic_classes() == cyclic
    else:
        with pytest.raises(ValidationError, match="communicating classes; name a state"):
            chain.cyclic_classes()


def test_cyclic_classes_follow_the_transitions() -> None:
    chain = MarkovChain(_qe_reducible())
    assert chain.cyclic_classes(4) == ((3,), (4,), (5,))
    assert chain.cyclic_classes(0) == ((0,), (1,))
    # a period-2 class of four states: {0, 2} -> {1, 3} -> {0, 2}
    P = np.array([[0, 0.5, 0, 0.5], [0.5, 0, 0.5, 0], [0, 0.5, 0, 0.5], [0.5, 0, 0.5, 0]])
    cyc = MarkovChain(P).cyclic_classes()
    assert cyc == ((0, 2), (1, 3))
    P2 = MarkovChain(P).n_step(2)
    # P^d restricted to a cyclic class is stochastic (d = 2)
    np.testing.assert_allclose(P2[np.ix_([0, 2], [0, 2])].sum(axis=1), 1.0)


# ----------------------------------------------------------------- Grinstead & Snell
DRUNKARD = [
    [1, 0, 0, 0, 0],
    [1 / 2, 0, 1 / 2, 0, 0],
    [0, 1 / 2, 0, 1 / 2, 0],
    [0, 0, 1 / 2, 0, 1 / 2],
    [0, 0, 0, 0, 1],
]
OZ = [[1 / 2, 1 / 4, 1 / 4], [1 / 2, 0, 1 / 2], [1 / 4, 1 / 4, 1 / 2]]


def test_drunkards_walk_fundamental_matrix() -> None:
    # Grinstead & Snell, Examples 11.13, 11.15-11.16
    chain = MarkovChain(DRUNKARD)
    assert chain.transient_states == (1, 2, 3)
    N = chain.fundamental_matrix()
    np.testing.assert_allclose(N, [[3 / 2, 1, 1 / 2], [1, 2, 1], [1 / 2, 1, 3 / 2]], atol=1e-14)
    np.testing.assert_allclose(chain.expected_time_to_absorption(), [3, 4, 3], atol=1e-14)
    B = chain.absorption_probabilities().probabilities
    np.testing.assert_allclose(B, [[3 / 4, 1 / 4], [1 / 2, 1 / 2], [1 / 4, 3 / 4]], atol=1e-14)
    np.testing.assert_allclose(chain.hitting_probabilities(0), [1, 3 / 4, 1 / 2, 1 / 4, 0])
    V = chain.expected_visits()
    np.testing.assert_allclose(V[1:4, 1:4], N)
    assert np.all(np.isinf(V[1:4][:, [0, 4]])) and V[0, 4] == 0 and V[0, 0] == np.inf
    assert np.all(V[[0, 4]][:, 1:4] == 0)


def test_land_of_oz_z_first_passage_and_recurrence() -> None:
    # Grinstead & Snell, Examples 11.24 and 11.27: pi = (2/5, 1/5, 2/5)
    oz = MarkovChain(OZ, states=["R", "N", "S"])
    Z = oz.ergodic_fundamental_matrix()
    np.testing.assert_allclose(Z * 75, [[86, 3, -14], [6, 63, 6], [-14, 3, 86]], atol=1e-12)
    M = oz.mean_first_passage_times()
    np.testing.assert_allclose(M, [[0, 4, 10 / 3], [8 / 3, 0, 8 / 3], [10 / 3, 4, 0]], atol=1e-12)
    np.testing.assert_allclose(oz.mean_recurrence_times(), [5 / 2, 5, 5 / 2])
    # the same matrix by one hitting-time solve per column
    cols = np.column_stack([oz.expected_hitting_times(s) for s in oz.states])
    np.testing.assert_allclose(M, cols, atol=1e-12)


def test_first_passage_of_a_reducible_chain_is_inf_where_unreachable() -> None:
    chain = MarkovChain([[0.5, 0.5, 0], [0, 0, 1], [0, 1, 0]])
    M = chain.mean_first_passage_times()
    assert M[0, 1] == pytest.approx(2.0) and M[1, 2] == 1.0 and M[2, 1] == 1.0
    assert np.all(np.isinf(M[1:, 0]))
    r = chain.mean_recurrence_times()
    assert r[0] == np.inf and r[1] == pytest.approx(2.0) and r[2] == pytest.approx(2.0)
    with pytest.raises(ValidationError, match="irreducible"):
        chain.ergodic_fundamental_matrix()
    with pytest.raises(ValidationError, match="no transient states"):
        MarkovChain(np.eye(2)).fundamental_matrix()


@pytest.mark.parametrize(("N", "p"), [(6, 0.3), (9, 0.6)])
def test_hitting_probabilities_are_gamblers_ruin(N: int, p: float) -> None:
    P = np.zeros((N + 1, N + 1))
    P[0, 0] = P[N, N] = 1.0
    for i in range(1, N):
        P[i, i + 1], P[i, i - 1] = p, 1 - p
    r = (1 - p) / p
    i = np.arange(N + 1)
    np.testing.assert_allclose(
        MarkovChain(P).hitting_probabilities(N), (1 - r**i) / (1 - r**N), atol=1e-13
    )


def test_bad_row_sum_shows_the_digits_that_differ() -> None:
    with pytest.raises(
        InvalidTransitionMatrix, match=r"row 1 \(state 0\) sums to 1\.0000001, not 1"
    ):
        MarkovChain([[0.5, 0.5000001], [0, 1]])


def test_walk_too_long_is_refused_before_allocating() -> None:
    chain = MarkovChain([[0.5, 0.5], [0, 1]])
    with pytest.raises(ValidationError, match="100000000000 steps would hold"):
        chain.sample(0, 100_000_000_000, np.random.default_rng(0))


# ----------------------------------------------------------------- PyDTMC's fixtures
INF = np.inf
PYDTMC_4 = [[0.6, 0.3, 0.1], [0.2, 0.3, 0.5], [0.4, 0.1, 0.5]]
PYDTMC_9 = [
    [1.0, 0, 0, 0, 0, 0],
    [0, 1.0, 0, 0, 0, 0],
    [0.6, 0, 0, 0.4, 0, 0],
    [0, 0, 0.6, 0, 0.4, 0],
    [0, 0, 0, 0.6, 0, 0.4],
    [0, 0.4, 0, 0, 0.6, 0],
]


def test_pydtmc_ergodic_chain_values() -> None:
    # PyDTMC tests/fixtures/fixtures_measures.json, chain #4
    chain = MarkovChain(PYDTMC_4)
    M = [[0.0, 3.75, 4.54545455], [3.33333333, 0.0, 2.72727273], [2.66666667, 5.0, 0.0]]
    np.testing.assert_allclose(chain.mean_first_passage_times(), M, rtol=1e-8)
    np.testing.assert_allclose(chain.mean_recurrence_times(), [2.26666667, 4.25, 3.09090909])
    np.testing.assert_allclose(chain.expected_hitting_times([0, 2]), [0.0, 1.42857143, 0.0])
    np.testing.assert_allclose(chain.expected_hitting_times([0, 1]), [0.0, 0.0, 2.0])
    np.testing.assert_array_equal(chain.hitting_probabilities([1, 2]), [1.0, 1.0, 1.0])
    assert np.all(np.isinf(chain.expected_visits()))


def test_pydtmc_absorbing_chain_values() -> None:
    # PyDTMC chain #9: absorbing 0 and 1, transient 2..5
    chain = MarkovChain(PYDTMC_9)
    np.testing.assert_allclose(
        chain.hitting_probabilities(1),
        [0.0, 1.0, 0.07582938, 0.18957346, 0.36018957, 0.61611374],
        rtol=1e-7,
    )
    np.testing.assert_allclose(
        chain.hitting_probabilities(3), [0.0, 0.0, 0.4, 1.0, 0.78947368, 0.47368421], rtol=1e-7
    )
    assert chain.expected_hitting_times(1).tolist() == [INF, 0.0, INF, INF, INF, INF]
    np.testing.assert_allclose(
        chain.expected_time_to_absorption(), [3.1042654, 5.26066351, 5.99526066, 4.5971564]
    )
    # PyDTMC counts the visits after time 0; markovrl counts time 0 too: V = PyDTMC's + I
    visits = np.array(
        [
            [INF, 0, 0, 0, 0, 0],
            [0, INF, 0, 0, 0, 0],
            [INF, INF, 0.5402844, 0.9004739, 0.4739336, 0.1895735],
            [INF, INF, 1.3507109, 1.25118483, 1.18483412, 0.47393365],
            [INF, INF, 1.06635071, 1.77725118, 1.25118483, 0.90047393],
            [INF, INF, 0.63981043, 1.06635071, 1.3507109, 0.54028436],
        ]
    )
    np.testing.assert_allclose(chain.expected_visits(), visits + np.eye(6), rtol=1e-6)


@pytest.mark.parametrize("sparse", [False, True])
def test_p_to_the_n_stays_a_transition_matrix_for_any_n(sparse: bool) -> None:
    # Chapman-Kolmogorov by repeated squaring: without scaling each product's rows back to
    # 1, their sums drift by (1 + e) per squaring, and P^(10^18) of this chain came out
    # with rows summing to about 10^14
    P = np.array([[0.5, 0.5], [0.2, 0.8]])
    chain = MarkovChain(sp.csr_matrix(P) if sparse else P)

    def power(n: int) -> np.ndarray:
        Pn = chain.n_step(n)
        return Pn.toarray() if sparse else Pn

    pi = np.array([2 / 7, 5 / 7])
    for n in (0, 1, 2, 3, 17, 64):
        np.testing.assert_allclose(power(n), np.linalg.matrix_power(P, n), rtol=1e-13)
    for n in (10**6, 10**18, 10**30):
        np.testing.assert_allclose(power(n), np.vstack([pi, pi]), rtol=1e-13)
        np.testing.assert_allclose(chain.distribution_after(0, n), pi, rtol=1e-13)
    np.testing.assert_allclose(
        chain.distribution_after(1, 3), [0, 1] @ np.linalg.matrix_power(P, 3)
    )
    power(1)[0, 0] = 7.0  # P^1 is the caller's copy, not the chain's own matrix
    assert chain.transition_probability(0, 0) == 0.5


def test_a_periodic_chain_keeps_its_period_at_any_n() -> None:
    flip = MarkovChain([[0, 1], [1, 0]])  # period 2: P^n alternates, it never converges
    assert flip.n_step(10**18).tolist() == [[1.0, 0.0], [0.0, 1.0]]
    assert flip.n_step(10**18 + 1).tolist() == [[0.0, 1.0], [1.0, 0.0]]
    assert flip.distribution_after(0, 10**18 + 1).tolist() == [0.0, 1.0]


def test_a_walk_takes_a_seed_or_a_generator_and_refuses_a_fractional_length() -> None:
    chain = MarkovChain([[0.5, 0.5], [0.2, 0.8]])
    assert chain.sample(0, 20, rng=3) == chain.sample(0, 20, np.random.default_rng(3))
    assert (
        chain.sample_many(1, 5, 4, 9) == chain.sample_many(1, 5, 4, np.random.default_rng(9))
    ).all()
    assert len(chain.sample(0, 4)) == 5  # no rng: fresh entropy, still a walk of 4 steps
    for steps in (2.5, "3", True):
        with pytest.raises(ValidationError, match="steps must be a whole number"):
            chain.sample(0, steps, 0)  # type: ignore[arg-type]
