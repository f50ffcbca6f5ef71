r"""quadprog's Goldfarb-Idnani routine called from compiled code (numba, cached).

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
this module was checked against, :data:`VERIFIED_VERSION`; those files are
the same as in github.com/quadprog/quadprog at commit b1391f0). With another
quadprog version, no quadprog, or a library that does not export ``qpgen2_``
(a Windows DLL exports only the symbols marked for export), :data:`AVAILABLE` is
False and :data:`REASON` says why; callers check it and use their Python path
(:func:`solve_dense` then returns :data:`STATUS_UNAVAILABLE` without calling
quadprog). The compiled code is the same either way, so numba's cache serves
every installation: the symbol ``qpgen2_`` is resolved when the machine code is
loaded, to quadprog's routine where it is bound and otherwise to a stub
registered under that name (``llvmlite.binding.add_symbol``) that returns
:data:`STATUS_UNAVAILABLE`.

quadprog's limits are kept, not hidden: it needs ``H`` positive definite
(status 2 otherwise: regularize first), and it may report "no solution"
(status 1) on a feasible QP whose rows tight at the optimum are linearly
dependent (copies of rows, parallel rows, more tight rows than variables:
the cascade's held rows often are). A copy of an active row is then violated
by round-off (1e-17), quadprog tries to add it, and its dual step finds no
direction. ``margin`` in :func:`solve_dense` moves the inequality sides out
by a relative amount against that (measured on the level QPs of the Python
cascade over 40 stacks: 0 reports 38 of 263 "no solution", 1e-12 15,
1e-11 and 1e-10 none).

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

import ctypes
import importlib.metadata
import importlib.util

import numpy as np
from numba import njit, types

from ..exceptions import ProblemError

__all__ = [
    "AVAILABLE",
    "REASON",
    "STATUS_INFEASIBLE",
    "STATUS_NAMES",
    "STATUS_OTHER",
    "STATUS_SOLVED",
    "STATUS_UNAVAILABLE",
    "VERIFIED_VERSION",
    "float_work_size",
    "int_work_size",
    "make_workspace",
    "solve_dense",
]

#: the quadprog release whose ``qpgen2_`` signature this module declares
VERIFIED_VERSION = "0.1.14"

#: status codes of :func:`solve_dense`
STATUS_SOLVED = 0
STATUS_INFEASIBLE = 1
STATUS_OTHER = 2
STATUS_UNAVAILABLE = -100
STATUS_NAMES = {
    STATUS_SOLVED: "solved",
    STATUS_INFEASIBLE: "constraints are inconsistent, no solution",
    STATUS_OTHER: "matrix G is not positive definite (or non-finite data)",
    STATUS_UNAVAILABLE: "quadprog's qpgen2_ is not available",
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


@njit(cache=True)
def make_workspace(n, m):  # pragma: no cover - compiled
    """The reusable buffers of :func:`solve_dense` for ``n`` variables and ``m`` rows.

    Returns:
        ``(fwork, iwork, x, lam)``: the float64 and int32 work arrays
        (:func:`float_work_size`, :func:`int_work_size`) and the primal and
        dual outputs (float64, length ``n`` and ``m``, at least 1). Buffers
        for larger sizes can be reused for smaller problems.
    """
    fwork = np.zeros(float_work_size(n, m))
    iwork = np.zeros(int_work_size(n, m), dtype=np.int32)
    x = np.zeros(max(n, 1))
    lam = np.zeros(max(m, 1))
    return fwork, iwork, x, lam


_STUB_TYPE = ctypes.CFUNCTYPE(ctypes.c_int32, *([ctypes.c_void_p] * 2 + [ctypes.c_int32]
                              + [ctypes.c_void_p] * 5 + [ctypes.c_int32] * 2
                              + [ctypes.c_void_p] * 4 + [ctypes.c_int32]))  # fmt: skip


@_STUB_TYPE
def _unavailable(*args):  # pragma: no cover - called from C
    """``qpgen2_`` where quadprog is not bound."""
    return STATUS_UNAVAILABLE


if not AVAILABLE:  # the cached machine code links to this stub instead of quadprog
    from llvmlite import binding as _binding

    _binding.add_symbol("qpgen2_", ctypes.cast(_unavailable, ctypes.c_void_p).value)


@njit(cache=True)
def _call(G, av, n, xv, lagr, obj, Cq, bv, q, meq, iact, nact, it, work):  # pragma: no cover
    return _qpgen2(  # type: ignore[call-overload]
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


@njit(cache=True)
def solve_dense(H, f, C, lo, hi, fwork, iwork, x, lam, margin=0.0):  # pragma: no cover - compiled
    """Solve ``min 1/2 x'Hx + f'x, lo <= Cx <= hi`` with one ``qpgen2_`` call.

    Args:
        H: Hessian, symmetric positive definite, shape (n, n) (read, not changed).
        f: linear term, shape (n,).
        C: constraint rows, shape (m, n).
        lo: lower bounds, shape (m,); ``-inf`` for none.
        hi: upper bounds, shape (m,); ``+inf`` for none; ``lo[i] == hi[i]``
            (finite) makes row ``i`` one of quadprog's equality constraints.
        fwork: float64 work array, length at least ``float_work_size(n, m)``.
        iwork: int32 work array, length at least ``int_work_size(n, m)``.
        x: primal output buffer, length at least ``n``.
        lam: dual output buffer, length at least ``m``.
            (The buffers of :func:`make_workspace`; all are overwritten.)
        margin: every inequality side is moved out by ``margin (1 + |bound|)``
            before the call (equality rows stay exact): then a copy of an
            active row is not violated by round-off, which quadprog may
            otherwise report as "no solution" (see the module docstring); the
            answer may leave the original bounds by as much. 0: quadprog's
            problem exactly.

    Returns:
        ``(x, lam, status, iterations)``: views of length ``n`` and ``m`` of
        the ``x`` and ``lam`` buffers (the solution; the multipliers of the
        rows, positive at an upper bound, negative at a lower bound, so that
        ``H x + f + C^T lam = 0``; NaN unless solved), the status
        (:data:`STATUS_NAMES`: quadprog's own return value, 0 solved, 1 "no
        solution", 2 ``G`` not positive definite; without a call, 1 for a
        row with ``lo > hi``, ``lo = +inf`` or ``hi = -inf``, 2 for a
        non-finite entry of ``H``, ``f``, ``C`` or a NaN bound, -100 when
        :data:`AVAILABLE` is False) and quadprog's iteration count (the
        number of constraints it added to its active set, plus one).

    Raises:
        ProblemError: the shapes do not match, or a buffer is too small.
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
    if fwork.shape[0] < float_work_size(n, m) or iwork.shape[0] < int_work_size(n, m):
        raise ProblemError("fwork, iwork: smaller than make_workspace(n, m) gives")
    if x.shape[0] < n or lam.shape[0] < m:
        raise ProblemError("x, lam: shorter than n and m")
    if not margin >= 0.0 or margin == np.inf:
        raise ProblemError("margin: expected a finite number >= 0")
    xs = x[:n]
    ls = lam[:m]
    xs[:] = np.nan
    ls[:] = np.nan

    # bad data: no call
    for i in range(n):
        if not np.isfinite(f[i]):
            return xs, ls, STATUS_OTHER, 0
        for j in range(n):
            if not np.isfinite(H[i, j]):
                return xs, ls, STATUS_OTHER, 0
    for i in range(m):
        if np.isnan(lo[i]) or np.isnan(hi[i]):
            return xs, ls, STATUS_OTHER, 0
        for j in range(n):
            if not np.isfinite(C[i, j]):
                return xs, ls, STATUS_OTHER, 0
    for i in range(m):
        if lo[i] > hi[i] or lo[i] == np.inf or hi[i] == -np.inf:
            return xs, ls, STATUS_INFEASIBLE, 0

    # the one-sided constraints: equalities, then upper sides, then lower sides
    meq = np.int64(0)  # not a literal: numba would compile _call for Literal[int](0)
    q = 0
    for i in range(m):
        if lo[i] == hi[i]:
            meq += 1
        else:
            if hi[i] < np.inf:
                q += 1
            if lo[i] > -np.inf:
                q += 1
    q += meq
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
    rows = iwork[q + n + 4 : 2 * q + n + 4]  # +(i+1): C_i x >= b, -(i+1): -C_i x >= -hi_i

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
            bv[k] = -(hi[i] + margin * (1.0 + abs(hi[i])))
            rows[k] = -(i + 1)
            k += 1
    for i in range(m):
        if lo[i] != hi[i] and lo[i] > -np.inf:
            for j in range(n):
                Cq[k * n + j] = C[i, j]
            bv[k] = lo[i] - margin * (1.0 + abs(lo[i]))
            rows[k] = i + 1
            k += 1

    it[0] = 0
    code = _call(G, av, n, xv, lagr, obj, Cq, bv, q, meq, iact, nact, it, work)
    iterations = int(it[0])
    if code != STATUS_SOLVED:
        return xs, ls, int(code), iterations
    for j in range(n):
        xs[j] = xv[j]
    ls[:] = 0.0
    # quadprog: G x - a = sum_k u_k c_k, u_k >= 0 on inequalities; here
    # H x + f + C' lam = 0, so a lower side or equality (c_k = C_i) gives
    # -u_k, an upper side (c_k = -C_i) gives +u_k
    for k in range(q):
        if rows[k] > 0:
            ls[rows[k] - 1] -= lagr[k]
        else:
            ls[-rows[k] - 1] += lagr[k]
    return xs, ls, STATUS_SOLVED, iterations
