"""The iCAT kernel's numerical helpers against numpy and LAPACK, case by case.

The cascade cross-checks (tests/test_kernels_analytic.py) compare whole
answers; these pin each helper the kernel's speed depends on to an
independent computation, on many random, rank-deficient, clustered and
near-singular inputs:

- the eigen solver (tridiagonalization and QL sweeps) against LAPACK's
  eigenvalues, with ``V diag(d) V^T = A`` and ``V^T V = I`` checked directly;
- ``M = X^T A X + eta (I - Q)^T (I - Q)`` against the numpy products, and
  exactly symmetric;
- ``M^{#f} x`` (Cholesky where every eigenvalue is above the map's
  threshold, a pivoted Cholesky where the rank is structurally below ``n``,
  else the eigen decomposition) against LAPACK's ``eigh`` and
  :func:`tpqp.linalg.icat_spectral_map`.
"""

import numpy as np
import pytest

from tpqp.linalg import icat_spectral_map

kernels = pytest.importorskip("tpqp.kernels.analytic")

EPS = np.finfo(float).eps


def spectrum(rng, n):
    """Eigenvalues of every kind: spread, clustered, zeros, near-singular, graded."""
    kind = int(rng.integers(0, 6))
    if kind == 0:
        return rng.uniform(0.0, 10.0, n)
    if kind == 1:  # clusters: each value repeated, a few ulps apart
        values = rng.choice([0.0, 1e-3, 1.0, 2.0], n)
        return values * (1.0 + 4 * EPS * rng.standard_normal(n))
    if kind == 2:  # rank deficient
        return np.where(rng.uniform(size=n) < 0.4, 0.0, rng.uniform(0.0, 5.0, n))
    if kind == 3:  # near-singular: eigenvalues down to 1e-14 of the largest
        return 10.0 ** rng.uniform(-14.0, 0.0, n)
    if kind == 4:  # around iCAT's default threshold 0.01
        return rng.uniform(0.005, 0.02, n)
    return rng.standard_normal(n) * 10.0 ** rng.uniform(-3.0, 3.0, n)  # indefinite, graded


def symmetric(rng, n):
    V, _ = np.linalg.qr(rng.standard_normal((n, n)))
    A = (V * spectrum(rng, n)) @ V.T
    return 0.5 * (A + A.T)


CASES = [(int(n), trial) for trial in range(100) for n in range(1, 17)]  # 1600 matrices


def test_eigen_solver_against_lapack():
    rng = np.random.default_rng(20261220)
    for n, trial in CASES:
        A = symmetric(rng, n)
        if trial % 10 == 9:  # tiny and huge scales
            A *= [1e-150, 1e120][trial % 2]
        d, V, ok = kernels.symmetric_eigh(A)
        assert ok
        size = max(float(np.abs(A).max()), 1e-300)
        np.testing.assert_allclose(d, np.linalg.eigvalsh(A), rtol=0, atol=1e-13 * n * size)
        assert np.all(np.diff(d) >= 0.0)
        assert np.abs((V * d) @ V.T - A).max() <= 1e-13 * n * size
        assert np.abs(V.T @ V - np.eye(n)).max() <= 1e-13 * n


def test_eigen_solver_on_tridiagonal_and_diagonal_inputs():
    """Inputs with nothing left to reduce, or off-diagonals exactly zero."""
    rng = np.random.default_rng(7)
    for n in range(1, 17):
        for kind in range(3):
            if kind == 0:
                A = np.diag(rng.standard_normal(n))
            elif kind == 1:
                off = rng.standard_normal(n - 1) * (rng.uniform(size=n - 1) < 0.5)
                A = np.diag(rng.standard_normal(n)) + np.diag(off, 1) + np.diag(off, -1)
            else:
                A = np.zeros((n, n))
            d, V, ok = kernels.symmetric_eigh(A)
            assert ok
            size = max(float(np.abs(A).max()), 1.0)
            np.testing.assert_allclose(d, np.linalg.eigvalsh(A), rtol=0, atol=1e-14 * n * size)
            assert np.abs((V * d) @ V.T - A).max() <= 1e-14 * n * size
            assert np.abs(V.T @ V - np.eye(n)).max() <= 1e-14 * n


def test_build_m_against_numpy():
    rng = np.random.default_rng(11)
    for trial in range(1200):
        n = int(rng.integers(1, 17))
        m = int(rng.integers(1, n + 3))
        X = rng.standard_normal((m, n))
        a = rng.uniform(0.0, 1.0, m)
        Q = rng.standard_normal((n, n)) * 0.5
        if trial % 5 == 0:
            Q = np.eye(n) - np.outer(X[0], X[0]) / float(X[0] @ X[0])  # a projector
        eta = [0.0, 1e-3, 1.0][trial % 3]
        big = max(m, n)
        IQ, M = np.empty((big, big)), np.empty((big, big))
        kernels._build_m(X, a, m, Q, n, eta, IQ, M)
        E = np.eye(n) - Q
        want = X.T @ (a[:, None] * X) + eta * (E.T @ E)
        got = M[:n, :n]
        assert np.abs(got - want).max() <= 1e-14 * (m + n) * max(1.0, float(np.abs(want).max()))
        np.testing.assert_array_equal(got, got.T)


def spectral_action(M, x, damped, reg_threshold, reg_max, scale):
    """``M^{#f} x`` through LAPACK's eigh and the library's spectral map."""
    n = M.shape[0]
    s, V = np.linalg.eigh(M)
    s = np.maximum(s, 0.0)
    tol = n * EPS * max(scale, float(s[-1]))
    f = icat_spectral_map(s, "damped" if damped else "additive", reg_threshold, reg_max, tol)
    return V @ (f * (V.T @ x))


def test_m_apply_against_eigh():
    """Every branch of ``M^{#f} x``: full-rank fast, pivoted fast, eigen decomposition."""
    rng = np.random.default_rng(3)
    paths = {"full": 0, "pivoted": 0, "eigh": 0}
    for trial in range(1500):
        n = int(rng.integers(1, 14))
        rank = n if trial % 2 else int(rng.integers(0, n + 1))
        B = rng.standard_normal((rank, n)) * 10.0 ** rng.uniform(-1.5, 0.5, (rank, 1))
        if trial % 4 == 1:  # more rows than n, similar norms: mostly well conditioned
            B = rng.standard_normal((n + 4, n))
        M = B.T @ B
        x = B.T @ rng.standard_normal(B.shape[0])  # in range(M), as the kernel's x1 is
        damped = bool(trial % 3)
        reg_threshold, reg_max = [(0.01, 0.01), (0.5, 0.2)][trial % 2]
        scale = float(np.trace(M))
        used = rank  # the kernel's bound on rank(M)
        eta = 1.0
        work = [np.empty((n, n)) for _ in range(4)]
        vecs = [np.empty(n) for _ in range(3)]
        x2 = np.empty(n)
        kernels._m_apply(
            M, n, x, x2, eta, used, used, scale, damped, reg_threshold, reg_max,
            work[0], np.empty(n, np.int64), work[1], work[2], *vecs,
        )  # fmt: skip
        want = spectral_action(M, x, damped, reg_threshold, reg_max, scale)
        s = np.linalg.eigvalsh(M)
        shift = max(reg_threshold, 1e-8 if damped else 0.0, 1e-4 * scale)
        if rank >= n and s[0] > shift:
            paths["full"] += 1
        elif rank < n and np.sum(s > shift) == rank:
            paths["pivoted"] += 1
        else:
            paths["eigh"] += 1
        # The pivoted branch returns some x2 with M x2 = x, not the minimum-norm
        # one: it differs from want by a null vector of M, which the kernel
        # never sees (it uses X x2, and the rows of X lie in range(M)). So
        # compare B x2 (null(B) = null(M)) and M x2.
        size = max(1.0, float(np.abs(want).max()))
        gap_b = np.abs(B @ (x2 - want)).max(initial=0.0)
        assert gap_b <= 1e-10 * size * max(1.0, float(np.abs(B).max(initial=0.0)))
        assert np.abs(M @ (x2 - want)).max() <= 1e-10 * size * max(1.0, float(s[-1]))
    assert min(paths.values()) >= 100, paths
