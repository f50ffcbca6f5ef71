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

Both return one float64 array (one array crosses back into Python faster
than three): ``out[:n]`` the answer ``ydot``, ``out[n:2n]`` the partial
answer after the first ``prefix`` levels, ``out[2n:2n + L]`` the rank each
level saw (whole numbers) and ``out[-1]`` the largest ``|J_ij|``, checked
against the caller's ``limit`` before the cascade runs; :func:`split_output`
cuts it. The readable numpy references are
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
the shift, where the decomposition's own decision is as ambiguous. The
tests cross-check both against the numpy loop
(tests/test_kernels_analytic.py).

This module imports numba: only the backends import it, on first use.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["tp_cascade", "icat_cascade", "split_output", "FORM_EXACT", "FORM_DLS", "FORM_SVD"]

#: ``tp``'s pseudo-inverse forms, as integer codes for the kernel.
FORM_EXACT, FORM_DLS, FORM_SVD = 0, 1, 2

_EPS = np.finfo(np.float64).eps
_DAMPED_ZERO = 1e-8  # tpqp.linalg.DAMPED_ZERO_THRESHOLD (no tpqp import here)


def split_output(out: np.ndarray, n: int, levels: int) -> tuple[np.ndarray, ...]:
    """``(rho, rho_prefix, ranks)`` of a kernel's output; ranks as int64, shape (levels,)."""
    return out[:n], out[n : 2 * n], out[2 * n : 2 * n + levels].astype(np.int64)


@njit(cache=True)
def _largest(J):  # pragma: no cover - compiled
    """``max |J_ij|`` (0 for an empty ``J``)."""
    largest = 0.0
    for value in J.ravel():
        if abs(value) > largest:
            largest = abs(value)
    return largest


@njit(cache=True)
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


@njit(cache=True)
def _bell(s, threshold, peak):  # pragma: no cover - compiled
    """Raised cosine ``peak (1 + cos(pi s / threshold)) / 2`` below ``threshold``, else 0."""
    if s < threshold:
        return (0.5 * peak) * (1.0 + np.cos((np.pi / threshold) * s))
    return 0.0


@njit(cache=True)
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


@njit(cache=True)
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


@njit(cache=True)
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


@njit(cache=True)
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


@njit(cache=True)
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


@njit(cache=True)
def tp_cascade(
    J, xdot, act, offsets, n, form, rtol, damping, reg_threshold, reg_max, prefix, limit
):  # pragma: no cover - compiled
    """The ``tp`` cascade: ``rho += Q W^# (xdot - J rho)``, ``Q -= Q W^# W`` per level.

    Rows with activation 0 are left out of their level. ``form`` is
    :data:`FORM_EXACT`, :data:`FORM_DLS` or :data:`FORM_SVD`; singular
    values ``s <= rtol ||J_k||_F`` of ``W = J_k Q`` map to 0.

    The last entry of the output is ``max |J_ij|``; above ``limit`` the
    cascade does not run (the answer is left zero) and the caller refuses
    the stack.
    """
    L = offsets.size - 1
    out = np.zeros(2 * n + L + 1)
    rho = out[:n]
    rho_prefix = out[n : 2 * n]
    ranks = out[2 * n : 2 * n + L]
    out[-1] = _largest(J)
    if out[-1] > limit:
        return out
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
    return out


@njit(cache=True)
def _hypot(x, y):  # pragma: no cover - compiled
    """``sqrt(x^2 + y^2)``: the plain formula where squaring cannot over- or underflow."""
    big = max(abs(x), abs(y))
    if 1e-150 < big < 1e150:
        return np.sqrt(x * x + y * y)
    return np.hypot(x, y)


@njit(cache=True)
def eigh_rows(A, n, d, Z, e):  # pragma: no cover - compiled
    """Eigen decomposition of the leading ``n x n`` block of a small symmetric ``A``.

    Householder tridiagonalization and the implicit QL iteration (tred2 and
    tql2 of EISPACK, in the form of the public-domain JAMA library), written
    as loops: for the 1-30 sized matrices of a cascade this is 2-3x faster
    than LAPACK's ``dsyevd``, whose time there goes into BLAS calls of a
    few elements. Backward stable like LAPACK's. The eigenvectors are kept
    as the *rows* of ``Z`` (JAMA keeps them as columns): the plane rotations
    of the QL sweeps then update two contiguous rows, which vectorizes.

    Args:
        A: symmetric, its leading ``n x n`` block is read (not modified).
        n: size of the block.
        d: out, eigenvalues ascending in ``d[:n]``.
        Z: out, ``Z[j, :n]`` the unit eigenvector of ``d[j]``.
        e: workspace, at least ``n`` entries.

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
    # tred2, with V[a, b] stored as Z[b, a]
    for j in range(n):
        d[j] = Z[j, n - 1]
    for i in range(n - 1, 0, -1):
        scale = 0.0
        h = 0.0
        for k in range(i):
            scale += abs(d[k])
        if scale == 0.0:
            e[i] = d[i - 1]
            for j in range(i):
                d[j] = Z[j, i - 1]
                Z[j, i] = 0.0
                Z[i, j] = 0.0
        else:
            for k in range(i):
                d[k] /= scale
                h += d[k] * d[k]
            f = d[i - 1]
            g = np.sqrt(h)
            if f > 0:
                g = -g
            e[i] = scale * g
            h = h - f * g
            d[i - 1] = f - g
            for j in range(i):
                e[j] = 0.0
            for j in range(i):
                f = d[j]
                Z[i, j] = f
                g = e[j] + Z[j, j] * f
                for k in range(j + 1, i):
                    g += Z[j, k] * d[k]
                    e[k] += Z[j, k] * f
                e[j] = g
            f = 0.0
            for j in range(i):
                e[j] /= h
                f += e[j] * d[j]
            hh = f / (h + h)
            for j in range(i):
                e[j] -= hh * d[j]
            for j in range(i):
                f = d[j]
                g = e[j]
                for k in range(j, i):
                    Z[j, k] -= f * e[k] + g * d[k]
                d[j] = Z[j, i - 1]
                Z[j, i] = 0.0
        d[i] = h
    for i in range(n - 1):
        Z[i, n - 1] = Z[i, i]
        Z[i, i] = 1.0
        h = d[i + 1]
        if h != 0.0:
            for k in range(i + 1):
                d[k] = Z[i + 1, k] / h
            for j in range(i + 1):
                g = 0.0
                for k in range(i + 1):
                    g += Z[i + 1, k] * Z[j, k]
                for k in range(i + 1):
                    Z[j, k] -= g * d[k]
        for k in range(i + 1):
            Z[i + 1, k] = 0.0
    for j in range(n):
        d[j] = Z[j, n - 1]
        Z[j, n - 1] = 0.0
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
                    if 1e-150 < max(abs(p), abs(ei)) < 1e150:  # no over- or underflow
                        r = np.sqrt(p * p + ei * ei)
                        e[i + 1] = s * r
                        rinv = 1.0 / r  # one division on the iteration's critical path
                        s = ei * rinv
                        c = p * rinv
                    else:
                        r = np.hypot(p, ei)
                        e[i + 1] = s * r
                        s = ei / r
                        c = p / r
                    p = c * d[i] - s * g
                    d[i + 1] = h + s * (c * g + s * d[i])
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


@njit(cache=True)
def symmetric_eigh(A):  # pragma: no cover - compiled
    """``A = V diag(d) V^T`` of a small symmetric ``A`` (:func:`eigh_rows`, columns out).

    Returns:
        ``d`` ascending, shape (n,); ``V`` orthonormal columns, shape (n, n),
        C-contiguous; and False if the QL iteration did not converge.
    """
    n = A.shape[0]
    d = np.empty(n)
    Z = np.empty((n, n))
    ok = eigh_rows(A, n, d, Z, np.empty(n))
    return d, np.ascontiguousarray(Z.T), ok


@njit(cache=True)
def _eigh_psd(A, n, d, Z, e):  # pragma: no cover - compiled
    """:func:`eigh_rows` of a symmetric PSD block, LAPACK if it fails, eigenvalues clipped at 0."""
    if not eigh_rows(A, n, d, Z, e):
        s, V = np.linalg.eigh(np.ascontiguousarray(A[:n, :n]))
        for i in range(n):
            d[i] = s[i]
            for j in range(n):
                Z[i, j] = V[j, i]
    for i in range(n):
        if d[i] < 0.0:
            d[i] = 0.0


@njit(cache=True)
def _icat_map_into(s, count, damped, reg_threshold, reg_max, tol, f):  # pragma: no cover
    """Spectral map of iCAT: ascending eigenvalues ``s[:count]`` into ``f`` (``ICAT._map``)."""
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


@njit(cache=True)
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


@njit(cache=True)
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


@njit(cache=True)
def _block(work, start, rows, cols):  # pragma: no cover - compiled
    """The ``(rows, cols)`` C-contiguous view of ``work[start:]`` and the next free index."""
    stop = start + rows * cols
    return work[start:stop].reshape((rows, cols)), stop


@njit(cache=True)
def icat_cascade(
    J, xdot, act, offsets, n, damped, reg_threshold, reg_max, eta, prefix, limit
):  # pragma: no cover - compiled
    """The iCAT cascade (``ICAT._cascade_numpy``, same steps).

    ``T = Y^T U f(S) U^T A^{3/2}`` from the eigen decomposition
    ``Y Y^T = U S U^T`` of ``Y = A^{1/2} X``; ``W = X T`` while ``Q = I``,
    else ``W = X V f(S_2) V^T X^T A^2`` with ``M = X^T A X + eta (I-Q)^T (I-Q)
    = V S_2 V^T``.

    Every matrix lives in a buffer allocated once per call (sized by the
    largest level) and every product is a loop over its leading block: at
    n = 6..30 an allocation or a BLAS call costs more than the arithmetic.
    ``T`` is kept transposed (``Tt``, m x n) and eigenvectors as rows, so
    that the inner loops run along contiguous rows. Where the fast path
    holds for ``M``, ``W = H^T H A^2`` with ``H = L^{-1} X^T`` and
    ``L L^T = M`` (one triangular solve).

    ``limit``: see :func:`tp_cascade`.
    """
    L = offsets.size - 1
    out = np.zeros(2 * n + L + 1)
    rho = out[:n]
    rho_prefix = out[n : 2 * n]
    ranks = out[2 * n : 2 * n + L]
    out[-1] = _largest(J)
    if out[-1] > limit:
        return out
    mmax = 1
    for k in range(L):
        mmax = max(mmax, offsets[k + 1] - offsets[k])
    big = max(mmax, n)
    # one allocation, carved into the matrices below (C-contiguous views)
    work = np.empty(4 * mmax * n + 3 * mmax * mmax + 3 * n * n + 2 * n * mmax + big * big)
    X, at = _block(work, 0, mmax, n)
    Y, at = _block(work, at, mmax, n)
    Tt, at = _block(work, at, mmax, n)
    B, at = _block(work, at, mmax, n)
    G, at = _block(work, at, mmax, mmax)
    LG, at = _block(work, at, mmax, mmax)
    W, at = _block(work, at, mmax, mmax)
    Q, at = _block(work, at, n, n)
    M, at = _block(work, at, n, n)
    IQ, at = _block(work, at, n, n)
    H, at = _block(work, at, n, mmax)
    QT, at = _block(work, at, n, mmax)
    Z, at = _block(work, at, big, big)
    vectors = np.empty(3 * big + 3 * mmax + n)
    d, at = _block(vectors, 0, 1, big)
    e, at = _block(vectors, at, 1, big)
    f, at = _block(vectors, at, 1, big)
    a32, at = _block(vectors, at, 1, mmax)
    err, at = _block(vectors, at, 1, mmax)
    u, at = _block(vectors, at, 1, mmax)
    v, at = _block(vectors, at, 1, n)
    d, e, f, a32, err, u, v = d[0], e[0], f[0], a32[0], err[0], u[0], v[0]
    for p in range(n):
        for q in range(n):
            Q[p, q] = 0.0
        Q[p, p] = 1.0
    identity = True
    for k in range(L):
        if k == prefix:
            rho_prefix[:] = rho
        r0 = offsets[k]
        m = offsets[k + 1] - r0
        on = False
        for i in range(m):
            if act[r0 + i] != 0.0:
                on = True
        if not on:
            continue
        # X = J_k Q, Y = A^{1/2} X, scale = ||J_k||_F^2
        scale = 0.0
        for i in range(m):
            Ji = J[r0 + i]
            for q in range(n):
                scale += Ji[q] * Ji[q]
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
            ai = act[r0 + i]
            sa = np.sqrt(ai)
            a32[i] = ai * sa
            for q in range(n):
                Y[i, q] = sa * X[i, q]
        for i in range(m):
            for j in range(i + 1):
                t = 0.0
                for q in range(n):
                    t += Y[i, q] * Y[j, q]
                G[i, j] = t
                G[j, i] = t
        tol = max(m, n) * _EPS * scale
        high = max(reg_threshold, _DAMPED_ZERO if damped else tol)
        trace = 0.0
        for i in range(m):
            trace += G[i, i]
        # Fast path: every eigenvalue of G above the map's threshold, where
        # f(s) = 1 / s: T^T = A^{3/2} G^{-1} Y, a Cholesky solve.
        if _gram_fast(G, m, max(high, ICAT_FAST_RATIO * trace), LG):
            for i in range(m):
                for q in range(n):
                    t = Y[i, q]
                    for j in range(i):
                        t -= LG[i, j] * B[j, q]
                    B[i, q] = t / LG[i, i]
            for i in range(m - 1, -1, -1):
                for q in range(n):
                    t = B[i, q]
                    for j in range(i + 1, m):
                        t -= LG[j, i] * B[j, q]
                    B[i, q] = t / LG[i, i]
            for i in range(m):
                for q in range(n):
                    Tt[i, q] = a32[i] * B[i, q]
            ranks[k] = m
        else:
            _eigh_psd(G, m, d, Z, e)  # rows of Z: U^T
            _icat_map_into(d, m, damped, reg_threshold, reg_max, tol, f)
            small = 0
            for i in range(m):
                if d[i] <= tol:
                    small += 1
            ranks[k] = m - small
            # B = f(S) U^T Y, then T^T = A^{3/2} U B
            for j in range(m):
                for q in range(n):
                    B[j, q] = 0.0
                for i in range(m):
                    c = Z[j, i]
                    for q in range(n):
                        B[j, q] += c * Y[i, q]
                for q in range(n):
                    B[j, q] *= f[j]
            for i in range(m):
                for q in range(n):
                    Tt[i, q] = 0.0
                for j in range(m):
                    c = Z[j, i]
                    for q in range(n):
                        Tt[i, q] += c * B[j, q]
                for q in range(n):
                    Tt[i, q] *= a32[i]
        if identity:
            for i in range(m):
                for j in range(m):
                    t = 0.0
                    for q in range(n):
                        t += X[i, q] * Tt[j, q]
                    W[i, j] = t
        else:
            # M = X^T A X + eta (I - Q)^T (I - Q), lower triangle mirrored
            for p in range(n):
                for q in range(n):
                    IQ[p, q] = -Q[p, q]
                IQ[p, p] += 1.0
            for p in range(n):
                for q in range(n):
                    M[p, q] = 0.0
            for r in range(n):
                for p in range(n):
                    c = IQ[r, p]
                    if c != 0.0:
                        for q in range(p + 1):
                            M[p, q] += c * IQ[r, q]
            for p in range(n):
                for q in range(p + 1):
                    M[p, q] *= eta
            for i in range(m):
                ai = act[r0 + i]
                for p in range(n):
                    c = ai * X[i, p]
                    for q in range(p + 1):
                        M[p, q] += c * X[i, q]
            trace = 0.0
            for p in range(n):
                trace += M[p, p]
                for q in range(p):
                    M[q, p] = M[p, q]
            # the same fast path for M (trace(M) >= s_max bounds its zero cut)
            cut = _DAMPED_ZERO if damped else n * _EPS * max(scale, trace)
            if _gram_fast(M, n, max(reg_threshold, cut, ICAT_FAST_RATIO * trace), Z):
                # H = L^{-1} X^T (L = Z's lower triangle), W = H^T H A^2
                for p in range(n):
                    for i in range(m):
                        t = X[i, p]
                        for q in range(p):
                            t -= Z[p, q] * H[q, i]
                        H[p, i] = t / Z[p, p]
                for i in range(m):
                    for j in range(m):
                        t = 0.0
                        for p in range(n):
                            t += H[p, i] * H[p, j]
                        aj = act[r0 + j]
                        W[i, j] = t * (aj * aj)
            else:
                _eigh_psd(M, n, d, Z, e)  # rows of Z: V^T
                tol2 = n * _EPS * max(scale, d[n - 1])
                _icat_map_into(d, n, damped, reg_threshold, reg_max, tol2, f)
                # B = X V, W = B f(S_2) B^T A^2
                for i in range(m):
                    for p in range(n):
                        t = 0.0
                        for q in range(n):
                            t += X[i, q] * Z[p, q]
                        B[i, p] = t
                for i in range(m):
                    for j in range(m):
                        t = 0.0
                        for p in range(n):
                            t += B[i, p] * f[p] * B[j, p]
                        aj = act[r0 + j]
                        W[i, j] = t * (aj * aj)
        # error, u = W error, v = T u
        for i in range(m):
            t = xdot[r0 + i]
            Ji = J[r0 + i]
            for q in range(n):
                t -= Ji[q] * rho[q]
            err[i] = t
        for i in range(m):
            t = 0.0
            for j in range(m):
                t += W[i, j] * err[j]
            u[i] = t
        for q in range(n):
            v[q] = 0.0
        for j in range(m):
            c = u[j]
            for q in range(n):
                v[q] += c * Tt[j, q]
        if identity:
            # rho += T u, Q = I - T X
            for q in range(n):
                rho[q] += v[q]
            for p in range(n):
                for q in range(n):
                    Q[p, q] = 0.0
                Q[p, p] = 1.0
            for j in range(m):
                for p in range(n):
                    c = Tt[j, p]
                    if c != 0.0:
                        for q in range(n):
                            Q[p, q] -= c * X[j, q]
        else:
            # rho += Q T u, Q -= (Q T) X
            for p in range(n):
                t = 0.0
                for q in range(n):
                    t += Q[p, q] * v[q]
                rho[p] += t
            for p in range(n):
                for j in range(m):
                    t = 0.0
                    for q in range(n):
                        t += Q[p, q] * Tt[j, q]
                    QT[p, j] = t
            for p in range(n):
                for j in range(m):
                    c = QT[p, j]
                    if c != 0.0:
                        for q in range(n):
                            Q[p, q] -= c * X[j, q]
        identity = False
    if prefix >= L:
        rho_prefix[:] = rho
    return out
