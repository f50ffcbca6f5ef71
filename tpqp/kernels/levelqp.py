r"""The level QP of the hierarchical-QP cascade and its exact polish (numpy reference).

A level QP is

.. math::

    \min_x \tfrac12 x^T H x + f^T x \quad \text{s.t.} \quad lo \le C x \le hi

in ``x = [z; w_I]``: ``z`` the coordinates of the step in the free subspace
(``ydot = y + Z z``), ``w_I`` one slack per inequality row of the level.

**Polish.** An answer ``x~`` of any QP solver is made exact the way OSQP's
polish does: the rows within a small distance of a bound are taken as
equalities (the working set ``W``), the equality-constrained problem

.. math::

    \min_x \tfrac12 x^T H x + f^T x \quad \text{s.t.} \quad C_W x = b_W

is solved exactly by the null-space method (a Householder QR of ``C_W^T``,
updated when one row enters or leaves the working set), and the working
set is corrected (a violated inactive row added, the worst wrong-signed
multiplier dropped) for a few rounds until the KKT conditions hold:

- every row holds, ``lo - t_p <= C x <= hi + t_p`` with
  ``t_p = 1e-9 (1 + ||C_i|| (1 + ||x||_inf)) (1 + |bound|)``;
- ``H x + f = C_W^T lambda`` with ``lambda_i >= -t_d`` on rows at their lower
  bound and ``lambda_i <= t_d`` on rows at their upper bound,
  ``t_d = 1e-10 (1 + ||H x||_inf + ||f||_inf)`` (the regularization
  ``epsilon ||z||^2`` alone gives multipliers of about ``epsilon ||z||``).

At a degenerate vertex (more rows at a bound than independent ones) the
multipliers of the independent subset may have a wrong sign while
nonnegative ones exist on all the rows at a bound: those are looked for by
nonnegative least squares (Lawson-Hanson) before the working set is changed.
A point that satisfies them is the optimum of the convex QP (to round-off):
it is rejected only if the solver's point is within round-off of every row
and cheaper by more than ``t_c`` plus ``sum_i |lambda_i| v_i``, where ``v_i``
is how far that point leaves working row ``i`` (the Lagrangian bound on what
leaving the rows can gain; large at an ill-conditioned vertex).
If the working set does not settle (degenerate vertices), a primal
active-set method from a known feasible point finishes the job under the
same checks. Otherwise the solver's answer is not certified.

**De-bias rounds.** The level QP carries ``epsilon ||z||^2`` only to be
strictly convex; proximal rounds ``f - epsilon [z_j; 0]`` remove its bias
(:func:`unbias_level`). Each round is a QP whose working set is almost surely
that of the exact answer it starts from, so the rounds are solved on that
working set with one factorization (:func:`working_set_rounds`): the
equality-constrained step is a matrix-vector product per round, then the
round's point is certified (every row on its bounds to round-off, the working
rows' multipliers of the right sign, stationarity). A round that fails a check
(the working set changed) is solved in full by the polish instead.

This module imports numpy only; :mod:`tpqp.kernels.levelqp_numba` compiles the
same functions.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "LevelQP",
    "POLISH_CODES",
    "POLISH_EXACT",
    "polish_level",
    "polish_qp",
    "qp_cost",
    "unbias_level",
    "working_set_rounds",
]

#: outcome codes of :func:`polish_qp`
POLISH_OK = 0
POLISH_INFEASIBLE = 1
POLISH_MULTIPLIERS = 2
POLISH_COST = 3
POLISH_MAX_ROUNDS = 4
POLISH_SINGULAR = 5
POLISH_ACTIVE_SET = 6
POLISH_MAX_ITER = 7
POLISH_CODES = {
    POLISH_OK: "polished",
    POLISH_INFEASIBLE: "rejected: polished point infeasible",
    POLISH_MULTIPLIERS: "rejected: multiplier of the wrong sign",
    POLISH_COST: "rejected: polished cost larger",
    POLISH_MAX_ROUNDS: "rejected: working set did not settle",
    POLISH_SINGULAR: "rejected: singular reduced Hessian",
    POLISH_ACTIVE_SET: "exact: primal active set from the feasible start",
    POLISH_MAX_ITER: "rejected: primal active set did not finish",
}
#: outcomes that are an exact, KKT-checked optimum
POLISH_EXACT = (POLISH_OK, POLISH_ACTIVE_SET)


@dataclass
class LevelQP:
    """One level's QP of the cascade, inspectable and solvable by any QP solver.

    Attributes:
        H: cost Hessian, shape (r + m_I, r + m_I), positive definite.
        f: cost gradient at 0, shape (r + m_I,).
        C: constraint rows, shape (m_C, r + m_I): the held rows of higher
            levels in ``z`` (``G Z``, slack columns 0), then this level's
            inequality rows ``J_I Z z - w_I``.
        lo: lower bounds of ``C x``, shape (m_C,), ``-inf`` allowed.
        hi: upper bounds of ``C x``, shape (m_C,), ``+inf`` allowed.
        x0: a feasible point: ``z = 0`` with the rows' current slack.
        y: the cascade's current point, shape (n,).
        Z: orthonormal basis of the free subspace, shape (n, r).
        level: index of the level in the hierarchy (None: the final
            minimum-norm step).
        held: number of held rows (the first ``held`` rows of ``C``).
    """

    H: NDArray[np.float64]
    f: NDArray[np.float64]
    C: NDArray[np.float64]
    lo: NDArray[np.float64]
    hi: NDArray[np.float64]
    x0: NDArray[np.float64]
    y: NDArray[np.float64]
    Z: NDArray[np.float64]
    level: int | None = None
    held: int = 0

    @property
    def r(self) -> int:
        """Dimension of the free subspace (the first ``r`` entries of ``x``)."""
        return int(self.Z.shape[1])

    @property
    def slack_rows(self) -> int:
        """Number of this level's inequality rows (the slack variables)."""
        return int(self.H.shape[0]) - self.r

    def ydot(self, x: NDArray[np.float64]) -> NDArray[np.float64]:
        """The control vector of a QP answer: ``ydot = y + Z x[:r]``, shape (n,)."""
        return self.y + self.Z @ x[: self.r]

    def slack(self, x: NDArray[np.float64]) -> NDArray[np.float64]:
        """The slack part ``w_I = x[r:]`` of a QP answer, shape (m_I,)."""
        return x[self.r :]

    def cost(self, x: NDArray[np.float64]) -> float:
        """``1/2 x^T H x + f^T x``."""
        return qp_cost(self.H, self.f, x)

    def to_qpsolvers(self):
        """The same QP as a :class:`qpsolvers.Problem` (rows split into ``G x <= h``)."""
        import qpsolvers

        upper, lower = np.isfinite(self.hi), np.isfinite(self.lo)
        G = np.vstack([self.C[upper], -self.C[lower]])
        h = np.concatenate([self.hi[upper], -self.lo[lower]])
        if not h.size:
            return qpsolvers.Problem(self.H, self.f)
        return qpsolvers.Problem(self.H, self.f, G, h)


def qp_cost(H: NDArray[np.float64], f: NDArray[np.float64], x: NDArray[np.float64]) -> float:
    """``1/2 x^T H x + f^T x``."""
    return float(0.5 * (x @ (H @ x)) + f @ x)


def _working_set_qr(C, order, c_norm, side):
    """Householder QR of the working-set rows ``C[order]^T``, dependent rows left out.

    The rows are taken in ``order``; a row whose part outside the span of the
    rows already taken is at most ``1e-10 ||C_i||`` is dependent: it leaves the
    working set (``side[i] = 0``, checked as an inactive row), and so do the
    rows beyond ``n`` independent ones. ``C_W^T = Q [R; 0]`` with
    ``Q = H_0 ... H_{k-1}``, ``H_j = I - tau_j v_j v_j^T`` (``v_j`` zero before
    entry ``j``).

    Returns:
        ``(k, rows, R, V, tau)``: the number of independent rows, their indices
        in ``C`` (shape (k,)), ``R`` (upper triangular, its leading k x k
        block), the Householder vectors as rows of ``V`` (shape (n, n)) and
        their ``tau`` (shape (n,)).
    """
    n = C.shape[1]
    p = order.shape[0]
    A = np.zeros((p, n))
    for t in range(p):
        A[t] = C[order[t]]
    V = np.zeros((n, n))
    tau = np.zeros(n)
    R = np.zeros((n, n))
    rows = np.zeros(n, dtype=np.int64)
    k = np.int64(0)  # not a literal 0: see the note on counters below
    for t in range(p):
        i = order[t]
        if k >= n:
            side[i] = 0
            continue
        a = A[t]
        nr = np.sqrt(a[k:] @ a[k:])
        if nr <= 1e-10 * c_norm[i]:
            side[i] = 0  # dependent
            continue
        alpha = -nr if a[k] >= 0.0 else nr
        w = V[k]
        w[k:] = a[k:]
        w[k] -= alpha
        tau[k] = 2.0 / (w[k:] @ w[k:])
        R[:k, k] = a[:k]
        R[k, k] = alpha
        rows[k] = i
        if t + 1 < p:  # the remaining rows: A_rest <- A_rest H_k
            _reflect_rows(A[t + 1 :], w, tau[k], k)
        k += 1
    return k, rows[:k], R, V, tau


def _append_row(c, i, c_norm, Q, R, rows, k):
    """Append row ``c = C[i]`` to the factors ``C_W^T = Q [R; 0]`` of ``k`` rows.

    If its part outside the span of the working set, ``Q2^T c``, is larger than
    ``1e-10 ||c||`` (the independence test of :func:`_working_set_qr`), the
    reflection ``P = I - tau w w^T`` (of the trailing ``n - k`` coordinates)
    that maps ``Q2^T c`` to ``alpha e_1`` is applied to ``Q2`` (``Q2 <- Q2 P``),
    ``R`` gains the column ``[Q1^T c; alpha]`` and ``rows`` the index ``i``, in
    place.

    Returns:
        ``(appended, w, tau)``: False if the row is dependent (nothing
        changed); the reflection's ``w`` (shape (n - k,)) and ``tau``.
    """
    n = Q.shape[0]
    v = Q.T @ c
    w = np.zeros(n)
    nr = np.sqrt(v[k:] @ v[k:])
    if nr <= 1e-10 * c_norm[i]:
        return False, w[k:], 0.0
    alpha = -nr if v[k] >= 0.0 else nr
    w[k:] = v[k:]
    w[k] -= alpha
    tau = 2.0 / (w[k:] @ w[k:])
    _reflect_rows(Q, w, tau, k)
    R[:k, k] = v[:k]
    R[k, k] = alpha
    rows[k] = i
    return True, w[k:], tau


def _drop_row(j, H, Q, R, rows, k, Hr):
    """Remove the row in place ``j`` of the ``k`` factored ones, in place.

    Column ``j`` of ``R`` is deleted and the Hessenberg rest made triangular
    again by Givens rotations of rows ``(i, i + 1)``, ``i = j..k-2``, applied to
    the same columns of ``Q``; the last column of ``Q1`` joins ``Q2`` in front.

    Returns:
        The reduced Hessian of the new ``Q2`` (its old block ``Hr`` bordered
        by the new column's row), shape (n - k + 1, n - k + 1).
    """
    n = Q.shape[0]
    for i in range(j, k - 1):
        R[:, i] = R[:, i + 1]
        rows[i] = rows[i + 1]
    R[:, k - 1] = 0.0
    for i in range(j, k - 1):
        a, b = R[i, i], R[i + 1, i]
        r = np.sqrt(a * a + b * b)
        if r == 0.0:
            continue
        c, s = a / r, b / r
        ri = R[i, i : k - 1].copy()
        rn = R[i + 1, i : k - 1].copy()
        R[i, i : k - 1] = c * ri + s * rn
        R[i + 1, i : k - 1] = c * rn - s * ri
        R[i + 1, i] = 0.0
        qi = Q[:, i].copy()
        qn = Q[:, i + 1].copy()
        Q[:, i] = c * qi + s * qn
        Q[:, i + 1] = c * qn - s * qi
    q = np.ascontiguousarray(Q[:, k - 1])
    h = H @ q
    border = np.ascontiguousarray(Q[:, k:]).T @ h
    out = np.zeros((n - k + 1, n - k + 1))
    out[0, 0] = q @ h
    out[0, 1:] = border
    out[1:, 0] = border
    out[1:, 1:] = Hr
    return out


def _reflect_symmetric(S, w, tau):
    """``S <- P S P`` in place, ``P = I - tau w w^T``, ``S`` symmetric."""
    y = tau * (S @ w)
    q = y - (0.5 * tau * (w @ y)) * w
    S -= np.outer(w, q) + np.outer(q, w)


def _q_matrix(V, tau, k, n):
    """The orthogonal factor ``Q = H_0 ... H_{k-1}`` of :func:`_working_set_qr`, shape (n, n).

    Accumulated on the identity from the last reflection: the first ``j``
    columns of ``H_{j+1} ... H_{k-1}`` are still unit vectors, which ``H_j``
    (zero before entry ``j``) leaves as they are, so ``H_j`` is applied to
    columns ``j..n-1`` only (two thirds of the work of ``Q I``).
    """
    Q = np.eye(n)
    for j in range(k - 1, -1, -1):
        _reflect_columns(Q[:, j:], V[j], tau[j], j)
    return Q


def _reflect_rows(X, w, tau, start):
    """``X <- X (I - tau w w^T)`` in place, ``w`` zero before entry ``start``."""
    X[:, start:] -= np.outer(tau * (X[:, start:] @ w[start:]), w[start:])


def _reflect_columns(X, w, tau, start):
    """``X <- (I - tau w w^T) X`` in place, ``w`` zero before entry ``start``."""
    X[start:] -= np.outer(w[start:], tau * (w[start:] @ X[start:]))


def _transpose_times(X, a, out):
    """``out <- X^T a`` in place, ``X`` of shape (n, q), ``out`` of shape (q,)."""
    out[:] = X.T @ a


def _residual(A, mu, b, out):
    """``out <- b - A mu`` in place."""
    out[:] = b - A @ mu


def _tail_dual(T, qb, k, out):
    """``out <- T[k:]^T qb[k:]`` in place (the NNLS dual at a least-squares point)."""
    out[:] = T[k:].T @ qb[k:]


def _passive_solve(T, cols, qb, k, out):
    """``out[:k] <- R^-1 qb[:k]``, ``R[i, q] = T[i, cols[q]]`` upper triangular.

    (LU of a triangular matrix is the matrix itself: the same substitution as
    the compiled twin's loop.)
    """
    if k:
        out[:k] = np.linalg.solve(T[:k][:, cols[:k]], qb[:k])


def _row_norms(C):
    """The Euclidean norm of each row of ``C``, shape (m,)."""
    return np.sqrt((C * C).sum(axis=1))


def _qt_times(V, tau, k, g):
    """``(Q^T g)[:k]``, ``Q = H_0 ... H_{k-1}`` of :func:`_working_set_qr` (never formed).

    The reflections applied to ``g`` in turn, ``H_0`` first: ``k n`` products
    instead of the ``k n^2`` of forming ``Q``.
    """
    n = g.shape[0]
    v = g.copy()
    for j in range(k):
        d = 0.0
        for i in range(j, n):
            d += V[j, i] * v[i]
        d *= tau[j]
        for i in range(j, n):
            v[i] -= d * V[j, i]
    return v[:k]


def _change(a, b):
    """``(max_i |a_i - b_i|, max_i |a_i|)`` (0 for empty vectors)."""
    step = 0.0
    size = 0.0
    for i in range(a.shape[0]):
        step = max(step, abs(a[i] - b[i]))
        size = max(size, abs(a[i]))
    return step, size


def _r_solve(R, k, b):
    """``R[:k, :k]^-1 b``, ``R`` upper triangular, shape (k,).

    (LU of an upper triangular matrix is the matrix itself: the back
    substitution of the compiled twin's loop.)
    """
    if not k:
        return np.zeros(0)
    return np.linalg.solve(np.ascontiguousarray(R[:k, :k]), b)


def _rt_solve(R, k, b):
    """``R[:k, :k]^-T b``, ``R`` upper triangular, shape (k,).

    (The compiled twin: forward substitution on the transpose, never formed.)
    """
    if not k:
        return np.zeros(0)
    return np.linalg.solve(np.ascontiguousarray(R[:k, :k].T), b)


def _cholesky(A):
    """The lower Cholesky factor of ``A`` and whether ``A`` is positive definite.

    LAPACK's ``potrf`` in both kernels (compiled, the same source): the rounds
    solve with it three times, so a factor of other round-off (a loop's) moves
    their point by ``cond(H)`` times that, past what the kernels' agreement
    allows on a well-conditioned level.

    Returns:
        ``(L, ok)``: ``A = L L^T`` (shape (p, p)) and True, or an unspecified
        ``L`` and False when a pivot is not positive.
    """
    try:
        return np.linalg.cholesky(A), True
    except Exception:  # not positive definite (numba catches Exception only)
        return np.zeros((0, 0)), False


def _cholesky_solve(L, b):
    """``(L L^T)^-1 b`` by two triangular solves, ``L`` lower triangular."""
    if not b.shape[0]:
        return np.zeros(0)
    return np.linalg.solve(L.T, np.linalg.solve(L, b))


def _drop_column(q, T, cols, qb, k):
    """Remove the passive column in place ``q`` of the ``k`` factored ones, in place.

    ``T = Q^T A`` and ``qb = Q^T b`` (the passive columns of ``T`` are ``R``):
    column ``q`` leaves the order ``cols``, and the Hessenberg rest is made
    triangular again by Givens rotations of rows ``(i, i + 1)``,
    ``i = q..k-2``, of every column of ``T`` and of ``qb``.
    """
    for i in range(q, k - 1):
        cols[i] = cols[i + 1]
    for i in range(q, k - 1):
        j = cols[i]
        a, b = T[i, j], T[i + 1, j]
        h = np.sqrt(a * a + b * b)
        c, s = a / h, b / h  # h > 0: the columns were independent
        for col in range(T.shape[1]):
            ti, tn = T[i, col], T[i + 1, col]
            T[i, col] = c * ti + s * tn
            T[i + 1, col] = c * tn - s * ti
        bi, bn = qb[i], qb[i + 1]
        qb[i] = c * bi + s * bn
        qb[i + 1] = c * bn - s * bi
        T[i + 1, j] = 0.0


def _nonnegative_combination(A, grad, g_scale, outer):
    r"""Nonnegative least squares ``min ||A mu - grad||, mu >= 0`` (Lawson-Hanson).

    At most ``outer`` columns enter the passive set ``P`` (0: ``mu = 0``), the
    one of largest dual ``(A^T (grad - A mu))_j > 1e-12 g_scale`` first. As in
    Lawson and Hanson's own NNLS, the orthogonal factorization of the passive
    columns, ``Q^T A_P = [R; 0]``, is kept by transforming all of ``A`` and
    ``grad`` in place, ``T = Q^T A``, ``Q^T grad`` (``Q`` never formed): a
    column that enters is one Householder reflection of the trailing rows, one
    that leaves Givens rotations of two rows; at a least-squares point the dual
    of a column is ``T[k:, j] . (Q^T grad)[k:]``. Never the normal equations,
    whose condition number is that of ``A_P`` squared (the passive columns at
    a degenerate vertex are nearly dependent). A column whose part outside the
    span of ``A_P`` is at most ``1e-12`` of its norm (a dependent one,
    round-off for the factorization), or whose least-squares coefficient would
    not be positive (the dual's sign is round-off), does not enter; the next
    largest dual is tried. Columns whose coefficient reaches ``1e-15 g_scale``
    on the way to a least-squares point leave, at most ``3 p + 3`` times per
    entering column (past that, the dual is computed from ``grad - A mu``).

    Args:
        A: the columns, shape (n, p).
        grad: the vector to combine, shape (n,).
        g_scale: the scale of ``grad`` (the dual and drop thresholds).
        outer: the most columns that may enter.

    Returns:
        ``(mu, resid)``: ``mu >= 0`` (shape (p,)) and ``resid = grad - A mu``.
    """
    n, p = A.shape
    mu = np.zeros(p)
    resid = grad.copy()
    passive = np.zeros(p, dtype=np.bool_)
    refused = np.zeros(p, dtype=np.int64)  # 1 + the outer iteration that refused a column
    wdual = np.zeros(p)
    a_norm = np.sqrt((A * A).sum(axis=0))
    T = A.copy()  # Q^T A: its passive columns are R (in the order cols)
    qg = grad.copy()  # Q^T grad
    cols = np.zeros(n, dtype=np.int64)
    w = np.zeros(n)
    z = np.zeros(n)
    k = np.int64(0)
    at_ls = True  # mu is the least-squares point of the passive columns
    for t in range(outer):
        if at_ls:
            _tail_dual(T, qg, k, wdual)
        else:
            _residual(A, mu, grad, resid)
            _transpose_times(A, resid, wdual)
        entered = False
        while not entered:
            best, jbest = 1e-12 * g_scale, -1
            for j in range(p):
                if not passive[j] and refused[j] != t + 1 and wdual[j] > best:
                    best, jbest = wdual[j], j
            if jbest < 0:
                break
            refused[jbest] = t + 1
            if k >= n:
                continue
            tail = 0.0
            for i in range(k, n):
                tail += T[i, jbest] * T[i, jbest]
            tail = np.sqrt(tail)
            if tail <= 1e-12 * a_norm[jbest]:
                continue  # dependent on the passive columns
            # the reflection P = I - tau w w^T of the trailing rows that maps
            # T[k:, j] to alpha e_1; the new coefficient is (P Q^T grad)[k] / alpha
            vk = T[k, jbest]
            alpha = -tail if vk >= 0.0 else tail
            wq = 0.0
            for i in range(k, n):
                w[i] = T[i, jbest]
                wq += w[i] * qg[i]
            w[k] -= alpha
            wq -= alpha * qg[k]
            tau = 1.0 / (tail * (tail + abs(vk)))  # 2 / ||w||^2
            if (qg[k] - tau * w[k] * wq) / alpha <= 0.0:
                continue
            _reflect_columns(T, w, tau, k)  # T <- P T on the trailing rows
            for i in range(k, n):
                qg[i] -= tau * wq * w[i]
                T[i, jbest] = 0.0
            T[k, jbest] = alpha
            cols[k] = jbest
            passive[jbest] = True
            k += 1
            entered = True
        if not entered:
            break
        at_ls = False
        for _inner in range(3 * p + 3):
            _passive_solve(T, cols, qg, k, z)
            positive = True
            for q in range(k):
                positive = positive and z[q] > 0.0
            if positive:
                for q in range(k):
                    mu[cols[q]] = z[q]
                at_ls = True
                break
            # step from mu towards z until a coefficient reaches 0; those leave
            step = 1.0
            for q in range(k):
                if z[q] <= 0.0:
                    j = cols[q]
                    step = min(step, mu[j] / (mu[j] - z[q]))
            for q in range(k):
                j = cols[q]
                mu[j] += step * (z[q] - mu[j])
            for q in range(k - 1, -1, -1):
                j = cols[q]
                if mu[j] <= 1e-15 * g_scale:
                    mu[j] = 0.0
                    passive[j] = False
                    _drop_column(q, T, cols, qg, k)
                    k -= 1
    _residual(A, mu, grad, resid)
    return mu, resid


def _bound_sides(Cx, lo, hi, act_tol):
    """The rows at a bound at a point with row values ``Cx``.

    ``side[i]``: ``-1`` at the lower bound (an equality row always), ``+1`` at
    the upper bound, ``0`` free; a row is at a bound within
    ``act_tol * (1 + |bound|)``, the nearer one when both are.
    """
    m = Cx.shape[0]
    side = np.zeros(m, dtype=np.int64)
    for i in range(m):
        dl = Cx[i] - lo[i]
        du = hi[i] - Cx[i]
        if lo[i] == hi[i]:
            side[i] = -1
        elif np.isfinite(lo[i]) and dl <= act_tol * (1.0 + abs(lo[i])) and dl <= du:
            side[i] = -1
        elif np.isfinite(hi[i]) and du <= act_tol * (1.0 + abs(hi[i])):
            side[i] = 1
    return side


def polish_qp(H, f, C, lo, hi, x, x0, act_tol, max_rounds, max_iter):
    """Polish a QP answer on its active set (see the module docstring and :func:`_polish`).

    Returns:
        ``(x_p, code, iterations, active)``: the polished point (``x`` itself
        if rejected), the outcome code (:data:`POLISH_CODES`), the rounds and
        iterations used, and the number of rows in the final working set.
    """
    xp, code, total, k, _cert = _polish(H, f, C, lo, hi, x, x0, act_tol, max_rounds, max_iter)
    return xp, code, total, k


def _polish(H, f, C, lo, hi, x, x0, act_tol, max_rounds, max_iter):
    """Polish a QP answer on its active set (see the module docstring).

    Phase 1 corrects the working set guessed at the solver's answer ``x`` for
    at most ``max_rounds`` rounds. If it does not settle (degenerate active
    sets: more active rows than freedom, cycling between dependent rows) and a
    feasible point ``x0`` is given, phase 2 runs a primal active-set method
    from ``x0`` (Nocedal and Wright, Algorithm 16.3: the equality-constrained
    step on the working set, a ratio test that adds the first blocking row, the
    most wrong-signed multiplier dropped at a stationary point), which ends at
    a point that meets the same KKT conditions.

    Each iteration solves the equality-constrained problem on the working set
    by the null-space method on ``C_W^T = Q [R; 0]`` and the Cholesky factor of
    the reduced Hessian ``Q2^T H Q2``. The factors are updated when one row
    enters (a blocking row: a Householder reflection) or leaves (a dropped
    multiplier: Givens rotations), and computed afresh every ``n`` updates,
    when the reduced Hessian of updated factors is not positive definite, and
    whenever the working set changed otherwise.

    Args:
        H: positive definite Hessian, shape (n, n).
        f: gradient, shape (n,).
        C: constraint rows, shape (m, n).
        lo: lower bounds, shape (m,) (``-inf`` allowed).
        hi: upper bounds, shape (m,) (``+inf`` allowed).
        x: the solver's answer, shape (n,).
        x0: a feasible point, shape (n,), or shape (0,) for none (no phase 2).
        act_tol: a row within ``act_tol * (1 + |bound|)`` of a bound starts
            in the working set.
        max_rounds: working-set corrections allowed in phase 1.
        max_iter: iterations allowed in phase 2.

    Returns:
        ``(x_p, code, iterations, active, certificate)``: the polished point
        (``x`` itself if rejected), the outcome code (:data:`POLISH_CODES`),
        the rounds and iterations used, the number of rows in the final working
        set, and, when the point was certified at a degenerate vertex by
        nonnegative least squares over the rows at a bound, ``(sides, mu, grad,
        g_scale)``: those rows' sides as :func:`_bound_sides` gives them (``-1``
        lower, ``+1`` upper, ``0`` not at a bound; shape (m,)), their weights
        (shape (m,)), and the least squares' ``H x_p + f`` and scale (else
        ``sides`` of shape (0,)): what :func:`_rounds` needs to skip solving the
        same problem again.
    """
    n = H.shape[0]
    m = C.shape[0]
    cert_sides = np.zeros(0, dtype=np.int64)
    cert_mu = np.zeros(0)
    cert_grad = np.zeros(0)
    cert_scale = 0.0
    c_norm = _row_norms(C)
    c_max = c_norm.max() if m else 0.0
    x_scale = 1.0 + np.abs(x).max() if n else 1.0
    cost_solver = 0.5 * (x @ (H @ x)) + f @ x
    added = np.zeros(m, dtype=np.int64)  # iteration at which a row was added (0: at start)
    Cx = C @ x
    side = _bound_sides(Cx, lo, hi, act_tol)
    cur = x.copy()
    xp = x.copy()
    primal = False
    bland = False  # anti-cycling rule, on after the first degenerate step
    code = POLISH_MAX_ROUNDS
    it = 0
    total = 0
    # the working set's factors, C_W^T = Q [R; 0] with Q = [Q1 Q2] orthogonal,
    # and the reduced Hessian Hr = Q2^T H Q2; kept from one iteration to the
    # next when one row is all that changed: a blocking row appended
    # (``pending``), a row dropped (``dropping``: its place in ``rows``);
    # refactored every ``n`` updates and when Hr is not positive definite
    # counters and row indices start as np.int64: numba would compile every
    # function they reach once more for a literal constant's type while it
    # infers the loop (the reference runs the same in numpy)
    k = np.int64(0)
    rows = np.zeros(n, dtype=np.int64)
    R = np.zeros((n, n))
    Q = np.eye(n)
    Hr = np.zeros((0, 0))
    pending = np.int64(-1)
    dropping = np.int64(-1)
    updates = 0
    while True:
        it += 1
        total += 1
        appended, dropped = pending, dropping
        pending = dropping = np.int64(-1)
        if not primal and it > max_rounds:
            if x0.shape[0] != n:
                break
            # phase 2: primal active set from the solver's answer if it is feasible
            # to round-off (an exact solver's answer at a degenerate vertex: a few
            # iterations confirm it), else from the feasible start
            primal = True
            it = 1
            appended = dropped = np.int64(-1)  # a new working set: factored afresh
            Cs = C @ x
            start_tol = 0.0
            for i in range(m):
                start_tol = max(start_tol, lo[i] - Cs[i], Cs[i] - hi[i])
            if start_tol <= 1e-9 * x_scale * (1.0 + c_max):
                cur = x.copy()
                start_tol = 1e-9
            else:
                cur = x0.copy()
                start_tol = 1e-12
            x_scale = 1.0 + np.abs(cur).max() if n else 1.0
            Cx = C @ cur
            added[:] = 0
            for i in range(m):
                side[i] = 0
                if lo[i] == hi[i] or (
                    np.isfinite(lo[i]) and Cx[i] - lo[i] <= start_tol * (1.0 + abs(lo[i]))
                ):
                    side[i] = -1
                elif np.isfinite(hi[i]) and hi[i] - Cx[i] <= start_tol * (1.0 + abs(hi[i])):
                    side[i] = 1
        if primal and it > max_iter:
            code = POLISH_MAX_ITER
            break
        # independent rows of the working set, most active first; a row added to
        # the working set takes precedence over the older ones (a dependent row
        # that is violated must replace one of those it depends on)
        # (a blocking row independent of the working set is appended to the
        # factors instead: one Householder reflection of Q2 and of Hr; the same
        # working set, the rows in another order)
        grown, w, t = False, np.zeros(0), 0.0
        if appended >= 0 and k < n and updates < n:
            grown, w, t = _append_row(C[appended], appended, c_norm, Q, R, rows, k)
        if grown:
            # Hr <- the trailing block of P Hr P (the new row's direction leaves Q2)
            _reflect_symmetric(Hr, w, t)
            Hr = np.ascontiguousarray(Hr[1:, 1:])
            k += 1
            updates += 1
        elif dropped >= 0 and updates < n:
            Hr = _drop_row(dropped, H, Q, R, rows, k, Hr)
            k -= 1
            updates += 1
        else:
            updates = 0
            idx = np.flatnonzero(side)
            key = np.abs(Cx[idx] - np.where(side[idx] < 0, lo[idx], hi[idx]))
            key = np.where(added[idx] > 0, -added[idx].astype(np.float64), key)
            order = idx[np.argsort(key)]
            k, rows_k, R, V, tau = _working_set_qr(C, order, c_norm, side)
            rows[:k] = rows_k
            Q = _q_matrix(V, tau, k, n)
            Q2 = np.ascontiguousarray(Q[:, k:])
            Hr = Q2.T @ (H @ Q2)
        rw = rows[:k]
        bW = np.where(side[rw] < 0, lo[rw], hi[rw])
        # null-space method: x = Q1 R^-T b + Q2 u with (Q2^T H Q2) u = -Q2^T (H xb + f)
        Q1 = np.ascontiguousarray(Q[:, :k])
        xb = np.zeros(n)
        if k:
            xb = Q1 @ _rt_solve(R, k, bW)
        if n > k:
            Q2 = np.ascontiguousarray(Q[:, k:])
            rhs = -(Q2.T @ (H @ xb + f))
            L, definite = _cholesky(Hr)
            if not definite:  # not positive definite on the free directions
                if updates > 0:  # updated factors: refactor and try again
                    updates = n
                    pending, dropping = appended, dropped
                    it -= 1
                    total -= 1
                    continue
                code = POLISH_SINGULAR
                break
            u = _cholesky_solve(L, rhs)
            xp = xb + Q2 @ u
        else:
            xp = xb
        if primal:
            # step to the working set's optimum, stopped by the first blocking row
            step = xp - cur
            Ccur = C @ cur
            Cstep = C @ step
            size = np.abs(step).max() if n else 0.0
            alpha = 1.0
            block = -1
            block_side = 0
            if size > 1e-11 * x_scale:  # else: stationary on W up to round-off
                for i in range(m):
                    if side[i] != 0:
                        continue
                    # round-off of C_i p when C_W p = 0: relative to p, and to x
                    # (p = x_W - x is a difference of two points: a row parallel
                    # to one in W must not block a step of round-off size)
                    tiny = c_norm[i] * (1e-11 * size + 1e-13 * x_scale)
                    if Cstep[i] < -tiny and np.isfinite(lo[i]):
                        a = max(0.0, (lo[i] - Ccur[i]) / Cstep[i])
                        if a < alpha:
                            alpha, block, block_side = a, i, -1
                    elif Cstep[i] > tiny and np.isfinite(hi[i]):
                        a = max(0.0, (hi[i] - Ccur[i]) / Cstep[i])
                        if a < alpha:
                            alpha, block, block_side = a, i, 1
            if block >= 0:
                if alpha == 0.0:  # a degenerate step: Bland's rule from now on
                    bland = True
                cur = cur + alpha * step
                side[block] = block_side
                added[block] = it
                pending = block
                Cx = C @ cur
                continue
            cur = xp.copy()
            Cx = C @ cur
        # multipliers: C_W^T lam = H x + f (exact on the range of C_W^T); lam >= 0
        # at a lower bound, <= 0 at an upper bound
        Hx = H @ xp
        grad = Hx + f
        g_scale = 1.0 + np.abs(Hx).max() + np.abs(f).max() if n else 1.0
        lam = np.zeros(k)
        if k:
            lam = _r_solve(R, k, Q1.T @ grad)
        worst_d, worst_j = 0.0, -1
        for j in range(k):
            wrong = -lam[j] if side[rows[j]] < 0 else lam[j]
            if lo[rows[j]] == hi[rows[j]]:
                wrong = 0.0
            if wrong > 1e-10 * g_scale:
                # the most wrong multiplier, or (Bland) the wrong one of lowest row index
                if bland:
                    if worst_j < 0 or rows[j] < rows[worst_j]:
                        worst_d, worst_j = wrong, j
                elif wrong > worst_d:
                    worst_d, worst_j = wrong, j
        # phase 1 also checks every row not in the working set
        worst_p, worst_i = 0.0, -1
        Cxp = C @ xp
        if not primal:
            for i in range(m):
                if side[i] != 0:
                    continue
                t = 1e-9 * (1.0 + c_norm[i] * x_scale)
                over = -np.inf
                if np.isfinite(lo[i]):
                    over = max(over, lo[i] - Cxp[i] - t * (1.0 + abs(lo[i])))
                if np.isfinite(hi[i]):
                    over = max(over, Cxp[i] - hi[i] - t * (1.0 + abs(hi[i])))
                if over > worst_p:
                    worst_p, worst_i = over, i
        if worst_i < 0 and worst_j >= 0:
            # a degenerate vertex (more rows at a bound than independent ones): the
            # multipliers of one independent subset may have a wrong sign while
            # nonnegative ones exist on all of them; look for those (Lawson-Hanson
            # nonnegative least squares, H x + f = sum_i sign_i lambda_i C_i)
            at = np.zeros(m, dtype=np.bool_)
            sgn = np.zeros(m)
            for i in range(m):
                t = 1e-9 * (1.0 + c_norm[i] * x_scale)
                if np.isfinite(lo[i]) and Cxp[i] - lo[i] <= t * (1.0 + abs(lo[i])):
                    at[i] = True
                    sgn[i] = 1.0
                elif np.isfinite(hi[i]) and hi[i] - Cxp[i] <= t * (1.0 + abs(hi[i])):
                    at[i] = True
                    sgn[i] = -1.0
            act = np.flatnonzero(at)
            p = act.shape[0]
            # the rows at a bound are the working set's (independent) rows: the
            # multipliers are unique and one has the wrong sign, nothing to look for
            unique = p == k
            for j in range(k):
                unique = unique and at[rows[j]]
            A = np.ascontiguousarray((C[act] * sgn[act][:, None]).T)
            mu, resid = _nonnegative_combination(A, grad, g_scale, 0 if unique else 3 * p + 3)
            if np.abs(resid).max() <= 1e-10 * g_scale:
                worst_j = -1  # nonnegative multipliers exist: the KKT conditions hold
                if not unique:  # the certificate: the last iteration's, at xp
                    cert_sides = np.zeros(m, dtype=np.int64)
                    cert_mu = np.zeros(m)
                    for j in range(p):
                        cert_sides[act[j]] = -1 if sgn[act[j]] > 0.0 else 1
                        cert_mu[act[j]] = mu[j]
                    cert_grad = grad
                    cert_scale = g_scale
        if worst_i >= 0:
            side[worst_i] = -1 if Cxp[worst_i] < lo[worst_i] else 1
            added[worst_i] = it
            Cx = Cxp
            continue
        if worst_j >= 0:
            side[rows[worst_j]] = 0
            dropping = worst_j
            Cx = Cxp
            continue
        if primal:
            code = POLISH_ACTIVE_SET
            break
        code = POLISH_OK
        cost_p = 0.5 * (xp @ (H @ xp)) + f @ xp
        if cost_p > cost_solver + 1e-9 * (1.0 + abs(cost_solver)):
            # a cheaper solver's point must leave a row: it traded feasibility
            # for cost and the polished point stands; a feasible one means the
            # polish is not the optimum after all. "Feasible" up to round-off:
            # a point that leaves the working rows by v_i may be cheaper than
            # the optimum by up to sum |lam_i| v_i (the Lagrangian bound, large
            # at an ill-conditioned vertex), so only a larger gain contradicts
            infeasible = 0.0
            Cs = C @ x
            for i in range(m):
                infeasible = max(infeasible, lo[i] - Cs[i], Cs[i] - hi[i])
            gain = 0.0
            for j in range(k):
                i = rows[j]
                gain += abs(lam[j]) * max(0.0, lo[i] - Cs[i], Cs[i] - hi[i])
            if infeasible <= 1e-12 * x_scale * (1.0 + c_max) and cost_p > (
                cost_solver + 1e-9 * (1.0 + abs(cost_solver)) + gain
            ):
                code = POLISH_COST
        break
    if code != POLISH_OK and code != POLISH_ACTIVE_SET:
        return x.copy(), code, total, k, (np.zeros(0, dtype=np.int64), cert_mu, cert_grad, 0.0)
    return xp, code, total, k, (cert_sides, cert_mu, cert_grad, cert_scale)


def _round_certified(H, g, C, lo, hi, x, side, rows, Q1t, Rk, c_norm):
    """KKT certificate of a round's point on its working set (see :func:`working_set_rounds`).

    The tolerances are the cascade's for an exact answer: every row within
    ``t_i = 1e-12 (1 + ||C_i|| ||x||_inf) (1 + |bound|)`` of its bounds (a
    working row of its bound, from either side), the working rows' multipliers
    ``lambda = R^-1 Q_1^T (H x + g)`` of the right sign and the stationarity
    residual ``H x + g - C_W^T lambda`` within ``t_d = 1e-10 (1 + ||H x||_inf +
    ||g||_inf)``.
    """
    n = x.shape[0]
    m = C.shape[0]
    k = rows.shape[0]
    Hx = H @ x
    grad = Hx + g
    t_d = 1e-10 * (1.0 + (np.abs(Hx).max() + np.abs(g).max() if n else 0.0))
    resid = grad.copy()
    if k:
        lam = _r_solve(Rk, k, Q1t @ grad)
        for j in range(k):
            i = rows[j]
            resid -= lam[j] * C[i]
            if lo[i] == hi[i]:
                continue  # an equality row: either sign
            if (side[i] < 0 and lam[j] < -t_d) or (side[i] > 0 and lam[j] > t_d):
                return False
    if n and np.abs(resid).max() > t_d:
        return False
    x_inf = np.abs(x).max() if n else 0.0
    Cx = C @ x
    for i in range(m):
        t = 1e-12 * (1.0 + c_norm[i] * x_inf)
        if side[i] != 0:
            b = lo[i] if side[i] < 0 else hi[i]
            if abs(Cx[i] - b) > t * (1.0 + abs(b)):
                return False
            continue
        if np.isfinite(lo[i]) and lo[i] - Cx[i] > t * (1.0 + abs(lo[i])):
            return False
        if np.isfinite(hi[i]) and Cx[i] - hi[i] > t * (1.0 + abs(hi[i])):
            return False
    return True


def working_set_rounds(H, f, C, lo, hi, x, fx, act_tol, regularization, r, rounds):
    """Proximal de-bias rounds on the working set of an exact answer (see :func:`_rounds`)."""
    return _rounds(H, f, C, lo, hi, x, fx, act_tol, regularization, r, rounds, _no_certificate())


def _no_certificate():
    """The empty certificate of :func:`_polish`: nothing known about the point."""
    return np.zeros(0, dtype=np.int64), np.zeros(0), np.zeros(0), 0.0


def _rounds(H, f, C, lo, hi, x, fx, act_tol, regularization, r, rounds, certificate):
    r"""Proximal de-bias rounds on the working set of an exact answer, one factorization.

    Round ``j`` solves the level QP with ``f - epsilon [z_j; 0]`` (``z_j`` the
    first ``r`` entries of the last point) on the working set ``W`` of ``x``:
    the rows within ``act_tol (1 + |bound|)`` of a bound, as the polish takes
    them, dependent ones left out (:func:`_working_set_qr`), or, where their
    multipliers at ``x`` have a wrong sign, the rows of positive multipliers
    found by nonnegative least squares over all of them. With
    ``C_W^T = Q [R; 0]``, ``Q = [Q_1 Q_2]`` and the Cholesky factor ``L`` of
    ``Q_2^T H Q_2``, computed once,

    .. math::

        x_{j+1} = x_b - Q_2 L^{-T} L^{-1} Q_2^T (H x_b + g_j), \quad
        x_b = Q_1 R^{-T} b_W, \quad
        \lambda = R^{-1} Q_1^T (H x_{j+1} + g_j),

    each round two triangular solves with ``L`` and products with ``Q_2``, and
    every round's point is certified on its own (:func:`_round_certified`).
    The rounds stop when the point no longer moves (``1e-14`` relative), when
    ``rounds`` are taken, or at the first round that fails the certificate (its
    working set is not that of ``x``: the caller solves that round in full).

    Args:
        H: positive definite Hessian, shape (n, n).
        f: gradient of the level QP (unshifted), shape (n,).
        C: constraint rows, shape (m, n).
        lo: lower bounds, shape (m,) (``-inf`` allowed).
        hi: upper bounds, shape (m,) (``+inf`` allowed).
        x: an exact answer of the level QP (or of its last round), shape (n,).
        fx: the gradient of the QP that ``x`` solves (``f``, or the last
            round's shifted gradient), shape (n,).
        act_tol: a row within ``act_tol * (1 + |bound|)`` of a bound is in ``W``.
        regularization: ``epsilon``, the weight of ``||z||^2`` in ``H``.
        r: the number of ``z`` entries (the first ``r`` of ``x``).
        rounds: the most rounds to take.
        certificate: what :func:`_polish` found at ``x`` for the gradient
            ``fx`` (``sides`` of shape (0,): nothing). Where its rows at a
            bound, their sides, the gradient and its scale are those of the
            nonnegative least squares here, that is the same problem (the
            same columns in the same order, the same vector, scale and limit):
            its weights are taken instead of solving it again.

    Returns:
        ``(x, taken, settled, active)``: the last certified point (``x`` if
        none), the rounds taken, whether the point stopped moving, and the size
        of ``W``. ``taken < rounds`` and not ``settled``: round ``taken + 1``
        failed its certificate (or ``Q_2^T H Q_2`` is not positive definite).
    """
    n = H.shape[0]
    m = C.shape[0]
    c_norm = _row_norms(C)
    Cx = C @ x
    side = _bound_sides(Cx, lo, hi, act_tol)  # the polish's starting working set
    idx = np.flatnonzero(side)
    key = np.abs(Cx[idx] - np.where(side[idx] < 0, lo[idx], hi[idx]))
    order = idx[np.argsort(key)]
    at = side.copy()
    k, rows, R, V, tau = _working_set_qr(C, order, c_norm, side)
    # x solves the QP of gradient fx: on the right working set its multipliers
    # have the right sign. Else (a degenerate vertex, where an independent subset
    # of the rows at a bound may have wrong signs, or a row near its bound that
    # is not active) the rows of positive nonnegative multipliers over all the
    # rows at a bound form the working set, the largest first.
    Hx = H @ x
    grad = Hx + fx
    g_scale = 1.0 + np.abs(Hx).max() + np.abs(fx).max() if n else 1.0  # as the polish's
    lam = _r_solve(R, k, _qt_times(V, tau, k, grad))  # Q is formed once, below
    wrong = False
    for j in range(k):
        i = rows[j]
        if lo[i] != hi[i] and lam[j] * at[i] > 1e-10 * g_scale:
            wrong = True
    if wrong:
        p = idx.shape[0]
        q = 0
        for j in range(p):
            q += 2 if lo[idx[j]] == hi[idx[j]] else 1
        A = np.zeros((n, q))
        col = np.zeros(q, dtype=np.int64)
        q = 0
        for j in range(p):
            i = idx[j]
            A[:, q] = -at[i] * C[i]  # H x + f = sum_i mu_i (-side_i) C_i, mu >= 0
            col[q] = i
            q += 1
            if lo[i] == hi[i]:
                A[:, q] = at[i] * C[i]
                col[q] = i
                q += 1
        sides, weights, cert_grad, cert_scale = certificate
        # the polish's least squares is this one: the same rows at a bound with the
        # same sides (no equality row: those are two columns here, one there), in
        # the same order, the same vector and scale (and 3 q + 3 columns allowed)
        same = sides.shape[0] == m and q == p and cert_scale == g_scale
        for i in range(sides.shape[0] if same else 0):
            same = same and sides[i] == at[i]
        for i in range(n if same else 0):
            same = same and cert_grad[i] == grad[i]
        if same:
            mu = np.zeros(q)
            for j in range(q):
                mu[j] = weights[col[j]]
            found = True
        else:
            mu, resid = _nonnegative_combination(A, grad, g_scale, 3 * q + 3)
            found = np.abs(resid).max() <= 1e-10 * g_scale
        if found:
            side[:] = 0
            weight = np.zeros(m)
            for j in range(q):
                if mu[j] > 0.0:
                    side[col[j]] = at[col[j]]
                    weight[col[j]] += mu[j]
            idx = np.flatnonzero(side)
            order = idx[np.argsort(-weight[idx])]
            k, rows, R, V, tau = _working_set_qr(C, order, c_norm, side)
    Q = _q_matrix(V, tau, k, n)
    bW = np.where(side[rows] < 0, lo[rows], hi[rows])
    Rk = np.ascontiguousarray(R[:k, :k])
    Q1t = np.ascontiguousarray(Q[:, :k].T)
    xb = Q1t.T @ _rt_solve(R, k, bW) if k else np.zeros(n)
    Q2 = np.ascontiguousarray(Q[:, k:])
    L = np.zeros((0, 0))
    if n > k:
        L, definite = _cholesky(Q2.T @ (H @ Q2))
        if not definite:  # not positive definite on the free directions
            return x.copy(), 0, False, k
    Q2t = np.ascontiguousarray(Q2.T)
    Hxb = H @ xb
    for t in range(rounds):
        g = f.copy()
        for j in range(r):
            g[j] -= regularization * x[j]
        xn = xb.copy()
        if n > k:
            xn += Q2 @ _cholesky_solve(L, -(Q2t @ (Hxb + g)))
        if not _round_certified(H, g, C, lo, hi, xn, side, rows, Q1t, Rk, c_norm):
            return x, t, False, k
        step, size = _change(xn, x)
        x = xn
        if step <= 1e-14 * (1.0 + size):
            return x, t + 1, True, k
    return x, rounds, False, k


def unbias_level(H, f, C, lo, hi, x, x0, act_tol, regularization, r):
    """Remove the Tikhonov bias from an exact level answer (see :func:`_unbias`)."""
    return _unbias(H, f, C, lo, hi, x, x0, act_tol, regularization, r, _no_certificate())


def _unbias(H, f, C, lo, hi, x, x0, act_tol, regularization, r, certificate):
    r"""Remove the Tikhonov bias of ``epsilon ||z||^2`` from an exact level answer.

    The minimizer of the level QP is biased by about
    ``epsilon ||z|| / sigma^2`` along a level's small singular values
    ``sigma`` (1e-7 for ``sigma`` = 0.03), enough to call a satisfied row
    violated and fix the wrong face for every lower level. Up to three
    proximal rounds with the same weight,
    ``x_{j+1} = argmin 1/2 x^T H_0 x + f^T x + epsilon/2 ||z - z_j||^2``
    (the level QP with ``f - epsilon [z_j; 0]``), shrink that bias by
    ``epsilon / (sigma^2 + epsilon)`` each, to the unregularized level optimum
    on the same active set. The rounds are solved on the working set of the
    last point (:func:`_rounds`); a round that fails its certificate there
    is polished in full from the last point (:func:`_polish`, phase 2 from
    ``x0``), and a round the polish cannot certify is not taken. The rounds
    stop when the point no longer moves. ``certificate``: what the polish that
    found ``x`` (for the gradient ``f``) knows of it, handed to the first
    rounds (see :func:`_rounds`), as a round's polish hands its own to the
    rounds from its point.

    Returns:
        ``(x, iterations, calls, active)``: the point, the polish iterations
        spent, the rounds solved (each a QP: a round that failed its
        certificate and was polished counts twice) and the size of the last
        round's working set (-1 if no round was taken).
    """
    n = H.shape[0]
    used = 0
    calls = 0
    active = -1
    left = np.int64(3)
    fx = f  # the gradient of the QP that x solves
    cert = certificate  # what the polish that found x knows of it
    while left > 0:
        x, taken, settled, k = _rounds(
            H, f, C, lo, hi, x, fx, act_tol, regularization, r, left, cert
        )
        cert = _no_certificate()
        calls += taken
        left -= taken
        if taken > 0:
            active = k
        if settled or left == 0:
            break
        calls += 2  # the round that failed its certificate, then its polish
        left -= 1
        g = f.copy()
        for j in range(r):
            g[j] -= regularization * x[j]
        xr, code, iters, a2, cert = _polish(H, g, C, lo, hi, x, x0, act_tol, np.int64(8), 20 * n)
        used += iters
        if code != POLISH_OK and code != POLISH_ACTIVE_SET:
            break
        step = np.abs(xr - x).max() if n else 0.0
        x = xr
        fx = g
        active = a2
        if step <= 1e-14 * (1.0 + (np.abs(x).max() if n else 0.0)):
            break
    return x, used, calls, active


def polish_level(H, f, C, lo, hi, x, x0, act_tol, rounds, iterations, regularization, r):
    """Polish a QP solver's answer, then remove the Tikhonov bias, in one call.

    :func:`polish_qp` on the answer ``x``; on an exact outcome and
    ``regularization > 0``, up to three proximal rounds with the same weight,
    ``f - epsilon [z_j; 0]`` (``z`` the first ``r`` entries, see
    :func:`unbias_level`), the polish's certificate of a degenerate vertex
    handed to them (its nonnegative least squares is not solved twice).

    Returns:
        ``(x_p, code, iterations, active, rounds)``: ``polish_qp``'s first
        four, the iterations of every round's polish included, and the
        number of rounds solved (each a QP, see ``unbias_level``).
    """
    xp, code, used, active, cert = _polish(H, f, C, lo, hi, x, x0, act_tol, rounds, iterations)
    calls = 0
    if (code == POLISH_OK or code == POLISH_ACTIVE_SET) and regularization > 0.0:
        xp, more, calls, _a = _unbias(H, f, C, lo, hi, xp, x0, act_tol, regularization, r, cert)
        used += more
    return xp, code, used, active, calls
