"""The nonnegative least squares of a degenerate vertex (tpqp/kernels/levelqp.py).

At a degenerate vertex the polish and the de-bias rounds look for nonnegative
multipliers over every row at a bound, ``min ||A mu - grad||, mu >= 0``
(``_nonnegative_combination``, Lawson-Hanson on an updated QR factorization).
Checked here: its answer against ``scipy.optimize.nnls`` (a second
implementation) on random tall, wide, rank-deficient, nearly dependent and
zero-column problems, with the vector in the cone of the columns and outside
it, by the residual norm (an optimum is unique in ``A mu``, not always in
``mu``) and by the KKT conditions recomputed here; the compiled twin against
the numpy reference; nearly dependent columns where the normal equations lose
every digit; and the stack-of-tasks cascade, whose vertex levels are solved by
it, against its numpy reference.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import nnls as scipy_nnls

import tpqp
from tpqp.kernels import levelqp
from tpqp.problems import stack_of_tasks

pytest.importorskip("numba")
compiled = pytest.importorskip("tpqp.kernels.levelqp_numba")
pytest.importorskip("daqp")
pytest.importorskip("quadprog")

KINDS = ("tall", "wide", "rank", "near", "zero", "vertex")


def nnls_problem(rng: np.random.Generator, kind: str, inside: bool):
    """``(A, grad, g_scale)``: an NNLS problem of one kind, ``grad`` in the cone or not.

    tall: more rows than columns; wide: more columns than rows; rank: a
    product of two thin factors (rank below both sizes); near: columns that
    differ from others by 1e-9 to 1e-13 relative; zero: some zero columns;
    vertex: the rows at a bound of a box vertex in a random subspace (``+-Z^T
    e_i`` for more box rows than free directions), as the cascade's degenerate
    vertex levels. ``g_scale`` as the callers compute it, ``1 + ||grad||_inf``.
    """
    if kind == "tall":
        p = int(rng.integers(1, 15))
        A = rng.standard_normal((p + int(rng.integers(1, 15)), p))
    elif kind == "wide":
        n = int(rng.integers(1, 15))
        A = rng.standard_normal((n, n + int(rng.integers(1, 20))))
    elif kind == "rank":
        n, p = int(rng.integers(2, 25)), int(rng.integers(2, 35))
        q = int(rng.integers(1, min(n, p)))
        A = rng.standard_normal((n, q)) @ rng.standard_normal((q, p))
    elif kind == "near":
        n, p = int(rng.integers(2, 25)), int(rng.integers(2, 20))
        A = rng.standard_normal((n, p))
        copies = rng.integers(0, p, int(rng.integers(1, p + 1)))
        near = A[:, copies] * (1.0 + 10.0 ** rng.uniform(-13, -9, copies.shape[0]))
        near += 10.0 ** rng.uniform(-13, -9) * rng.standard_normal(near.shape)
        A = np.hstack([A, near])[:, rng.permutation(p + copies.shape[0])]
    elif kind == "zero":
        n, p = int(rng.integers(1, 20)), int(rng.integers(2, 30))
        A = rng.standard_normal((n, p))
        A[:, rng.random(p) < 0.4] = 0.0
    else:  # a degenerate vertex of a box in r free directions
        n = int(rng.integers(2, 28))
        Z = np.linalg.qr(rng.standard_normal((n + int(rng.integers(1, 6)), n)))[0]
        sides = rng.choice([-1.0, 1.0], Z.shape[0])
        A = (Z * sides[:, None]).T
    p = A.shape[1]
    if inside:  # a nonnegative combination of some of the columns
        weights = np.abs(rng.standard_normal(p)) * (rng.random(p) < 0.6)
        grad = A @ weights
    else:
        grad = rng.standard_normal(A.shape[0]) * 10.0 ** rng.uniform(-2, 2)
    # C-contiguous, as the callers build it (one compiled signature)
    return np.ascontiguousarray(A), grad, 1.0 + np.abs(grad).max()


def problems(count: int, seed: int):
    rng = np.random.default_rng(seed)
    for t in range(count):
        yield nnls_problem(rng, KINDS[t % len(KINDS)], bool((t // len(KINDS)) % 2))


def kkt_tolerance(A, grad, g_scale):
    """How far from the KKT conditions an NNLS answer computed in floating point may be.

    The dual ``A^T (grad - A mu)`` of a column not in the answer is at most
    ``1e-12 g_scale`` (the entry threshold), or ``1e-12 ||a_j|| ||resid||`` for
    a column within ``1e-12`` of the span of the passive ones (refused as
    dependent); a passive column's dual is round-off of the least squares,
    ``||a_j|| g_scale`` times a few hundred ``eps``.
    """
    col = np.linalg.norm(A, axis=0)
    return 1e-12 * g_scale + 1e-12 * col * np.linalg.norm(grad) + 1e-13 * col * g_scale


def test_nnls_matches_scipy_on_2400_problems():
    """KKT recomputed, the objective against scipy's answer by convexity, and the
    residual norm equal to scipy's where the optimum is well posed."""
    gaps = {kind: 0.0 for kind in KINDS}
    for t, (A, grad, g_scale) in enumerate(problems(2400, 0)):
        kind = KINDS[t % len(KINDS)]
        p = A.shape[1]
        mu, resid = levelqp._nonnegative_combination(A, grad, g_scale, np.int64(3 * p + 3))
        assert mu.shape == (p,) and (mu >= 0.0).all()
        np.testing.assert_allclose(resid, grad - A @ mu, rtol=0, atol=1e-12 * g_scale)
        # KKT: dual <= 0 off the support, = 0 on it (to the tolerance above)
        dual = A.T @ (grad - A @ mu)
        tol = kkt_tolerance(A, grad, g_scale)
        assert (dual <= tol).all()
        assert (np.abs(dual[mu > 0.0]) <= tol[mu > 0.0]).all()
        # scipy's answer (its residual recomputed: it reports a wrong norm on some
        # rank-deficient problems) is no better than convexity allows:
        # 1/2 ||r||^2 - 1/2 ||r*||^2 <= dual . (mu* - mu)
        ref = scipy_nnls(A, grad, maxiter=50 * p + 50)[0]
        ref_resid = grad - A @ ref
        excess = 0.5 * (resid @ resid - ref_resid @ ref_resid) - dual @ (ref - mu)
        assert excess <= 1e-13 * g_scale**2, (t, kind, excess)
        gaps[kind] = max(gaps[kind], abs(np.linalg.norm(resid) - np.linalg.norm(ref_resid)))
    # the same residual norm where the optimum is well posed (random columns: the
    # support's least squares well conditioned; near-dependent and rank-deficient
    # columns stop at the dual threshold, scipy goes on)
    for kind in ("tall", "wide", "zero", "vertex"):
        assert gaps[kind] <= 1e-12, (kind, gaps)


def test_nnls_columns_leave_and_round_off_duals_are_refused(monkeypatch):
    """The two update paths run: columns leave the factorization (Givens downdates),
    and on columns of norms up to 1e8 (a dual of round-off above the entry
    threshold: a column in the span of the passive ones, or of a coefficient that
    would not be positive) columns are refused; the answer stays the optimum."""
    drops = []
    original = levelqp._drop_column

    def counted(*args):
        drops.append(args[0])
        return original(*args)

    monkeypatch.setattr(levelqp, "_drop_column", counted)
    rng = np.random.default_rng(5)
    refused = 0
    for t in range(600):
        A, grad, g_scale = nnls_problem(rng, ("vertex", "wide", "tall")[t % 3], bool(t % 2))
        A = A * 10.0 ** rng.uniform(0, 8, A.shape[1])
        p = A.shape[1]
        mu, resid = levelqp._nonnegative_combination(A, grad, g_scale, np.int64(3 * p + 3))
        dual = A.T @ resid
        # a column off the support with a dual over the entry threshold was refused
        refused += int(((mu == 0.0) & (dual > 1e-12 * g_scale)).sum())
        ref = scipy_nnls(A, grad, maxiter=50 * p + 50)[0]
        gap = np.linalg.norm(resid) - np.linalg.norm(grad - A @ ref)
        assert (mu >= 0.0).all() and gap <= 1e-12 * g_scale
    assert len(drops) > 20
    assert refused > 20


def test_nearly_dependent_columns_keep_their_digits():
    """Two columns at an angle ``eps`` in the answer: the coefficients to
    ``cond(A_P) eps_mach ~ 1e-16 / eps`` (the QR's accuracy); the normal equations
    of those columns, of condition ``1 / eps^2``, lose twice the digits."""
    rng = np.random.default_rng(3)
    functions = (levelqp._nonnegative_combination, compiled._globals["_nonnegative_combination"])
    for eps in (1e-3, 1e-4, 1e-5):
        for _ in range(50):
            a = rng.standard_normal(6)
            d = rng.standard_normal(6)
            d -= (d @ a) / (a @ a) * a
            d *= eps * np.linalg.norm(a) / np.linalg.norm(d)
            A = np.column_stack([a, a + d, rng.standard_normal((6, 2))])
            weights = np.array([1.0, 2.0, 0.5, 0.0])
            grad = A @ weights
            g_scale = 1.0 + np.abs(grad).max()
            for function in functions:
                mu, resid = function(A, grad, g_scale, np.int64(15))
                np.testing.assert_allclose(mu, weights, rtol=0, atol=1e-14 / eps)
                assert np.abs(resid).max() <= 1e-14 * g_scale


def test_no_column_enters_with_outer_zero_and_the_cap_holds():
    A = np.eye(3)
    grad = np.array([1.0, 2.0, 3.0])
    mu, resid = levelqp._nonnegative_combination(A, grad, 4.0, np.int64(0))
    assert (mu == 0.0).all() and (resid == grad).all()
    # at most two columns enter: the two of largest dual
    mu, resid = levelqp._nonnegative_combination(A, grad, 4.0, np.int64(2))
    np.testing.assert_allclose(mu, [0.0, 2.0, 3.0], rtol=0, atol=1e-15)
    np.testing.assert_allclose(resid, [1.0, 0.0, 0.0], rtol=0, atol=1e-15)


def test_compiled_nnls_matches_the_numpy_reference():
    function = compiled._globals["_nonnegative_combination"]
    for A, grad, g_scale in problems(2400, 2):
        p = A.shape[1]
        outer = np.int64(3 * p + 3)
        mu, resid = levelqp._nonnegative_combination(A, grad, g_scale, outer)
        mu_c, resid_c = function(A, grad, g_scale, outer)
        # the same residual; the same coefficients where the columns are well
        # conditioned (a tall random A: its support's least squares are unique)
        np.testing.assert_allclose(resid_c, resid, rtol=0, atol=1e-12 * g_scale)
        if A.shape[0] > p and np.linalg.cond(A) < 1e6:
            np.testing.assert_allclose(mu_c, mu, rtol=0, atol=1e-10 * (1 + np.abs(mu).max()))


# qp_calls of the compiled cascades on stack_of_tasks(0..19), recorded before the
# incremental NNLS: the vertex levels' certificates, hence their rounds, are the same.
# hqp on seeds 6, 11 and 13: one round fewer on the box level (2, was 3) since the
# compiled polish and rounds solve their triangular systems by substitution, not a
# pivoted LU: along the directions only epsilon curves that level's QP a round's step
# is round-off over epsilon, so whether a round still moves the point by more than the
# 1e-14 that counts as settled is round-off; the lower levels fix those directions and
# the answer is the numpy cascade's to 1e-10 (asserted below)
QP_CALLS = {
    "hqp": [12, 12, 13, 12, 14, 12, 12, 13, 13, 12, 12, 12, 13, 12, 12, 12, 12, 12, 13, 12],
    "hqp-daqp": [12, 12, 13, 12, 14, 12, 13, 12, 13, 12, 12, 12, 13, 13, 12, 12, 12, 12, 13, 12],
    "hqp-quadprog": [
        12,
        12,
        13,
        12,
        14,
        12,
        12,
        13,
        13,
        12,
        12,
        13,
        13,
        13,
        12,
        12,
        12,
        12,
        13,
        12,
    ],
}


@pytest.mark.parametrize("backend", sorted(QP_CALLS))
def test_stack_of_tasks_vertex_levels_match_the_numpy_cascade(backend):
    """Levels 2-4 of the stack of tasks are degenerate vertices, solved by the compiled
    active set and its NNLS; the whole answer matches the numpy cascade's."""
    fast = tpqp.Solver(backend, on_failure="return", separable=False)
    fast.backend.warmup()  # compiled (or loaded) before the first solve's time limit
    reference = tpqp.Solver(backend, kernel="numpy", on_failure="return", separable=False)
    solver = backend.removeprefix("hqp-") if backend != "hqp" else "active-set"
    vertex = "qp:active-set" if backend == "hqp" else "qp:active-set (degenerate vertex start)"
    for seed in range(20):
        levels = stack_of_tasks(seed)
        a, b = fast.solve(levels), reference.solve(levels)
        assert a.status is tpqp.Status.SOLVED and b.status is tpqp.Status.SOLVED
        np.testing.assert_allclose(a.ydot, b.ydot, rtol=0, atol=1e-10)
        assert a.extras["paths"] == [f"qp:{solver}"] * 2 + [vertex] * 3
        assert a.qp_calls == QP_CALLS[backend][seed]


def vertex_level_qps():
    """The level QPs the numpy cascade polishes on stack_of_tasks(0..4): ``(qp, x)``
    with the solver's answer ``x`` (levels 2-4 are degenerate vertices)."""
    from tpqp.backends import hqp_

    captured = []
    original = hqp_.HierarchicalQP._polished

    def spy(self, state, k, qp, x, solver):
        if k is not None:
            captured.append((qp, np.array(x, dtype=float)))
        return original(self, state, k, qp, x, solver)

    hqp_.HierarchicalQP._polished = spy
    try:
        solver = tpqp.Solver("hqp-daqp", kernel="numpy", on_failure="return")
        for seed in range(5):
            solver.solve(stack_of_tasks(seed))
    finally:
        hqp_.HierarchicalQP._polished = original
    return captured


def test_the_rounds_take_the_polish_certificate_only_for_the_same_problem(monkeypatch):
    """``polish_level`` hands the polish's NNLS answer at a degenerate vertex to the
    de-bias rounds when their NNLS is the same problem: the same answer, bit for
    bit, as the polish and the rounds each solving theirs, one NNLS fewer per
    vertex level; and the compiled twin the same to round-off (its cost; its point
    where the QP's Hessian is well conditioned)."""
    calls = []
    original = levelqp._nonnegative_combination

    def counted(A, grad, g_scale, outer):
        calls.append(A.shape)
        return original(A, grad, g_scale, outer)

    qps = vertex_level_qps()
    monkeypatch.setattr(levelqp, "_nonnegative_combination", counted)
    eps, act_tol = 1e-10, 1e-5
    saved = 0
    for qp, answer in qps:
        H, f, C, lo, hi, x0 = qp.H, qp.f, qp.C, qp.lo, qp.hi, qp.x0
        iterations = np.int64(20 * (C.shape[0] + H.shape[0]) + 20)
        for x, rounds in ((x0, np.int64(0)), (answer, np.int64(8))):
            del calls[:]
            one = levelqp.polish_level(
                H, f, C, lo, hi, x, x0, act_tol, rounds, iterations, eps, qp.r
            )
            together = len(calls)
            del calls[:]
            xp, code, used, active = levelqp.polish_qp(
                H, f, C, lo, hi, x, x0, act_tol, rounds, iterations
            )
            more = 0
            if code in levelqp.POLISH_EXACT:
                xp, more, rounds_solved, _a = levelqp.unbias_level(
                    H, f, C, lo, hi, xp, x0, act_tol, eps, qp.r
                )
            separate = len(calls)
            np.testing.assert_array_equal(one[0], xp)
            assert one[1:4] == (code, used + more, active)
            assert together <= separate
            saved += separate - together
            twin = compiled.polish_level(
                H, f, C, lo, hi, x, x0, act_tol, rounds, iterations, eps, qp.r
            )
            # the point where the QP fixes it (the box level's H has condition 1e10:
            # its point to ~1e-6, its cost to round-off)
            assert tuple(twin[1:]) == tuple(one[1:])
            cost = qp.cost(one[0])
            assert abs(qp.cost(twin[0]) - cost) <= 1e-12 * (1.0 + abs(cost))
            if np.linalg.cond(H) < 1e6:
                np.testing.assert_allclose(twin[0], one[0], rtol=0, atol=1e-12)
    # the vertex levels of 5 stacks, from x0 and from daqp's answer
    assert saved >= 15
