"""Compiled twin of :mod:`tpqp.kernels.levelqp` (numba, ``cache=True``).

The functions are the numpy reference's own source compiled by numba: the
reference stays the specification, and the tests cross-check the two on
random and degenerate QPs. ``polish_qp``, ``working_set_rounds``,
``unbias_level`` and ``polish_level`` call the compiled helpers: each code object is compiled with
the reference's globals, the helpers replaced by their compiled twins. The two
Householder updates and the products and triangular solve of the nonnegative
least squares' loop are written as loops here (the same arithmetic as the
reference's vectorized expressions, without their temporary arrays; the
tests compare them). Importing this module imports numba; it is imported on first
use only, never by ``import tpqp``.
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
    for r in range(p):
        d = 0.0
        for c in range(start, n):
            d += X[r, c] * w[c]
        d *= tau
        for c in range(start, n):
            X[r, c] -= d * w[c]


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


_globals = dict(vars(levelqp))
_globals["_reflect_rows"] = _reflect_rows
_globals["_reflect_columns"] = _reflect_columns
_globals["_transpose_times"] = _transpose_times
_globals["_residual"] = _residual
_globals["_tail_dual"] = _tail_dual
_globals["_passive_solve"] = _passive_solve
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
    "_lower_solve",
    "_upper_solve",
    "_round_certified",
    "_no_certificate",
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
