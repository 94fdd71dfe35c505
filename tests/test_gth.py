"""GTH's speed tricks (markovrl.gth) give the plain elimination's pi (text 1.2, pi P = pi).

The plain statement is :func:`gth_solve_reference`: one rank-one censoring step per state,
in the natural order. Panels, Markowitz's order and skipped zeros must change nothing but
the rounding, and GTH's entrywise accuracy (tiny masses to a few units of rounding in
relative terms) must survive them.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

from markovrl.errors import InvalidTransitionMatrix
from markovrl.gth import _PANEL, gth_solve, gth_solve_reference, markowitz_order
from markovrl.markov import MarkovChain


def _random_chain(n: int, density: float, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    A = rng.random((n, n)) * (rng.random((n, n)) < density)
    A += np.roll(np.eye(n), 1, axis=1) * rng.random(n)[:, None]  # a cycle: irreducible
    return A / A.sum(axis=1, keepdims=True)


def _in_order(A: np.ndarray) -> np.ndarray:
    perm, dense = markowitz_order(A)
    pi = np.empty(A.shape[0])
    pi[perm] = gth_solve(A[perm][:, perm], dense)
    return pi


@pytest.mark.parametrize("n", [2 * _PANEL, 2 * _PANEL + 1, 3 * _PANEL - 1, 3 * _PANEL + 7, 520])
def test_panels_give_the_plain_eliminations_pi(n: int) -> None:
    # sizes on either side of a panel boundary, dense and sparse, in the natural order
    for density in (1.0, 0.05):
        A = _random_chain(n, density, seed=n)
        ref = gth_solve_reference(A)
        np.testing.assert_allclose(gth_solve(A), ref, rtol=1e-13, atol=0)
        np.testing.assert_allclose(ref @ A, ref, rtol=0, atol=1e-16)


def test_markowitz_order_censors_to_the_same_pi() -> None:
    for n, density, seed in [(300, 0.01, 0), (450, 0.004, 1), (200, 0.3, 2)]:
        A = _random_chain(n, density, seed)
        np.testing.assert_allclose(_in_order(A), gth_solve_reference(A), rtol=1e-13, atol=0)
    # every state eliminated one at a time, zeros skipped (no panel at all)
    A = _random_chain(250, 0.02, 3)
    np.testing.assert_allclose(gth_solve(A, dense=1), gth_solve_reference(A), rtol=1e-13)


def test_tiny_masses_keep_their_relative_accuracy_through_the_panels() -> None:
    # a birth-death chain with pi_{k+1} / pi_k = p / q = 1/3 (detailed balance): masses
    # from 1 down to 1e-143. Its states are shuffled so that the elimination runs through
    # the panels (natural order) and through Markowitz's order, not along the band.
    n, p, q = 300, 0.25, 0.75
    P = np.zeros((n, n))
    for k in range(n):
        if k + 1 < n:
            P[k, k + 1] = p
        if k > 0:
            P[k, k - 1] = q
        P[k, k] = 1 - P[k].sum()
    exact = (p / q) ** np.arange(n)
    exact /= exact.sum()
    shuffle = np.random.default_rng(0).permutation(n)
    Q = P[shuffle][:, shuffle]
    for pi in (gth_solve(Q)[np.argsort(shuffle)], _in_order(Q)[np.argsort(shuffle)]):
        assert pi[-1] < 1e-140
        np.testing.assert_allclose(pi, exact, rtol=1e-12, atol=0)


def test_markowitz_order_keeps_a_star_sparse() -> None:
    # a hub (the last state) joined to 99 leaves: censoring the hub first would join
    # every leaf to every other (99 * 98 new rates); the leaves go first, each adding none
    n = 100
    A = np.zeros((n, n))
    A[:-1, -1] = 1.0
    A[-1, :-1] = 1.0 / (n - 1)
    perm, dense = markowitz_order(A)
    assert sorted(perm.tolist()) == list(range(n))
    assert dense <= 6 and n - 1 in perm[:dense].tolist()
    np.testing.assert_allclose(_in_order(A), gth_solve_reference(A), rtol=1e-13)
    # a dense matrix needs no order: it is returned as it is, all of it dense
    perm, dense = markowitz_order(np.ones((5, 5)))
    assert perm.tolist() == [0, 1, 2, 3, 4] and dense == 5


def test_markowitz_order_refuses_what_is_not_a_square_matrix() -> None:
    for bad in (np.ones((3, 5)), np.ones(3), sp.csr_matrix(np.ones((2, 4)))):
        with pytest.raises(InvalidTransitionMatrix, match="square matrix"):
            markowitz_order(bad)


def test_markowitz_order_accepts_sparse_input() -> None:
    A = _random_chain(120, 0.02, 4)
    perm_d, dense_d = markowitz_order(A)
    perm_s, dense_s = markowitz_order(sp.csr_matrix(A))
    assert perm_d.tolist() == perm_s.tolist() and dense_d == dense_s
    # stored zeros and duplicate triplets are the same pattern, and the input is left as
    # is: a star (hub last) with a stored zero from leaf 0 to leaf 1 and leaf 0's rate to
    # the hub split in two (a stored zero counted as a rate would put leaf 2 first)
    n = 20
    star = np.zeros((n, n))
    star[:-1, -1] = 1.0
    star[-1, :-1] = 1.0 / (n - 1)
    C = sp.csr_matrix(star)
    indptr = C.indptr + 2
    indptr[0] = 0
    indices = np.r_[1, n - 1, C.indices]
    data = np.r_[0.0, 0.5, C.data]
    data[2] = 0.5
    messy = sp.csr_matrix((data, indices, indptr), shape=(n, n))
    assert not messy.has_canonical_format and np.allclose(messy.toarray(), star)
    kept = messy.copy()
    perm_m, dense_m = markowitz_order(messy)
    perm_d, dense_d = markowitz_order(star)
    assert perm_d[-1] == 0  # leaf 0 is censored first
    assert perm_m.tolist() == perm_d.tolist() and dense_m == dense_d
    assert messy.nnz == kept.nnz and np.array_equal(messy.data, kept.data)


@pytest.mark.parametrize("n", [50, 3 * _PANEL + 5])
def test_a_reducible_chain_is_refused_whichever_path_finds_it(n: int) -> None:
    # two closed classes: some censored state has no rate left to the states before it
    A = np.zeros((n, n))
    h = n // 2
    A[:h, :h] = _random_chain(h, 0.2, 5)
    A[h:, h:] = _random_chain(n - h, 0.2, 6)
    with pytest.raises(InvalidTransitionMatrix, match="irreducible"):
        gth_solve(A)
    with pytest.raises(InvalidTransitionMatrix, match="irreducible"):
        perm, dense = markowitz_order(A)
        gth_solve(A[perm][:, perm], dense)


def test_a_sparse_matrix_is_solved_as_its_dense_copy() -> None:
    A = _random_chain(250, 0.02, 9)
    C = sp.csr_matrix(A)
    np.testing.assert_array_equal(gth_solve(C), gth_solve(A))
    np.testing.assert_array_equal(gth_solve_reference(C), gth_solve_reference(A))
    perm, dense = markowitz_order(C)
    pi = np.empty(250)
    pi[perm] = gth_solve(C[perm][:, perm], dense, overwrite_a=True)  # as the docstring says
    np.testing.assert_allclose(pi, gth_solve_reference(A), rtol=1e-13)
    assert np.array_equal(C.toarray(), A)  # overwrite_a worked on the copy, not on C


def test_overwrite_a_works_in_place_only_when_asked() -> None:
    A = _random_chain(250, 0.1, 7)
    keep = A.copy()
    pi = gth_solve(A)
    assert np.array_equal(A, keep)
    np.testing.assert_array_equal(gth_solve(A, overwrite_a=True), pi)
    assert not np.array_equal(A, keep)  # the censored chain is left in A
    # a Fortran-ordered or read-only matrix is copied whatever the flag says
    F = np.asfortranarray(keep)
    np.testing.assert_array_equal(gth_solve(F, overwrite_a=True), pi)
    assert np.array_equal(F, keep)
    frozen = keep.copy()
    frozen.flags.writeable = False
    np.testing.assert_array_equal(gth_solve(frozen, overwrite_a=True), pi)


def test_markov_chain_stationary_distribution_is_the_plain_eliminations() -> None:
    # a sparse class of 600 states (five rates a state) takes the ordered, panelled path
    rng = np.random.default_rng(8)
    n = 600
    rows = np.repeat(np.arange(n), 5)
    cols = rng.integers(0, n, 5 * n)
    cols[::5] = (np.arange(n) + 1) % n
    W = sp.csr_matrix((rng.random(5 * n) + 0.01, (rows, cols)), shape=(n, n))
    P = sp.csr_matrix(sp.diags(1.0 / np.asarray(W.sum(axis=1)).ravel()) @ W)
    assert markowitz_order(P)[1] < n  # the order did keep part of it sparse
    (pi,) = MarkovChain(P).stationary_distributions()
    np.testing.assert_allclose(pi, gth_solve_reference(P.toarray()), rtol=1e-12, atol=0)
