"""The compiled glue's own SVD (tpqp/kernels/steps.py) against numpy's LAPACK SVD.

The compiled steps split a level's rows in the free subspace with
``_svd_split``: Householder QR and Jacobi rotations for a few rows whose
split is well-conditioned, LAPACK otherwise. The numpy reference of the
cascade calls ``np.linalg.svd``; here both are compared on random, scaled,
rank-deficient, wide and tall matrices: the same rank, singular values,
row space (basis-free: its projector) and least-squares step, an orthonormal
``Vt`` whose trailing rows the matrix maps to zero.
"""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("numba")
steps = pytest.importorskip("tpqp.kernels.steps")


def random_matrix(rng: np.random.Generator) -> np.ndarray:
    m = int(rng.integers(1, 16))
    r = int(rng.integers(1, 16))
    A = rng.standard_normal((m, r))
    kind = rng.integers(0, 5)
    if kind == 1:  # rows of very different norms
        A *= 10.0 ** rng.uniform(-3, 3, (m, 1))
    elif kind == 2 and m > 1:  # dependent rows
        A[1] = 2.0 * A[0]
    elif kind == 3:  # a rank below min(m, r)
        rank = int(rng.integers(0, min(m, r) + 1))
        A = rng.standard_normal((m, rank)) @ rng.standard_normal((rank, r))
    elif kind == 4:  # zero rows
        A[: m // 2] = 0.0
    return A


def test_svd_split_matches_numpy_svd():
    rng = np.random.default_rng(21)
    taken = {True: 0, False: 0}
    for trial in range(3000):
        A = random_matrix(rng)
        m, r = A.shape
        tol = 1e-10 * float(np.linalg.norm(A))
        rank, s, U, Vt = steps._svd_split(A, tol)  # noqa: SLF001
        U0, s0, Vt0 = np.linalg.svd(A, full_matrices=True)
        rank0 = int((s0 > tol).sum())
        assert rank == rank0, trial
        big = float(s0.max(initial=0.0))
        np.testing.assert_allclose(s, s0, rtol=0, atol=1e-14 * big + 1e-300, err_msg=str(trial))
        assert Vt.shape == (r, r)
        np.testing.assert_allclose(Vt @ Vt.T, np.eye(r), rtol=0, atol=1e-13, err_msg=str(trial))
        # the null-space rows: A maps them to what it drops (below tol)
        assert np.abs(A @ Vt[rank:].T).max(initial=0.0) <= tol + 1e-13 * big, trial
        P, P0 = Vt[:rank].T @ Vt[:rank], Vt0[:rank].T @ Vt0[:rank]
        np.testing.assert_allclose(P, P0, rtol=0, atol=1e-11, err_msg=str(trial))
        if rank:
            b = A @ rng.standard_normal(r)
            x = Vt[:rank].T @ ((U[:, :rank].T @ b) / s[:rank])
            x0 = Vt0[:rank].T @ ((U0[:, :rank].T @ b) / s0[:rank])
            scale = 1.0 + float(np.abs(x0).max())
            np.testing.assert_allclose(x, x0, rtol=0, atol=1e-10 * scale, err_msg=str(trial))
        if m <= steps._JACOBI_ROWS:  # noqa: SLF001
            taken[bool(steps._qr_jacobi(A, tol)[4])] += 1  # noqa: SLF001
    # the QR-Jacobi path and the LAPACK path were both taken
    assert taken[True] > 1000 and taken[False] > 100
