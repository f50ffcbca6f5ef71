"""Compiled level loops of the analytic cascades ``tp`` and ``icat`` (numba).

Each function runs the whole cascade of one backend in nopython code: tp
reaches LAPACK through ``np.linalg.svd``, iCAT runs its own small symmetric
eigen solver (:func:`eigh_rows`, ``np.linalg.eigh`` as its fallback). The
levels arrive packed once by the backend:

- ``J``: every level's rows stacked, shape (R, n), C-contiguous;
- ``xdot``: the reference rates, shape (R,);
- ``act``: the activations, shape (R,);
- ``offsets``: level ``k`` holds rows ``offsets[k]:offsets[k + 1]``,
  shape (L + 1,), int64.

Both fill two arrays the caller passes (an array passed in costs less than
one returned): ``ranks``, int64 of ``L`` entries, the rank each level saw,
and ``out``, float64 of ``2 n + 1`` entries: ``out[:n]`` the answer
``ydot``, ``out[n:2n]`` the partial answer after the first ``prefix``
levels and ``out[2n]`` the largest ``|J_ij|``, checked against the caller's
``limit`` before the cascade runs; :func:`split_output` cuts it. The ranks
come as integers because converting floats to Python ints costs more than
the int64 array's ``tolist`` (the caller reuses that array: the ranks are
read out of it at once, while ``ydot`` stays a view of ``out``). The readable numpy references are
:meth:`tpqp.backends.tp_.TaskPriority._cascade_numpy` and
:meth:`tpqp.backends.icat_.ICAT._cascade_numpy`; the kernels follow them step
by step, with one addition, the *fast path*: where a level's Gram matrix
``G`` (``W W^T`` for tp, ``Y Y^T`` and ``M`` for iCAT) has every eigenvalue
above the spectral map's threshold, the map is the plain inverse
(``g(s) = 1/s``, or ``s / (s^2 + mu^2)`` for damped least squares), so
``W^# = W^T G^{-1}`` and the SVD or eigen decomposition is replaced by a
Cholesky solve. The test is a Cholesky factorization of ``G - shift I``
with ``shift`` the threshold (at least ``1e-4`` of
``trace(G)``, which bounds the condition number and keeps the solve within
about 1e-12 of the decomposition). It can err only for an eigenvalue within
the factorization's round-off (``~ m eps trace(G)``, far below the shift) of
the shift, where the decomposition's own decision is as ambiguous. iCAT's
kernel also skips what its answer does not need (see :func:`icat_cascade`).
The tests cross-check both against the numpy loop
(tests/test_kernels_analytic.py).

This module imports numba: only the backends import it, on first use.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from numba import njit, typeof

__all__ = [
    "tp_cascade",
    "icat_cascade",
    "entry_point",
    "split_output",
    "FORM_EXACT",
    "FORM_DLS",
    "FORM_SVD",
]

#: ``tp``'s pseudo-inverse forms, as integer codes for the kernel.
FORM_EXACT, FORM_DLS, FORM_SVD = 0, 1, 2

_EPS = np.finfo(np.float64).eps
#: Every kernel here lets LLVM fuse ``a * b + c`` into one FMA (one
#: rounding instead of two; no other fast-math liberty: no reassociation, and
#: NaN and infinity keep their meaning): fewer instructions, and a shorter
#: chain in the eigen solver's QL sweeps.
_CONTRACT = {"contract"}
_DAMPED_ZERO = 1e-8  # tpqp.linalg.DAMPED_ZERO_THRESHOLD (no tpqp import here)


def entry_point(kernel: Any, args: tuple[Any, ...]) -> Callable[..., None]:
    """The compiled entry of ``kernel`` for the numba types of ``args`` (compiled or loaded now).

    Calling the entry skips the dispatcher, which types every argument at
    every call (about 0.3 us for the kernels' dozen arguments, a tenth of the
    Python around a solve at n = 6). The entry converts each argument to the
    type it was compiled for without checking it: the caller must pass values
    of the types of ``args`` at every call (the analytic backends pass their
    packing buffers or a split's stacked rows, float64 C-contiguous arrays
    alike, and the same Python numbers). Under ``NUMBA_DISABLE_JIT=1`` the
    kernel is its Python function, returned as it is.
    """
    compile_for = getattr(kernel, "compile", None)
    if compile_for is None:  # NUMBA_DISABLE_JIT: njit gave the Python function back
        return kernel
    return compile_for(tuple(typeof(value) for value in args))


def split_output(out: np.ndarray, ranks: np.ndarray) -> tuple[np.ndarray, ...]:
    """``(rho, rho_prefix, ranks)`` of a kernel's outputs; ranks int64, shape (L,)."""
    n = (out.size - 1) // 2
    return out[:n], out[n : 2 * n], ranks


@njit(cache=True, fastmath=_CONTRACT)
def _largest(J):  # pragma: no cover - compiled
    """``max |J_ij|`` (0 for an empty ``J``)."""
    largest = 0.0
    for value in J.ravel():
        if abs(value) > largest:
            largest = abs(value)
    return largest


@njit(cache=True, fastmath=_CONTRACT)
def frobenius(A):  # pragma: no cover - compiled
    """``||A||_F`` without overflow or underflow: ``c ||A / c||_F``, ``c = max |A_ij|``."""
    c = 0.0
    for v in A.ravel():
        c = max(c, abs(v))
    if c == 0.0:
        return 0.0
    total = 0.0
    for v in A.ravel():
        r = v / c
        total += r * r
    return c * np.sqrt(total)


@njit(cache=True, fastmath=_CONTRACT)
def _bell(s, threshold, peak):  # pragma: no cover - compiled
    """Raised cosine ``peak (1 + cos(pi s / threshold)) / 2`` below ``threshold``, else 0."""
    if s < threshold:
        return (0.5 * peak) * (1.0 + np.cos((np.pi / threshold) * s))
    return 0.0


@njit(cache=True, fastmath=_CONTRACT)
def cholesky(A, shift):  # pragma: no cover - compiled
    """Lower Cholesky factor of ``A - shift I`` and whether it is positive definite.

    Succeeds exactly when every eigenvalue of the symmetric ``A`` exceeds
    ``shift`` (up to the factorization's round-off, ``~ m eps ||A||``).
    """
    m = A.shape[0]
    L = np.zeros((m, m))
    for j in range(m):
        d = A[j, j] - shift
        for k in range(j):
            d -= L[j, k] * L[j, k]
        if not d > 0.0:
            return L, False
        d = np.sqrt(d)
        L[j, j] = d
        for i in range(j + 1, m):
            v = A[i, j]
            for k in range(j):
                v -= L[i, k] * L[j, k]
            L[i, j] = v / d
    return L, True


@njit(cache=True, fastmath=_CONTRACT)
def cho_solve(L, B):  # pragma: no cover - compiled
    """``(L L^T)^{-1} B`` for a lower-triangular ``L`` (m, m) and ``B`` (m, k)."""
    m, k = B.shape
    X = B.copy()
    for c in range(k):
        for i in range(m):
            v = X[i, c]
            for j in range(i):
                v -= L[i, j] * X[j, c]
            X[i, c] = v / L[i, i]
        for i in range(m - 1, -1, -1):
            v = X[i, c]
            for j in range(i + 1, m):
                v -= L[j, i] * X[j, c]
            X[i, c] = v / L[i, i]
    return X


@njit(cache=True, fastmath=_CONTRACT)
def _trace(A):  # pragma: no cover - compiled
    t = 0.0
    for i in range(A.shape[0]):
        t += A[i, i]
    return t


#: Fast paths replace a spectral map by a Cholesky solve only when the
#: smallest eigenvalue of the Gram matrix is above this fraction of its trace
#: (condition number below 1e4), so that the solve agrees with the
#: decomposition to about 1e-12.
TP_FAST_RATIO = 1e-4
ICAT_FAST_RATIO = 1e-4
#: ... and only where the Gram matrix's trace is in this range: squaring the
#: entries of J (1e-160 or 1e160) must not have under- or overflowed.
_GRAM_MIN, _GRAM_MAX = 1e-200, 1e200
#: Products of at most this many multiply-adds run as loops in :func:`mm`.
_SMALL_PRODUCT = 700


@njit(cache=True, fastmath=_CONTRACT)
def mm(A, B):  # pragma: no cover - compiled
    """``A @ B``: plain loops for small products (a BLAS call costs more there), else BLAS."""
    m, k = A.shape
    n = B.shape[1]
    if m * k * n > _SMALL_PRODUCT:
        return np.ascontiguousarray(A) @ np.ascontiguousarray(B)
    C = np.zeros((m, n))
    for i in range(m):
        for p in range(k):
            a = A[i, p]
            for j in range(n):
                C[i, j] += a * B[p, j]
    return C


@njit(cache=True, fastmath=_CONTRACT)
def mv(A, x):  # pragma: no cover - compiled
    """``A @ x`` for a matrix and a vector, in loops."""
    m, k = A.shape
    y = np.zeros(m)
    for i in range(m):
        t = 0.0
        for p in range(k):
            t += A[i, p] * x[p]
        y[i] = t
    return y


@njit(cache=True, fastmath=_CONTRACT)
def tp_cascade(
    J,
    xdot,
    act,
    offsets,
    n,
    form,
    rtol,
    damping,
    reg_threshold,
    reg_max,
    prefix,
    limit,
    ranks,
    out,
):  # pragma: no cover - compiled
    """The ``tp`` cascade: ``rho += Q W^# (xdot - J rho)``, ``Q -= Q W^# W`` per level.

    Rows with activation 0 are left out of their level. ``form`` is
    :data:`FORM_EXACT`, :data:`FORM_DLS` or :data:`FORM_SVD`; singular
    values ``s <= rtol ||J_k||_F`` of ``W = J_k Q`` map to 0.

    ``ranks`` (L,) and ``out`` (``2 n + 1``): the caller's arrays,
    overwritten (see the module docstring). The last entry of ``out`` is
    ``max |J_ij|``; above ``limit`` the cascade does not run (the answer and
    the ranks are left zero) and the caller refuses the stack.
    """
    L = offsets.size - 1
    out[:] = 0.0
    ranks[:] = 0
    rho = out[:n]
    rho_prefix = out[n : 2 * n]
    out[-1] = _largest(J)
    if out[-1] > limit:
        return
    Q = np.eye(n)
    for k in range(L):
        if k == prefix:
            rho_prefix[:] = rho
        r0, r1 = offsets[k], offsets[k + 1]
        count = 0
        for i in range(r0, r1):
            if act[i] > 0.0:
                count += 1
        if count == 0:
            continue
        Jk = np.empty((count, n))
        error = np.empty(count)
        row = 0
        for i in range(r0, r1):
            if act[i] > 0.0:
                Jk[row] = J[i]
                error[row] = xdot[i]
                row += 1
        error -= mv(Jk, rho)
        W = mm(Jk, Q)
        tol = rtol * frobenius(Jk)
        # A level whose space is used up: every singular value of W is at
        # most ||W||_F <= tol (with a margin for the SVD's own round-off),
        # so the SVD would give rank 0 and change neither rho nor Q.
        if frobenius(W) * (1.0 + 1e-9) <= tol:
            continue
        # Fast path: every singular value of W above tol (and above the svd
        # form's threshold) with W W^T well conditioned: W^# = W^T G^{-1},
        # G = W W^T (+ mu^2 I for dls), the same map without the SVD.
        G = mm(W, W.T)
        trace = _trace(G)
        shift = max(tol * tol, TP_FAST_RATIO * trace)
        if form == FORM_SVD:
            shift = max(shift, reg_threshold * reg_threshold)
        fast = False
        if _GRAM_MIN < trace < _GRAM_MAX:  # G = W W^T neither under- nor overflows
            _, fast = cholesky(G, shift)
        if fast:
            if form == FORM_DLS:
                for i in range(count):
                    G[i, i] += damping * damping
            LG, _ = cholesky(G, 0.0)
            ranks[k] = count
            u = cho_solve(LG, error.reshape((count, 1))).ravel()
            rho += mv(Q, mv(W.T, u))
            Q -= mm(mm(Q, W.T), cho_solve(LG, W))
            continue
        U, s, Vt = np.linalg.svd(W, full_matrices=False)
        g = np.zeros(s.size)
        rank = 0
        for i in range(s.size):
            si = s[i]
            if si > tol:
                rank += 1
                if form == FORM_EXACT:
                    g[i] = 1.0 / si
                elif form == FORM_DLS:
                    g[i] = 1.0 / (si + damping * damping / si)
                else:
                    g[i] = 1.0 / (si + _bell(si, reg_threshold, reg_max) / si)
        ranks[k] = rank
        c = mv(U.T, error)
        c *= g
        rho += mv(Q, mv(Vt.T, c))
        QV = mm(Q, Vt.T)
        for j in range(s.size):
            gs = g[j] * s[j]
            for i in range(n):
                QV[i, j] *= gs
        Q -= mm(QV, Vt)
    if prefix >= L:
        rho_prefix[:] = rho


@njit(cache=True, fastmath=_CONTRACT)
def _hypot(x, y):  # pragma: no cover - compiled
    """``sqrt(x^2 + y^2)``: the plain formula where squaring cannot over- or underflow."""
    big = max(abs(x), abs(y))
    if 1e-150 < big < 1e150:
        return np.sqrt(x * x + y * y)
    return np.hypot(x, y)


@njit(cache=True, fastmath=_CONTRACT)
def eigh_rows(A, n, d, Z, e, ascending):  # pragma: no cover - compiled
    """Eigen decomposition of the leading ``n x n`` block of a small symmetric ``A``.

    Householder tridiagonalization and the implicit QL iteration (tql2 of
    EISPACK, in the form of the public-domain JAMA library), written as
    loops: for the 1-30 sized matrices of a cascade this is 2-3x faster than
    LAPACK's ``dsyevd``, whose time there goes into BLAS calls of a few
    elements. Backward stable like LAPACK's. The reduction works on a full
    symmetric copy, reducing rows from the last up as EISPACK's tred2 does,
    but with the symmetric matrix-vector product and rank-2 update over whole
    rows (contiguous inner loops of one length instead of tred2's triangular
    ones over the lower half). The eigenvectors are kept as the *rows* of
    ``Z`` (JAMA keeps them as columns): the plane rotations of the QL sweeps
    then update two contiguous rows, which vectorizes.

    Args:
        A: symmetric, its leading ``n x n`` block is read (not modified).
        n: size of the block.
        d: out, the eigenvalues in ``d[:n]``, ascending if ``ascending``.
        Z: out, ``Z[j, :n]`` the unit eigenvector of ``d[j]``.
        e: workspace, at least ``n`` entries.
        ascending: sort the eigenpairs (a selection sort of rows); the
            cascade's spectral maps are entry-wise and skip it.

    Returns:
        False if an eigenvalue took more than 60 QL iterations (the caller
        then falls back to ``np.linalg.eigh``).
    """
    for i in range(n):
        e[i] = 0.0
        for j in range(n):
            Z[i, j] = A[j, i]
    if n == 1:
        d[0] = A[0, 0]
        Z[0, 0] = 1.0
        return True
    # Householder reduction of rows i = n-1 .. 1 of the symmetric copy W in Z:
    # H_i = I - u u^T / h maps W[i, :i] onto its last entry; u (of the row
    # scaled to unit 1-norm) is kept in Z[i, :i] and h in Z[i, i] once d[i]
    # is read: W[:i, :i] <- H_i W[:i, :i] H_i touches neither
    for i in range(n - 1, 0, -1):
        d[i] = Z[i, i]
        scale = 0.0
        for k in range(i):
            scale += abs(Z[i, k])
        if scale == 0.0:
            e[i] = 0.0
            Z[i, i] = 0.0
            continue
        h = 0.0
        if scale > 1e-300:
            rscale = 1.0 / scale
            for k in range(i):
                Z[i, k] *= rscale
                h += Z[i, k] * Z[i, k]
        else:
            for k in range(i):
                Z[i, k] /= scale
                h += Z[i, k] * Z[i, k]
        f = Z[i, i - 1]
        g = np.sqrt(h)
        if f > 0:
            g = -g
        e[i] = scale * g
        h = h - f * g
        Z[i, i - 1] = f - g
        Z[i, i] = h
        rh = 1.0 / h  # h >= 1 / i: the row was scaled to unit 1-norm
        # p = W u / h into e[:i] (free: a later step j < i writes e[j]), then
        # q = p - (u^T p / 2 h) u and W -= u q^T + q u^T
        kk = 0.0
        for j in range(i):
            s = 0.0
            for k in range(i):
                s += Z[j, k] * Z[i, k]
            s *= rh
            e[j] = s
            kk += Z[i, j] * s
        kk *= 0.5 * rh
        for j in range(i):
            e[j] -= kk * Z[i, j]
        for j in range(i):
            uj = Z[i, j]
            qj = e[j]
            for k in range(i):
                Z[j, k] -= uj * e[k] + qj * Z[i, k]
    d[0] = Z[0, 0]
    # accumulate V^T = H_1 H_2 ... H_{n-1} in Z (rows: columns of V)
    Z[0, 0] = 1.0
    for i in range(1, n):
        # the identity row and column i - 1 join the block
        for k in range(i - 1):
            Z[i - 1, k] = 0.0
            Z[k, i - 1] = 0.0
        Z[i - 1, i - 1] = 1.0
        h = Z[i, i]
        if h != 0.0:
            rh = 1.0 / h
            for r in range(i):
                s = 0.0
                for k in range(i):
                    s += Z[r, k] * Z[i, k]
                s *= rh
                for k in range(i):
                    Z[r, k] -= s * Z[i, k]
    for k in range(n - 1):
        Z[n - 1, k] = 0.0
        Z[k, n - 1] = 0.0
    Z[n - 1, n - 1] = 1.0
    e[0] = 0.0
    # tql2
    for i in range(1, n):
        e[i - 1] = e[i]
    e[n - 1] = 0.0
    f = 0.0
    tst1 = 0.0
    eps = 2.0**-52
    for lo in range(n):
        tst1 = max(tst1, abs(d[lo]) + abs(e[lo]))
        m = lo
        while m < n - 1:
            if abs(e[m]) <= eps * tst1:
                break
            m += 1
        if m > lo:
            it = 0
            while True:
                it += 1
                if it > 60:
                    return False
                g = d[lo]
                p = (d[lo + 1] - g) / (2.0 * e[lo])
                r = _hypot(p, 1.0)
                if p < 0:
                    r = -r
                d[lo] = e[lo] / (p + r)
                d[lo + 1] = e[lo] * (p + r)
                dl1 = d[lo + 1]
                h = g - d[lo]
                for i in range(lo + 2, n):
                    d[i] -= h
                f = f + h
                p = d[m]
                c = 1.0
                c2 = c
                c3 = c
                el1 = e[lo + 1]
                s = 0.0
                s2 = 0.0
                for i in range(m - 1, lo - 1, -1):
                    c3 = c2
                    c2 = c
                    s2 = s
                    g = c * e[i]
                    h = c * p
                    ei = e[i]
                    di = d[i]
                    if 1e-150 < max(abs(p), abs(ei)) < 1e150:  # no over- or underflow
                        # the next p = c d_i - s g = (p d_i - e_i g) / r, and
                        # 1 / r = sqrt(x) / x: the square root and the
                        # division run side by side, not one after the other
                        # (the sweep is a chain of these rotations, its time
                        # their latency)
                        x = p * p + ei * ei
                        num = p * di - ei * g
                        r = np.sqrt(x)
                        inv = 1.0 / x
                        e[i + 1] = s * r
                        s = (ei * inv) * r
                        c = (p * inv) * r
                        p = (num * inv) * r
                    else:
                        r = np.hypot(p, ei)
                        e[i + 1] = s * r
                        s = ei / r
                        c = p / r
                        p = c * di - s * g
                    d[i + 1] = h + s * (c * g + s * di)
                    for k in range(n):
                        h = Z[i + 1, k]
                        Z[i + 1, k] = s * Z[i, k] + c * h
                        Z[i, k] = c * Z[i, k] - s * h
                # JAMA's -s s2 c3 el1 e[lo] / dl1, the ratio first: el1 e[lo]
                # would underflow (or overflow) for entries near 1e-160 (1e160)
                p = -s * s2 * c3 * el1 * (e[lo] / dl1)
                e[lo] = s * p
                d[lo] = c * p
                if not abs(e[lo]) > eps * tst1:
                    break
        d[lo] = d[lo] + f
        e[lo] = 0.0
    if not ascending:
        return True
    for i in range(n - 1):
        k = i
        p = d[i]
        for j in range(i + 1, n):
            if d[j] < p:
                k = j
                p = d[j]
        if k != i:
            d[k] = d[i]
            d[i] = p
            for j in range(n):
                p = Z[i, j]
                Z[i, j] = Z[k, j]
                Z[k, j] = p
    return True


@njit(cache=True, fastmath=_CONTRACT)
def symmetric_eigh(A):  # pragma: no cover - compiled
    """``A = V diag(d) V^T`` of a small symmetric ``A`` (:func:`eigh_rows`, columns out).

    Returns:
        ``d`` ascending, shape (n,); ``V`` orthonormal columns, shape (n, n),
        C-contiguous; and False if the QL iteration did not converge.
    """
    n = A.shape[0]
    d = np.empty(n)
    Z = np.empty((n, n))
    ok = eigh_rows(A, n, d, Z, np.empty(n), np.bool_(True))
    return d, np.ascontiguousarray(Z.T), ok


@njit(cache=True, fastmath=_CONTRACT)
def _eigh_psd(A, n, d, Z, e):  # pragma: no cover - compiled
    """:func:`eigh_rows` of a symmetric PSD block, LAPACK if it fails, eigenvalues clipped at 0.

    The eigenpairs come in no particular order (LAPACK's: ascending).
    """
    if not eigh_rows(A, n, d, Z, e, np.bool_(False)):
        s, V = np.linalg.eigh(np.ascontiguousarray(A[:n, :n]))
        for i in range(n):
            d[i] = s[i]
            for j in range(n):
                Z[i, j] = V[j, i]
    for i in range(n):
        if d[i] < 0.0:
            d[i] = 0.0


@njit(cache=True, fastmath=_CONTRACT)
def _icat_map_into(s, count, damped, reg_threshold, reg_max, tol, f):  # pragma: no cover
    """Spectral map of iCAT: eigenvalues ``s[:count]``, any order, into ``f`` (``ICAT._map``)."""
    cut = _DAMPED_ZERO if damped else tol
    high = max(reg_threshold, cut)
    for i in range(count):
        si = s[i]
        if si > high:
            f[i] = 1.0 / si
        elif damped:
            denom = si * si + _bell(si, reg_threshold, reg_max)
            f[i] = si / denom if si > _DAMPED_ZERO else 0.0
        else:
            denom = si + _bell(si, reg_threshold, reg_max)
            f[i] = 1.0 / denom if denom > tol else 0.0


@njit(cache=True, fastmath=_CONTRACT)
def _cholesky_into(A, m, shift, L):  # pragma: no cover - compiled
    """Lower Cholesky factor of ``A[:m, :m] - shift I`` into ``L``; False if not PD."""
    for j in range(m):
        d = A[j, j] - shift
        for k in range(j):
            d -= L[j, k] * L[j, k]
        if not d > 0.0:
            return False
        d = np.sqrt(d)
        L[j, j] = d
        for i in range(j + 1, m):
            v = A[i, j]
            for k in range(j):
                v -= L[i, k] * L[j, k]
            L[i, j] = v / d
    return True


@njit(cache=True, fastmath=_CONTRACT)
def _gram_fast(G, m, shift, LG):  # pragma: no cover - compiled
    """The fast-path test and factor: True and ``LG LG^T = G`` if ``G - shift I`` is PD."""
    trace = 0.0
    for i in range(m):
        trace += G[i, i]
    if not (_GRAM_MIN < trace < _GRAM_MAX):
        return False
    if not _cholesky_into(G, m, shift, LG):
        return False
    return _cholesky_into(G, m, 0.0, LG)


@njit(cache=True, fastmath=_CONTRACT)
def _pivoted_fast(M, n, r, shift, S, piv, M11, L):  # pragma: no cover - compiled
    """The fast-path test of a PSD ``M`` of rank at most ``r < n``, and its factor.

    Greedy diagonal pivoting picks ``r`` rows, ``piv[:r]``; True when the
    principal submatrix ``M11 = M[piv, piv]`` minus ``shift I`` is positive
    definite, and then ``L L^T = M11``. By Cauchy interlacing every non-zero
    eigenvalue of ``M`` is then above ``shift`` too (its ``r`` largest are at
    least those of ``M11``; rank ``<= r`` makes the others zero).
    """
    trace = 0.0
    for i in range(n):
        trace += M[i, i]
    if not (_GRAM_MIN < trace < _GRAM_MAX):
        return False
    for i in range(n):
        piv[i] = i
        for j in range(n):
            S[i, j] = M[i, j]
        S[i, i] -= shift
    for j in range(r):
        best = j
        for i in range(j + 1, n):
            if S[i, i] > S[best, best]:
                best = i
        pivot = S[best, best]
        if not pivot > 0.0:
            return False
        if best != j:
            piv[j], piv[best] = piv[best], piv[j]
            for q in range(n):
                S[j, q], S[best, q] = S[best, q], S[j, q]
            for q in range(n):
                S[q, j], S[q, best] = S[q, best], S[q, j]
        pivot = np.sqrt(pivot)
        S[j, j] = pivot
        # row j, not column j (equal: S stays symmetric): contiguous inner loops
        for i in range(j + 1, n):
            S[j, i] /= pivot
        for i in range(j + 1, n):
            c = S[j, i]
            for q in range(j + 1, n):
                S[i, q] -= c * S[j, q]
    for i in range(r):
        for j in range(r):
            M11[i, j] = M[piv[i], piv[j]]
    return _cholesky_into(M11, r, 0.0, L)


@njit(cache=True, fastmath=_CONTRACT)
def _cho_solve_vec(L, m, x):  # pragma: no cover - compiled
    """``x <- (L L^T)^{-1} x`` for the leading ``m x m`` lower-triangular block of ``L``."""
    for i in range(m):
        t = x[i]
        for j in range(i):
            t -= L[i, j] * x[j]
        x[i] = t / L[i, i]
    for i in range(m - 1, -1, -1):
        t = x[i]
        for j in range(i + 1, m):
            t -= L[j, i] * x[j]
        x[i] = t / L[i, i]


@njit(cache=True, fastmath=_CONTRACT)
def _spectral_vec(Z, f, m, x, y):  # pragma: no cover - compiled
    """``x <- V diag(f) V^T x``, the rows of ``Z`` the eigenvectors (``y``: workspace)."""
    for j in range(m):
        t = 0.0
        for i in range(m):
            t += Z[j, i] * x[i]
        y[j] = f[j] * t
    for i in range(m):
        x[i] = 0.0
    for j in range(m):
        c = y[j]
        for i in range(m):
            x[i] += c * Z[j, i]


@njit(cache=True, fastmath=_CONTRACT)
def icat_cascade(
    J, xdot, act, offsets, n, damped, reg_threshold, reg_max, eta, prefix, limit, ranks, out
):  # pragma: no cover - compiled
    """The iCAT cascade (``ICAT._cascade_numpy``, same numbers, fewer operations).

    ``ranks`` (L,) and ``out`` (``2 n + 1``): the caller's arrays,
    overwritten (see the module docstring).

    Per level, on its active rows only (a row with activation 0 changes
    nothing: its column of ``T`` and of ``W`` is zero):

    - ``T^T = A^{3/2} G^{#f} Y`` with ``G = Y Y^T``, ``Y = A^{1/2} X``: a
      Cholesky solve where the fast path holds for ``G``, else its eigen
      decomposition ``G = U S U^T`` (m x m, not n x n).
    - ``W`` only enters through ``u = W err = X M^{#f} X^T A^2 err``:
      ``M^{#f}`` is applied to one vector (``W = X T`` while ``Q = I``). The
      fast path for ``M`` has two forms. If ``rank(M)`` may be ``n``, a
      Cholesky factorization of ``M - shift I``. Otherwise (the active rows
      so far, which bound the rank, are fewer than ``n``: ``n - r`` eigenvalues
      are exactly 0 and map to 0, or see nothing of ``X^T``) a pivoted one of
      ``r`` steps (:func:`_pivoted_fast`); only where both fail, the n x n
      eigen decomposition.
    - After the last active level ``Q`` is not needed: neither ``T`` as a
      matrix nor ``Q``'s update is computed there, ``T u`` is a product of
      vectors.

    Every matrix lives in one allocation made per call (sized by the largest
    level) and every product is a loop over its leading block: at n = 6..30
    an allocation or a BLAS call costs more than the arithmetic. ``T`` is
    kept transposed (``Tt``, m x n) and eigenvectors as rows, so that the
    inner loops run along contiguous rows.

    ``limit``: see :func:`tp_cascade`.
    """
    L = offsets.size - 1
    out[:] = 0.0
    ranks[:] = 0
    rho = out[:n]
    rho_prefix = out[n : 2 * n]
    out[-1] = _largest(J)
    if out[-1] > limit:
        return
    mmax = 1
    final = -1  # the last level with an active row: Q is not needed after it
    for k in range(L):
        mmax = max(mmax, offsets[k + 1] - offsets[k])
        for i in range(offsets[k], offsets[k + 1]):
            if act[i] != 0.0:
                final = k
                break
    big = max(mmax, n)
    # two allocations, their slices the matrices and vectors below (views
    # along the first axis: no reshape call)
    mats = np.empty((13, big, big))
    X, Y, Tt, B = mats[0], mats[1], mats[2], mats[3]  # (m, n)
    G, LG, ZG = mats[4], mats[5], mats[6]  # (m, m): Gram matrix, its factor, eigenvectors
    Q, M, S, ZM, M11 = mats[7], mats[8], mats[9], mats[10], mats[11]  # (n, n)
    QT = mats[12]  # (n, m)
    vecs = np.empty((14, big))
    dG, fG, d, e, f = vecs[0], vecs[1], vecs[2], vecs[3], vecs[4]
    a, a32, err, u, t, w = vecs[5], vecs[6], vecs[7], vecs[8], vecs[9], vecs[10]
    x1, x2, v = vecs[11], vecs[12], vecs[13]
    rows = np.empty(mmax, np.int64)
    piv = np.empty(n, np.int64)
    for p in range(n):
        for q in range(n):
            Q[p, q] = 0.0
        Q[p, p] = 1.0
    identity = True
    # counters start as np.int64: a literal 0 would make numba compile every
    # callee once more for the constant's type while it infers the loop's
    used = np.int64(0)  # active rows of the levels so far: a bound on the rank of M
    for k in range(L):
        if k == prefix:
            rho_prefix[:] = rho
        r0 = offsets[k]
        m = offsets[k + 1] - r0
        # the active rows; rows with activation 0 change nothing
        scale = 0.0  # ||J_k||_F^2, over every row
        ma = np.int64(0)
        for i in range(m):
            Ji = J[r0 + i]
            for q in range(n):
                scale += Ji[q] * Ji[q]
            if act[r0 + i] != 0.0:
                rows[ma] = r0 + i
                a[ma] = act[r0 + i]
                ma += 1
        if ma == 0:
            continue
        used += ma
        last = k == final
        # X = J_k Q, Y = A^{1/2} X, err = xdot - J_k rho, on the active rows
        for i in range(ma):
            Ji = J[rows[i]]
            if identity:
                for q in range(n):
                    X[i, q] = Ji[q]
            else:
                for q in range(n):
                    X[i, q] = 0.0
                for p in range(n):
                    c = Ji[p]
                    if c != 0.0:
                        for q in range(n):
                            X[i, q] += c * Q[p, q]
            s = xdot[rows[i]]
            for q in range(n):
                s -= Ji[q] * rho[q]
            err[i] = s
            sa = np.sqrt(a[i])
            a32[i] = a[i] * sa
            for q in range(n):
                Y[i, q] = sa * X[i, q]
        for i in range(ma):
            for j in range(i + 1):
                s = 0.0
                for q in range(n):
                    s += Y[i, q] * Y[j, q]
                G[i, j] = s
                G[j, i] = s
        tol = max(m, n) * _EPS * scale
        high = max(reg_threshold, _DAMPED_ZERO if damped else tol)
        trace = 0.0
        for i in range(ma):
            trace += G[i, i]
        # Fast path: every eigenvalue of G above the map's threshold, where
        # f(s) = 1 / s: G^{#f} = G^{-1}, a Cholesky solve.
        gfast = _gram_fast(G, ma, max(high, ICAT_FAST_RATIO * trace), LG)
        if gfast:
            ranks[k] = ma
        else:
            _eigh_psd(G, ma, dG, ZG, e)  # rows of ZG: U^T
            _icat_map_into(dG, ma, damped, reg_threshold, reg_max, tol, fG)
            small = 0
            for i in range(ma):
                if dG[i] <= tol:
                    small += 1
            ranks[k] = ma - small
        if not last:
            # T^T = A^{3/2} G^{#f} Y, needed for Q's update
            if gfast:
                for i in range(ma):
                    for q in range(n):
                        s = Y[i, q]
                        for j in range(i):
                            s -= LG[i, j] * B[j, q]
                        B[i, q] = s / LG[i, i]
                for i in range(ma - 1, -1, -1):
                    for q in range(n):
                        s = B[i, q]
                        for j in range(i + 1, ma):
                            s -= LG[j, i] * B[j, q]
                        B[i, q] = s / LG[i, i]
                for i in range(ma):
                    for q in range(n):
                        Tt[i, q] = a32[i] * B[i, q]
            else:
                # B = f(S) U^T Y, then T^T = A^{3/2} U B
                for j in range(ma):
                    for q in range(n):
                        B[j, q] = 0.0
                    for i in range(ma):
                        c = ZG[j, i]
                        for q in range(n):
                            B[j, q] += c * Y[i, q]
                    for q in range(n):
                        B[j, q] *= fG[j]
                for i in range(ma):
                    for q in range(n):
                        Tt[i, q] = 0.0
                    for j in range(ma):
                        c = ZG[j, i]
                        for q in range(n):
                            Tt[i, q] += c * B[j, q]
                    for q in range(n):
                        Tt[i, q] *= a32[i]
        # u = W err
        if identity:
            # W = X T: u = X (T err)
            _t_apply(last, gfast, LG, ZG, fG, ma, n, a32, Y, Tt, err, t, w, x2)
        else:
            # W = X M^{#f} X^T A^2, M = X^T A X + eta (I - Q)^T (I - Q)
            for q in range(n):
                x1[q] = 0.0
            for i in range(ma):
                c = a[i] * a[i] * err[i]
                for q in range(n):
                    x1[q] += c * X[i, q]
            _build_m(X, a, ma, Q, n, eta, S, M)
            _m_apply(
                M,
                n,
                x1,
                x2,
                eta,
                ma,
                used,
                scale,
                damped,
                reg_threshold,
                reg_max,
                S,
                piv,
                M11,
                ZM,
                d,
                e,
                f,
            )
        for i in range(ma):
            s = 0.0
            for q in range(n):
                s += X[i, q] * x2[q]
            u[i] = s
        # v = T u
        _t_apply(last, gfast, LG, ZG, fG, ma, n, a32, Y, Tt, u, t, w, v)
        if identity:
            for q in range(n):
                rho[q] += v[q]
        else:
            for p in range(n):
                s = 0.0
                for q in range(n):
                    s += Q[p, q] * v[q]
                rho[p] += s
        if not last:
            if identity:
                # Q = I - T X
                for p in range(n):
                    for q in range(n):
                        Q[p, q] = 0.0
                    Q[p, p] = 1.0
                for j in range(ma):
                    for p in range(n):
                        c = Tt[j, p]
                        if c != 0.0:
                            for q in range(n):
                                Q[p, q] -= c * X[j, q]
            else:
                # Q -= (Q T) X
                for p in range(n):
                    for j in range(ma):
                        s = 0.0
                        for q in range(n):
                            s += Q[p, q] * Tt[j, q]
                        QT[p, j] = s
                for p in range(n):
                    for j in range(ma):
                        c = QT[p, j]
                        if c != 0.0:
                            for q in range(n):
                                Q[p, q] -= c * X[j, q]
        identity = False
    if prefix >= L:
        rho_prefix[:] = rho


@njit(cache=True, fastmath=_CONTRACT)
def _t_apply(last, gfast, LG, ZG, fG, ma, n, a32, Y, Tt, src, t, w, out):  # pragma: no cover
    """``out <- T src`` for the level's ``T`` (``ma`` active rows, ``n`` variables).

    On the last active level ``T`` is not formed: ``Y^T G^{#f} (a^{3/2} src)``
    (``t`` and ``w`` are scratch); otherwise it is read from ``Tt`` (``T``
    transposed).
    """
    if last:
        for i in range(ma):
            t[i] = a32[i] * src[i]
        _gram_apply(gfast, LG, ZG, fG, ma, t, w)
        for q in range(n):
            s = 0.0
            for i in range(ma):
                s += Y[i, q] * t[i]
            out[q] = s
    else:
        for q in range(n):
            s = 0.0
            for i in range(ma):
                s += Tt[i, q] * src[i]
            out[q] = s


@njit(cache=True, fastmath=_CONTRACT)
def _gram_apply(fast, LG, ZG, fG, m, x, y):  # pragma: no cover - compiled
    """``x <- G^{#f} x``: the Cholesky solve on the fast path, else the spectral map."""
    if fast:
        _cho_solve_vec(LG, m, x)
    else:
        _spectral_vec(ZG, fG, m, x, y)


@njit(cache=True, fastmath=_CONTRACT)
def _build_m(X, a, m, Q, n, eta, IQ, M):  # pragma: no cover - compiled
    """``M = X^T A X + eta (I - Q)^T (I - Q)`` (``X^T A X``: lower triangle, mirrored).

    ``(I - Q)^T (I - Q)`` is summed over full rows of ``n``: more products
    than its triangle, but inner loops of one length, which run faster at
    these sizes; ``M[p, q]`` and ``M[q, p]`` sum the same products in the
    same order, so the sum is exactly symmetric.
    """
    for p in range(n):
        for q in range(n):
            IQ[p, q] = -Q[p, q]
        IQ[p, p] += 1.0
    for p in range(n):
        for q in range(n):
            M[p, q] = 0.0
    if eta != 0.0:
        for r in range(n):
            for p in range(n):
                c = IQ[r, p]
                if c != 0.0:
                    for q in range(n):
                        M[p, q] += c * IQ[r, q]
        for p in range(n):
            for q in range(p + 1):
                M[p, q] *= eta
    for i in range(m):
        ai = a[i]
        for p in range(n):
            c = ai * X[i, p]
            for q in range(p + 1):
                M[p, q] += c * X[i, q]
    for p in range(n):
        for q in range(p):
            M[q, p] = M[p, q]


@njit(cache=True, fastmath=_CONTRACT)
def _m_apply(
    M, n, x1, x2, eta, ma, used, scale, damped, reg_threshold, reg_max, S, piv, M11, ZM, d, e, f
):  # pragma: no cover - compiled
    """``x2 = M^{#f} x1`` on the part of ``x1`` in ``range(M)`` (all of it, for iCAT's ``x1``)."""
    trace = 0.0
    for p in range(n):
        trace += M[p, p]
    cut = _DAMPED_ZERO if damped else n * _EPS * max(scale, trace)
    shift = max(reg_threshold, cut, ICAT_FAST_RATIO * trace)
    # rank(M) <= the active rows so far (eta > 0) or of this level (eta = 0)
    rank = used if eta != 0.0 else ma
    if rank >= n:
        if _gram_fast(M, n, shift, ZM):
            for q in range(n):
                x2[q] = x1[q]
            _cho_solve_vec(ZM, n, x2)
            return
    elif _pivoted_fast(M, n, rank, shift, S, piv, M11, ZM):
        # x1 in range(M): x2 = [M11^{-1} x1[piv]; 0] solves M x2 = x1, and
        # X x2 (all that is used) does not see the null space of M
        for i in range(rank):
            d[i] = x1[piv[i]]
        _cho_solve_vec(ZM, rank, d)
        for q in range(n):
            x2[q] = 0.0
        for i in range(rank):
            x2[piv[i]] = d[i]
        return
    _eigh_psd(M, n, d, ZM, e)  # rows of ZM: V^T, in no order
    top = 0.0
    for i in range(n):
        top = max(top, d[i])
    tol2 = n * _EPS * max(scale, top)
    _icat_map_into(d, n, damped, reg_threshold, reg_max, tol2, f)
    for q in range(n):
        x2[q] = x1[q]
    _spectral_vec(ZM, f, n, x2, e)
