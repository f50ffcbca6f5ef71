r"""quadprog's Goldfarb-Idnani routine called from compiled code (numba, ``cache=True``).

The quadprog extension module (``quadprog.cpython-*.so``) exports the C
function it wraps, ``qpgen2_``, the dual active-set method of Goldfarb and
Idnani (1983) for

.. math::

    \min \tfrac12 x^T G x - a^T x \;\text{s.t.}\; C_1^T x = b_1,\; C_2^T x \ge b_2

(``G`` positive definite, column-major arrays, every argument a pointer or an
int). This module loads that library into the process's symbol table
(``llvmlite.binding.load_library_permanently``) and declares the function to
numba by name (``numba.types.ExternalFunction``): the compiled code refers to
the symbol, not to an address, so numba's on-disk cache stays valid across
processes. The signature and the sizes of the arrays come from quadprog's
own source: ``quadprog/solve.QP.c`` (the ``qpgen2_`` comment: ``work`` of
length ``2n + 2q + r(r+5)/2``, ``r = min(n, q)``; returns 0 solved, 1 no
solution, 2 ``G`` not positive definite) and the ``cdef extern`` declaration
of ``quadprog/quadprog.pyx``, in the sdist of quadprog 0.1.14 (the version
this module was checked against, :data:`VERIFIED_VERSION`). With another
quadprog version, no quadprog, or a library that does not export ``qpgen2_``
(Windows builds export only the module's init function), :data:`AVAILABLE` is
False and :data:`REASON` says why; callers then use their Python path.

:func:`solve_dense` solves ``min 1/2 x'Hx + f'x, lo <= Cx <= hi`` as tpqp's
quadprog adapter (:mod:`tpqp.qp.quadprog_`) does: a two-sided row becomes one
or two one-sided rows, infinite sides dropped; here the equality rows
(``lo == hi``, finite) go first as quadprog's ``meq`` equality constraints,
then every upper side (``-C_i x >= -hi_i``), then every lower side
(``C_i x >= lo_i``), each in row order. quadprog has no iteration limit and
no time limit: it is a finite method, and each call runs to its end.

Importing this module imports numba and llvmlite; ``import tpqp`` never
imports it.
"""

from __future__ import annotations

import importlib.metadata
import importlib.util

import numpy as np
from numba import njit, types

from ..exceptions import ProblemError, SolverFailed

__all__ = [
    "AVAILABLE",
    "REASON",
    "STATUS_INFEASIBLE",
    "STATUS_NAMES",
    "STATUS_OTHER",
    "STATUS_SOLVED",
    "VERIFIED_VERSION",
    "float_work_size",
    "int_work_size",
    "solve_dense",
    "solve_dense_into",
    "workspace",
]

#: the quadprog release whose ``qpgen2_`` signature this module declares
VERIFIED_VERSION = "0.1.14"

#: status codes of :func:`solve_dense`
STATUS_SOLVED = 0
STATUS_INFEASIBLE = 1
STATUS_OTHER = 2
STATUS_NAMES = {
    STATUS_SOLVED: "solved",
    STATUS_INFEASIBLE: "constraints are inconsistent, no solution",
    STATUS_OTHER: "matrix G is not positive definite, or non-finite data",
}


def _find_qpgen2() -> tuple[bool, str]:
    """Load quadprog's extension library and look ``qpgen2_`` up; (found, reason)."""
    try:
        version = importlib.metadata.version("quadprog")
    except importlib.metadata.PackageNotFoundError:
        return False, "quadprog is not installed (pip install 'tpqp[quadprog]')"
    if version != VERIFIED_VERSION:
        return False, (
            f"quadprog {version} is installed; the qpgen2_ signature was verified for "
            f"quadprog {VERIFIED_VERSION} only"
        )
    spec = importlib.util.find_spec("quadprog")
    if spec is None or not spec.origin:
        return False, "quadprog's extension module was not found"
    try:
        from llvmlite import binding

        binding.load_library_permanently(spec.origin)
    except (ImportError, RuntimeError, OSError) as error:
        return False, f"cannot load {spec.origin}: {error}"
    if not binding.address_of_symbol("qpgen2_"):
        return False, f"{spec.origin} does not export qpgen2_"
    return True, ""


AVAILABLE, REASON = _find_qpgen2()

# int qpgen2_(double *G, double *av, int n, double *xv, double *lagr, double *obj,
#             double *C, double *bv, int q, int meq, int *iact, int *nact, int *iter,
#             double *work, int factorized)      (quadprog 0.1.14, quadprog/quadprog.pyx)
_qpgen2 = types.ExternalFunction(
    "qpgen2_",
    types.int32(
        types.voidptr,  # G, n x n column-major, destroyed (holds R^-1 on exit)
        types.voidptr,  # av, n, destroyed (the unconstrained minimum on exit)
        types.int32,  # n
        types.voidptr,  # xv, n: the solution
        types.voidptr,  # lagr, q: the multipliers
        types.voidptr,  # obj, 1: the objective value
        types.voidptr,  # C, n x q column-major: one constraint per column
        types.voidptr,  # bv, q
        types.int32,  # q
        types.int32,  # meq: the first meq constraints are equalities
        types.voidptr,  # iact, int32: 1-based active constraints
        types.voidptr,  # nact, int32, 1
        types.voidptr,  # iter, int32, 2: additions, deletions
        types.voidptr,  # work, 2n + 2q + r(r+5)/2
        types.int32,  # factorized: 0, G itself is passed
    ),
)


@njit(cache=True)
def float_work_size(n: int, m: int) -> int:  # pragma: no cover - compiled
    """Length of the float workspace of a QP with ``n`` variables and ``m`` two-sided rows."""
    q = 2 * m
    r = min(n, q)
    # G, av, xv, obj; lagr, bv, C (one spare entry each: never an empty slice);
    # then qpgen2_'s own work array
    return n * n + 2 * n + 1 + 2 * (q + 1) + (n * q + 1) + 2 * n + 2 * q + (r * (r + 5)) // 2 + 1


@njit(cache=True)
def int_work_size(n: int, m: int) -> int:  # pragma: no cover - compiled
    """Length of the int32 workspace of a QP with ``n`` variables and ``m`` two-sided rows."""
    q = 2 * m
    # iact, nact, iter, and the row of every one-sided constraint
    return (q + n + 1) + 1 + 2 + q


def workspace(n: int, m: int) -> tuple[np.ndarray, np.ndarray]:
    """Buffers for :func:`solve_dense_into`, large enough for ``n`` variables, ``m`` rows.

    Args:
        n: largest number of variables, >= 0.
        m: largest number of two-sided rows, >= 0.

    Returns:
        ``(fwork, iwork)``: float64 and int32 arrays; reused by every call on a
        QP of at most that size (a smaller QP uses their first entries).
    """
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 0:
        raise ProblemError(f"n: expected an int >= 0, got {n!r}")
    if isinstance(m, bool) or not isinstance(m, (int, np.integer)) or m < 0:
        raise ProblemError(f"m: expected an int >= 0, got {m!r}")
    n, m = int(n), int(m)
    return (
        np.zeros(float_work_size(n, m)),
        np.zeros(int_work_size(n, m), dtype=np.int32),
    )


if AVAILABLE:

    @njit(cache=True)
    def solve_dense_into(H, f, C, lo, hi, fwork, iwork):  # pragma: no cover - compiled
        """Solve ``min 1/2 x'Hx + f'x, lo <= Cx <= hi`` with quadprog, in given buffers.

        Args:
            H: Hessian, symmetric positive definite, shape (n, n) (read, not changed).
            f: linear term, shape (n,).
            C: constraint rows, shape (m, n).
            lo: lower bounds, shape (m,); ``-inf`` for none.
            hi: upper bounds, shape (m,); ``+inf`` for none.
            fwork: float64 buffer of length >= ``float_work_size(n, m)``.
            iwork: int32 buffer of length >= ``int_work_size(n, m)`` (both from
                :func:`workspace`; a smaller buffer is replaced by a new one).

        Returns:
            ``(x, lam, status, iterations)``: the solution, shape (n,); the
            multipliers of the rows, shape (m,), positive at an upper bound,
            negative at a lower bound (``H x + f + C' lam = 0``); the status,
            0 solved, 1 infeasible (quadprog's "constraints are
            inconsistent", or a row with ``lo > hi``, ``lo = +inf`` or
            ``hi = -inf``), 2 other (``H`` not positive definite, or a
            non-finite entry in ``H``, ``f``, ``C`` or a NaN bound); the number
            of constraints quadprog added to its active set plus one (its
            ``iterations[0]``). ``x`` and ``lam`` are NaN unless solved.

        Raises:
            ProblemError: the shapes do not match.
        """
        n = H.shape[0]
        m = C.shape[0]
        if H.shape[1] != n:
            raise ProblemError("H: expected a square matrix")
        if f.shape[0] != n:
            raise ProblemError("f: expected shape (n,), n = H.shape[0]")
        if C.shape[1] != n and m > 0:
            raise ProblemError("C: expected shape (m, n), n = H.shape[0]")
        if lo.shape[0] != m or hi.shape[0] != m:
            raise ProblemError("lo, hi: expected shape (m,), m = C.shape[0]")
        x = np.full(n, np.nan)
        lam = np.full(m, np.nan)

        # bad data: no call
        for i in range(n):
            if not np.isfinite(f[i]):
                return x, lam, STATUS_OTHER, 0
            for j in range(n):
                if not np.isfinite(H[i, j]):
                    return x, lam, STATUS_OTHER, 0
        for i in range(m):
            if np.isnan(lo[i]) or np.isnan(hi[i]):
                return x, lam, STATUS_OTHER, 0
            for j in range(n):
                if not np.isfinite(C[i, j]):
                    return x, lam, STATUS_OTHER, 0
        for i in range(m):
            if lo[i] > hi[i] or lo[i] == np.inf or hi[i] == -np.inf:
                return x, lam, STATUS_INFEASIBLE, 0

        # the one-sided constraints: equalities, then upper sides, then lower sides
        q = 0
        meq = 0
        for i in range(m):
            if lo[i] == hi[i]:
                meq += 1
        for i in range(m):
            if lo[i] != hi[i]:
                if hi[i] < np.inf:
                    q += 1
                if lo[i] > -np.inf:
                    q += 1
        q += meq
        if fwork.shape[0] < float_work_size(n, m) or iwork.shape[0] < int_work_size(n, m):
            fwork = np.zeros(float_work_size(n, m))
            iwork = np.zeros(int_work_size(n, m), dtype=np.int32)
        r = min(n, q)
        G = fwork[0 : n * n]
        av = fwork[n * n : n * n + n]
        xv = fwork[n * n + n : n * n + 2 * n]
        obj = fwork[n * n + 2 * n : n * n + 2 * n + 1]
        o = n * n + 2 * n + 1
        lagr = fwork[o : o + q + 1]
        o += q + 1
        bv = fwork[o : o + q + 1]
        o += q + 1
        Cq = fwork[o : o + n * q + 1]
        o += n * q + 1
        work = fwork[o : o + 2 * n + 2 * q + (r * (r + 5)) // 2 + 1]
        iact = iwork[0 : q + n + 1]
        nact = iwork[q + n + 1 : q + n + 2]
        it = iwork[q + n + 2 : q + n + 4]
        rows = iwork[q + n + 4 : 2 * q + n + 4]

        for j in range(n):  # column-major copy of H, as quadprog.solve_qp's order='F'
            for i in range(n):
                G[i + j * n] = H[i, j]
            av[j] = -f[j]
        k = 0
        for i in range(m):
            if lo[i] == hi[i]:
                for j in range(n):
                    Cq[k * n + j] = C[i, j]
                bv[k] = lo[i]
                rows[k] = i + 1
                k += 1
        for i in range(m):
            if lo[i] != hi[i] and hi[i] < np.inf:
                for j in range(n):
                    Cq[k * n + j] = -C[i, j]
                bv[k] = -hi[i]
                rows[k] = -(i + 1)
                k += 1
        for i in range(m):
            if lo[i] != hi[i] and lo[i] > -np.inf:
                for j in range(n):
                    Cq[k * n + j] = C[i, j]
                bv[k] = lo[i]
                rows[k] = i + 1
                k += 1

        code = _qpgen2(  # type: ignore[call-overload]
            G.ctypes.data,
            av.ctypes.data,
            n,
            xv.ctypes.data,
            lagr.ctypes.data,
            obj.ctypes.data,
            Cq.ctypes.data,
            bv.ctypes.data,
            q,
            meq,
            iact.ctypes.data,
            nact.ctypes.data,
            it.ctypes.data,
            work.ctypes.data,
            0,
        )
        iterations = int(it[0])
        if code == 1:
            return x, lam, STATUS_INFEASIBLE, iterations
        if code != 0:
            return x, lam, STATUS_OTHER, iterations
        for j in range(n):
            x[j] = xv[j]
        for i in range(m):
            lam[i] = 0.0
        # quadprog: G x - a = sum_k u_k c_k, u_k >= 0 on inequalities; here
        # H x + f + C' lam = 0, so a lower side (c_k = C_i) gives -u_k, an upper
        # side (c_k = -C_i) gives +u_k
        for k in range(q):
            if rows[k] > 0:
                lam[rows[k] - 1] -= lagr[k]
            else:
                lam[-rows[k] - 1] += lagr[k]
        return x, lam, STATUS_SOLVED, iterations

    @njit(cache=True)
    def solve_dense(H, f, C, lo, hi):  # pragma: no cover - compiled
        """:func:`solve_dense_into` with buffers allocated for this call."""
        n = H.shape[0]
        m = C.shape[0]
        return solve_dense_into(
            H,
            f,
            C,
            lo,
            hi,
            np.zeros(float_work_size(n, m)),
            np.zeros(int_work_size(n, m), dtype=np.int32),
        )

else:  # the same names, raising: callers check AVAILABLE first

    @njit
    def solve_dense_into(H, f, C, lo, hi, fwork, iwork):  # pragma: no cover - compiled
        """Unavailable: :data:`REASON` says why."""
        raise SolverFailed("quadprog from compiled code is unavailable: see quadprog_c.REASON")

    @njit
    def solve_dense(H, f, C, lo, hi):  # pragma: no cover - compiled
        """Unavailable: :data:`REASON` says why."""
        raise SolverFailed("quadprog from compiled code is unavailable: see quadprog_c.REASON")
