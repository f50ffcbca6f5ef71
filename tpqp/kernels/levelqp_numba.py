"""Compiled twin of :mod:`tpqp.kernels.levelqp` (numba, ``cache=True``).

The functions are the numpy reference's own source compiled by numba: the
reference stays the specification, and the tests cross-check the two on
random and degenerate QPs. ``polish_qp``, ``working_set_rounds``,
``unbias_level`` and ``polish_level`` call the compiled helpers: each code object is compiled with
the reference's globals, the helpers replaced by their compiled twins. The two
Householder updates, the products and triangular solve of the nonnegative
least squares' loop, the row norms, the triangular solves of the polish and of
the rounds (numba's ``np.linalg.solve`` is an LU with pivoting, its copies and
checks: 1-8 us on these sizes, a substitution 0.1-0.5 us) and the rounds'
certificate are written as loops here (the same arithmetic as the reference's
vectorized expressions, without their temporary arrays; the tests compare
them). The Cholesky factor stays LAPACK's in both (see ``_cholesky``).
Importing this module imports numba; it is imported on first use only, never
by ``import tpqp``.
"""

from __future__ import annotations

import types

import numpy as np
from numba import njit

from . import levelqp

__all__ = ["polish_level", "polish_qp", "unbias_level", "working_set_rounds"]


@njit(cache=True)
def _reflect_rows(X, w, tau, start):
    """``X <- X (I - tau w w^T)`` in place, ``w`` zero before entry ``start``."""
    p, n = X.shape
    # X w column by column: the rows' sums are independent (no chain of dependent
    # additions, each row's terms still added in the order of c)
    d = np.zeros(p)
    for c in range(start, n):
        wc = w[c]
        for r in range(p):
            d[r] += X[r, c] * wc
    for r in range(p):
        a = tau * d[r]
        for c in range(start, n):
            X[r, c] -= a * w[c]


@njit(cache=True)
def _reflect_columns(X, w, tau, start):
    """``X <- (I - tau w w^T) X`` in place, ``w`` zero before entry ``start``."""
    n, q = X.shape
    d = np.zeros(q)
    for r in range(start, n):
        wr = w[r]
        for c in range(q):
            d[c] += wr * X[r, c]
    for r in range(start, n):
        a = tau * w[r]
        for c in range(q):
            X[r, c] -= a * d[c]


@njit(cache=True)
def _transpose_times(X, a, out):
    """``out <- X^T a`` in place, ``X`` of shape (n, q), ``out`` of shape (q,)."""
    n, q = X.shape
    for c in range(q):
        out[c] = 0.0
    for r in range(n):
        ar = a[r]
        for c in range(q):
            out[c] += X[r, c] * ar


@njit(cache=True)
def _residual(A, mu, b, out):
    """``out <- b - A mu`` in place."""
    n, p = A.shape
    for r in range(n):
        s = b[r]
        for c in range(p):
            s -= A[r, c] * mu[c]
        out[r] = s


@njit(cache=True)
def _tail_dual(T, qb, k, out):
    """``out <- T[k:]^T qb[k:]`` in place (the NNLS dual at a least-squares point)."""
    n, p = T.shape
    for c in range(p):
        out[c] = 0.0
    for r in range(k, n):
        b = qb[r]
        for c in range(p):
            out[c] += T[r, c] * b


@njit(cache=True)
def _passive_solve(T, cols, qb, k, out):
    """``out[:k] <- R^-1 qb[:k]`` by back substitution, ``R[i, q] = T[i, cols[q]]``."""
    for i in range(k - 1, -1, -1):
        s = qb[i]
        for q in range(i + 1, k):
            s -= T[i, cols[q]] * out[q]
        out[i] = s / T[i, cols[i]]


@njit(cache=True)
def _row_norms(C):
    """The Euclidean norm of each row of ``C``, shape (m,)."""
    m, n = C.shape
    out = np.zeros(m)
    for j in range(n):  # column by column: the rows' sums are independent
        for i in range(m):
            out[i] += C[i, j] * C[i, j]
    for i in range(m):
        out[i] = np.sqrt(out[i])
    return out


@njit(cache=True)
def _r_solve(R, k, b):
    """``R[:k, :k]^-1 b`` by back substitution, ``R`` upper triangular."""
    y = np.empty(k)
    for i in range(k - 1, -1, -1):
        s = b[i]
        for j in range(i + 1, k):
            s -= R[i, j] * y[j]
        y[i] = s / R[i, i]
    return y


@njit(cache=True)
def _rt_solve(R, k, b):
    """``R[:k, :k]^-T b`` by forward substitution on the transpose (never formed)."""
    y = np.empty(k)
    for i in range(k):
        s = b[i]
        for j in range(i):
            s -= R[j, i] * y[j]
        y[i] = s / R[i, i]
    return y


@njit(cache=True)
def _cholesky_solve(L, b):
    """``(L L^T)^-1 b``: forward then back substitution, ``L`` lower triangular.

    ``L^T`` is the upper triangular factor the two substitutions above take
    (a view: the same entries, read in the same order).
    """
    p = b.shape[0]
    R = L.T
    return _r_solve(R, p, _rt_solve(R, p, b))


@njit(cache=True)
def _round_certified(H, g, C, lo, hi, x, side, rows, Q1t, Rk, c_norm):
    """The reference's round certificate with its scalar work in loops.

    The same tests and tolerances (see :func:`tpqp.kernels.levelqp._round_certified`);
    the three products ``H x``, ``Q_1^T (H x + g)`` and ``C x`` stay BLAS calls (a
    dot product in a loop is a chain of dependent additions: several times
    slower on the 60 variables of a stack-of-tasks level), the rest without
    temporaries.
    """
    n = x.shape[0]
    m = C.shape[0]
    k = rows.shape[0]
    grad = H @ x
    hx_inf = 0.0
    g_inf = 0.0
    x_inf = 0.0
    for i in range(n):
        hx_inf = max(hx_inf, abs(grad[i]))
        g_inf = max(g_inf, abs(g[i]))
        x_inf = max(x_inf, abs(x[i]))
        grad[i] += g[i]
    t_d = 1e-10 * (1.0 + (hx_inf + g_inf if n else 0.0))
    if k:
        lam = Q1t @ grad
        for j in range(k - 1, -1, -1):  # R lam = Q1^T grad
            s = lam[j]
            for q in range(j + 1, k):
                s -= Rk[j, q] * lam[q]
            lam[j] = s / Rk[j, j]
        for j in range(k):
            i = rows[j]
            for c in range(n):
                grad[c] -= lam[j] * C[i, c]  # grad becomes the stationarity residual
            if lo[i] == hi[i]:
                continue  # an equality row: either sign
            if (side[i] < 0 and lam[j] < -t_d) or (side[i] > 0 and lam[j] > t_d):
                return False
    for c in range(n):
        if abs(grad[c]) > t_d:
            return False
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


_globals = dict(vars(levelqp))
_globals["_reflect_rows"] = _reflect_rows
_globals["_reflect_columns"] = _reflect_columns
_globals["_transpose_times"] = _transpose_times
_globals["_residual"] = _residual
_globals["_tail_dual"] = _tail_dual
_globals["_passive_solve"] = _passive_solve
_globals["_row_norms"] = _row_norms
_globals["_r_solve"] = _r_solve
_globals["_rt_solve"] = _rt_solve
_globals["_cholesky_solve"] = _cholesky_solve
_globals["_round_certified"] = _round_certified
# each compiled with the reference's globals, the helpers before their callers
for _name in (
    "_working_set_qr",
    "_bound_sides",
    "_append_row",
    "_drop_row",
    "_reflect_symmetric",
    "_q_matrix",
    "_drop_column",
    "_nonnegative_combination",
    "_no_certificate",
    "_qt_times",
    "_change",
    "_cholesky",
    "_polish",
    "polish_qp",
    "_rounds",
    "working_set_rounds",
    "_unbias",
    "unbias_level",
    "polish_level",
):
    _globals[_name] = njit(cache=True)(
        types.FunctionType(getattr(levelqp, _name).__code__, _globals, _name)
    )

polish_qp = _globals["polish_qp"]
working_set_rounds = _globals["working_set_rounds"]
unbias_level = _globals["unbias_level"]
polish_level = _globals["polish_level"]
