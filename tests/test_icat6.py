"""The compiled analytic path's own finiteness test, and the unsorted eigen solver.

``Solver.solve`` skips its entry-by-entry test of ``ydot`` when the backend
proved every entry finite (``Solution._finite``). These tests make the
kernel write NaN or infinity into its output and check, against
``np.isfinite``, that a non-finite answer is never reported solved and that a
non-finite entry outside ``ydot`` (the partial answer, unused on this path)
does not fail a finite one. The kernel's eigen decomposition without the
final sort is checked against LAPACK's eigenvalues and by reconstruction.
"""

from __future__ import annotations

import numpy as np
import pytest

import tpqp
from tests.problems import split_copy
from tpqp import Status
from tpqp.problems import fuzz_case

kernels = pytest.importorskip("tpqp.kernels.analytic")


def soft_case():
    for seed in range(50):
        levels = fuzz_case("random", 6, seed).levels
        if not any(lv.hard for lv in levels):
            return levels
    raise AssertionError("no soft fuzz stack")  # pragma: no cover


def corrupt(backend, index, value):
    """Make the backend's kernel write ``value`` into ``out[index]`` after its run."""
    kernel = backend._compiled

    def spoiled(*args):
        kernel(*args)
        args[-1][index] = value

    backend._compiled = spoiled


@pytest.mark.parametrize("name", ["icat", "tp"])
@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
@pytest.mark.parametrize("split", [False, True])
def test_a_non_finite_answer_of_the_kernel_is_never_solved(name, bad, split):
    levels = soft_case()
    solver = tpqp.Solver(name, on_failure="return")
    assert solver.solve(levels).ok  # makes the buffers and binds the kernel
    n = levels[0].J.shape[1]
    corrupt(solver.backend, n - 1, bad)
    solution = solver.solve(split_copy(levels) if split else levels)
    assert not np.isfinite(solution.ydot).all()
    assert solution.status is Status.NON_FINITE and not solution.ok
    raising = tpqp.Solver(name)
    raising.solve(levels)
    corrupt(raising.backend, n - 1, bad)
    with pytest.raises(tpqp.SolverFailed, match="non"):
        raising.solve(levels)


@pytest.mark.parametrize("name", ["icat", "tp"])
def test_a_non_finite_entry_outside_ydot_falls_back_to_the_exact_test(name):
    levels = soft_case()
    solver = tpqp.Solver(name, on_failure="return")
    reference = solver.solve(levels)
    n = levels[0].J.shape[1]
    corrupt(solver.backend, n, np.inf)  # the partial answer, not ydot
    solution = solver.solve(levels)
    assert solution.status is Status.SOLVED and solution.ok
    assert np.isfinite(solution.ydot).all() and not solution._finite
    np.testing.assert_array_equal(solution.ydot, reference.ydot)
    assert reference._finite  # the clean run proved it itself


@pytest.mark.parametrize("n", [1, 2, 3, 6, 9, 13])
def test_unsorted_eigen_decomposition_against_lapack(n):
    rng = np.random.default_rng(n)
    for _ in range(40):
        B = rng.standard_normal((n, n))
        A = B @ B.T if rng.uniform() < 0.5 else B + B.T
        d = np.empty(n)
        Z = np.empty((n, n))
        ok = kernels.eigh_rows(A, np.int64(n), d, Z, np.empty(n), np.bool_(False))
        assert ok
        scale = max(1.0, np.abs(A).max())
        np.testing.assert_allclose(np.sort(d), np.linalg.eigvalsh(A), atol=1e-12 * scale)
        np.testing.assert_allclose((Z.T * d) @ Z, A, atol=1e-12 * scale)
        np.testing.assert_allclose(Z @ Z.T, np.eye(n), atol=1e-12)
