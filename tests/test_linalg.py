"""Penrose conditions for every pseudo-inverse form (which hold is in tpqp.linalg's docstring)."""

import numpy as np
import pytest

from tpqp import ProblemError
from tpqp.linalg import (
    damped_pinv,
    icat_pinv,
    icat_spectral_map,
    pinv,
    raised_cosine,
    svd_regularized_pinv,
)
from tpqp.problems import random_matrix


def penrose(A, P):
    """The four Penrose residuals, each relative to its round-off scale.

    A backward-stable pseudo-inverse leaves residuals of order
    eps * ||A|| * ||P|| times the norms of the factors involved; dividing by
    those norms makes 1e-12 a meaningful bound whatever the conditioning.
    """
    na, npv = max(np.linalg.norm(A, 2), 1e-300), max(np.linalg.norm(P, 2), 1e-300)
    AP, PA = A @ P, P @ A
    return (
        np.linalg.norm(A @ P @ A - A, 2) / (na * max(1.0, na * npv)),
        np.linalg.norm(P @ A @ P - P, 2) / (npv * max(1.0, na * npv)),
        np.linalg.norm(AP - AP.T, 2) / max(1.0, na * npv),
        np.linalg.norm(PA - PA.T, 2) / max(1.0, na * npv),
    )


def matrices():
    rng = np.random.default_rng(42)
    out = []
    for _ in range(30):
        m, n = (int(v) for v in rng.integers(1, 14, 2))
        out.append(("random", rng.standard_normal((m, n))))
        r = int(rng.integers(0, min(m, n) + 1))
        out.append(("rank-deficient", random_matrix(rng, m, n, rank=r)))
        near = random_matrix(rng, m, n)
        U, s, Vt = np.linalg.svd(near, full_matrices=False)
        s[-1] = 1e-9  # nearly singular
        out.append(("nearly singular", (U * s) @ Vt))
    return out


MATRICES = matrices()


@pytest.mark.parametrize("kind, A", MATRICES)
def test_exact_pinv_all_four_conditions_and_numpy(kind, A):
    P = pinv(A)
    assert max(penrose(A, P)) < 1e-12
    np.testing.assert_allclose(P, np.linalg.pinv(A), rtol=1e-6, atol=1e-8 * np.abs(P).max())


def test_pinv_rank_tolerance_is_explicit():
    A = np.diag([1.0, 1e-7])
    assert pinv(A)[1, 1] == pytest.approx(1e7)
    assert pinv(A, rtol=1e-6)[1, 1] == 0.0
    assert pinv(A, atol=1e-6)[1, 1] == 0.0


@pytest.mark.parametrize("kind, A", MATRICES)
def test_damped_pinv_symmetric_conditions_and_closed_form(kind, A):
    mu = 0.05
    P = damped_pinv(A, mu)
    c = penrose(A, P)
    assert c[2] < 1e-12 and c[3] < 1e-12
    n = A.shape[1]
    closed = np.linalg.solve(A.T @ A + mu**2 * np.eye(n), A.T)
    np.testing.assert_allclose(P, closed, atol=1e-10)
    # bounded: sigma / (sigma^2 + mu^2) <= 1 / (2 mu)
    assert np.linalg.norm(P, 2) <= 1.0 / (2 * mu) + 1e-12


def test_damped_pinv_conditions_1_2_hold_only_in_the_limit():
    A = random_matrix(np.random.default_rng(0), 4, 7)
    gaps = [penrose(A, damped_pinv(A, mu))[0] for mu in (1e-1, 1e-2, 1e-3)]
    assert gaps[0] > 1e-3  # damping breaks A A# A = A ...
    assert gaps[1] < gaps[0] / 50 and gaps[2] < gaps[1] / 50  # ... by O(mu^2)


@pytest.mark.parametrize("kind, A", MATRICES)
def test_svd_regularized(kind, A):
    th, peak = 1e-2, 1e-2
    P = svd_regularized_pinv(A, th, peak)
    c = penrose(A, P)
    assert c[2] < 1e-12 and c[3] < 1e-12
    s = np.linalg.svd(A, compute_uv=False)
    tol = max(A.shape) * np.finfo(float).eps * s.max(initial=0)
    if not ((s > tol) & (s < th)).any():  # nothing in the bell: exactly the pinv
        assert max(c) < 1e-10
        np.testing.assert_allclose(P, np.linalg.pinv(A), atol=1e-10)
    # bounded by the sup of sigma / (sigma^2 + p(sigma)), evaluated on a fine grid
    grid = np.linspace(0, 2, 200001)
    bound = np.max(grid / (grid**2 + raised_cosine(grid, th, peak) + 1e-300))
    assert np.linalg.norm(P, 2) <= bound * (1 + 1e-6)
    if kind == "nearly singular":
        assert np.linalg.norm(pinv(A), 2) > 1e8  # what the exact inverse does there


def test_raised_cosine_shape():
    s = np.array([0.0, 0.005, 0.01, 0.5])
    np.testing.assert_allclose(raised_cosine(s, 0.01, 2.0), [2.0, 1.0, 0.0, 0.0], atol=1e-15)


@pytest.mark.parametrize("kind, X", MATRICES[::3])
def test_icat_pinv_binary_activation_is_pinv_of_AX(kind, X):
    rng = np.random.default_rng(abs(hash(X.tobytes())) % 2**32)
    a = (rng.uniform(size=X.shape[0]) > 0.3).astype(float)
    AX = a[:, None] * X
    M_eigs = np.linalg.eigvalsh(AX.T @ AX)
    P = icat_pinv(X, a, None, form="additive", reg_threshold=1e-12, reg_max=0.0, eta=0.0)
    if (M_eigs > 1e-6).sum() == np.linalg.matrix_rank(AX, tol=1e-6):
        np.testing.assert_allclose(P, np.linalg.pinv(AX, rcond=1e-10), atol=1e-6)
        assert max(penrose(AX, P)) < 1e-6


def test_icat_pinv_damped_matches_svd_formula():
    """The damped form against an SVD of M written out from the formula."""
    rng = np.random.default_rng(3)
    for _ in range(50):
        m, n = int(rng.integers(1, 7)), int(rng.integers(3, 10))
        X = rng.standard_normal((m, n)) * rng.choice([1.0, 0.05])
        a = rng.uniform(0, 1, m)
        Qb = np.linalg.qr(rng.standard_normal((n, n)))[0][:, : int(rng.integers(1, n))]
        Q = Qb @ Qb.T
        M = X.T @ np.diag(a) @ X + (np.eye(n) - Q).T @ (np.eye(n) - Q)
        U, s, Vt = np.linalg.svd(M)
        r = np.where(s <= 0.01, 0.01 * (1 + np.cos(np.pi * s / 0.01)) / 2, 0.0)
        g = np.where(s <= 1e-8, 0.0, s / (s**2 + r))
        expected = Vt.T @ np.diag(g) @ U.T @ X.T @ np.diag(a) @ np.diag(a)
        got = icat_pinv(X, a, Q, form="damped", reg_threshold=0.01, reg_max=0.01, eta=1.0)
        np.testing.assert_allclose(got, expected, atol=1e-10 * max(1, np.abs(expected).max()))


def test_spectral_maps_agree_above_threshold():
    s = np.array([0.02, 0.5, 3.0])
    add = icat_spectral_map(s, "additive", 0.01, 0.01, 0.0)
    damp = icat_spectral_map(s, "damped", 0.01, 0.01, 0.0)
    np.testing.assert_allclose(add, 1 / s)
    np.testing.assert_allclose(damp, 1 / s)


@pytest.mark.parametrize(
    "call, words",
    [
        (lambda: damped_pinv(np.eye(2), -1.0), "damping"),
        (lambda: svd_regularized_pinv(np.eye(2), 0.0, 1.0), "reg_threshold"),
        (lambda: svd_regularized_pinv(np.eye(2), 0.1, -1.0), "reg_max"),
        (lambda: icat_pinv(np.eye(2), eta=-1.0), "eta"),
        (lambda: icat_pinv(np.eye(2), [1.0]), "activation"),
        (lambda: icat_pinv(np.eye(2), None, np.eye(3)), "Q"),
        (lambda: icat_pinv(np.eye(2), form="bogus"), "reg_form"),
        (lambda: pinv(np.ones(3)), "2-D"),
        (lambda: pinv(np.array([[np.nan]])), "non-finite"),
    ],
)
def test_bad_linalg_input(call, words):
    with pytest.raises(ProblemError, match=words):
        call()
