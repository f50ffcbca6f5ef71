"""Compiled twin of :mod:`tpqp.kernels.levelqp` (numba, ``cache=True``).

The functions are the numpy reference's own source compiled by numba: the
reference stays the specification, and the tests cross-check the two on
random and degenerate QPs. ``polish_qp``, ``working_set_rounds`` and
``unbias_level`` call the compiled helpers: each code object is compiled with
the reference's globals, the helpers replaced by their compiled twins. The two
Householder updates are written as loops here (the same arithmetic as the
reference's rank-one updates, without their temporary arrays; the tests
compare them). Importing this module imports numba; it is imported on first
use only, never by ``import tpqp``.
"""

from __future__ import annotations

import types

import numpy as np
from numba import njit

from . import levelqp

__all__ = ["polish_qp", "unbias_level", "working_set_rounds"]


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


_globals = dict(vars(levelqp))
_globals["_reflect_rows"] = _reflect_rows
_globals["_reflect_columns"] = _reflect_columns
# each compiled with the reference's globals, the helpers before their callers
for _name in (
    "_working_set_qr",
    "_bound_sides",
    "_append_row",
    "_drop_row",
    "_reflect_symmetric",
    "_apply_q_matrix",
    "_nonnegative_combination",
    "_lower_solve",
    "_upper_solve",
    "_round_certified",
    "polish_qp",
    "working_set_rounds",
    "unbias_level",
):
    _globals[_name] = njit(cache=True)(
        types.FunctionType(getattr(levelqp, _name).__code__, _globals, _name)
    )

polish_qp = _globals["polish_qp"]
working_set_rounds = _globals["working_set_rounds"]
unbias_level = _globals["unbias_level"]
