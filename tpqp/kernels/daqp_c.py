r"""DAQP's C solver called from compiled code, and a KKT certificate of its answer.

:func:`solve_dense` solves

.. math::

    \min_x \tfrac12 x^T H x + f^T x \quad \text{s.t.} \quad lo \le C x \le hi

(dense, two-sided rows, ``lo == hi`` an equality row, ``-inf``/``+inf``
bounds allowed) with one call of DAQP's ``daqp_quadprog`` from nopython code:
no Python object is touched, so a numba kernel (the hierarchical-QP cascade)
can call it in its level loop. :func:`certify_kkt` checks the answer with
DAQP's multipliers, without a factorization.

**Binding.** The daqp wheel is one Python extension module that exports its C
API. This module loads that shared object into the process with
``llvmlite.binding.load_library_permanently`` (without importing the ``daqp``
Python module) and declares the C functions as
``numba.types.ExternalFunction``: the compiled code refers to them by symbol
name, which the cache stores and the next process resolves again, so
``cache=True`` works across processes (a ctypes function pointer frozen into
the machine code would not). The structs are byte buffers built in nopython
code with the layout of daqp 0.11.0 on a 64-bit platform (``int`` of 4 bytes,
``double`` and pointers of 8), read from the C headers of the 0.11.0 source
distribution (``csrc/include/types.h`` and ``csrc/include/api.h``):

``DAQPProblem`` (types.h), 80 bytes::

    0  int n        4  int m        8  int ms      (12: padding)
    16 double* H    24 double* f    32 double* A   40 double* bupper
    48 double* blower               56 int* sense  64 int* break_points
    72 int nh       76 int problem_type

``DAQPSettings`` (types.h), 136 bytes::

    0 primal_tol  8 dual_tol  16 zero_tol  24 pivot_tol  32 progress_tol
    40 int cycle_tol  44 int iter_limit  48 fval_bound  56 eps_prox
    64 eta_prox  72 rho_soft  80 rel_subopt  88 abs_subopt  96 sing_tol
    104 refactor_tol  112 time_limit  120 w_soft  128 int eq_reduction
    132 int presolve

``DAQPResult`` (api.h), 64 bytes::

    0 double* x  8 double* lam  16 fval  24 soft_slack  32 int exitflag
    36 int iter  40 int nodes  (44: padding)  48 solve_time  56 setup_time

Any other daqp version, a platform with other sizes, or a wheel whose
``daqp_default_settings`` does not write the defaults at those offsets leaves
:data:`AVAILABLE` false with the reason in :data:`REASON`; :func:`solve_dense`
then returns :data:`EXIT_UNAVAILABLE` without calling DAQP, and callers
take their Python path. The compiled code is the same either way, so numba's
cache serves every installation: the symbol ``daqp_quadprog`` is resolved when
the machine code is loaded, to DAQP's function where it is bound and otherwise
to a stub registered under that name (``llvmlite.binding.add_symbol``) that
only writes :data:`EXIT_UNAVAILABLE` into the result's exit flag.

**Infinite bounds.** DAQP's own default lower bound is ``-1e30``
(``DAQP_INF``) and its sources compare bounds against ``+-DAQP_INF``; IEEE
infinities pass those comparisons the same way and stay infinite through its
shifts and scalings, so ``+-inf`` is passed as it is (as ``daqp.solve`` does
with the arrays it is given).

**Multipliers.** DAQP's ``lam`` is signed by the Lagrangian
``1/2 x'Hx + f'x + lam'(Cx - b)``: ``H x + f + C^T lam = 0``, ``lam_i >= 0``
on a row at its upper bound, ``lam_i <= 0`` at its lower bound, 0 on the
others. This is the opposite sign of the multipliers in
:mod:`tpqp.kernels.levelqp`.

Importing this module imports numba and llvmlite; ``import tpqp`` never
imports it.
"""

from __future__ import annotations

import ctypes
import importlib.metadata
import importlib.util
import struct

import numpy as np
from numba import njit, types
from numba.extending import overload

__all__ = [
    "AVAILABLE",
    "DAQP_EXITS",
    "EXIT_BAD_INPUT",
    "EXIT_UNAVAILABLE",
    "REASON",
    "SENSE_ACTIVE_LOWER",
    "SENSE_ACTIVE_UPPER",
    "SENSE_EQUALITY",
    "VERIFIED_VERSIONS",
    "certify_kkt",
    "kkt_residuals",
    "make_settings",
    "make_workspace",
    "profile_settings",
    "set_time_limit",
    "solve_dense",
    "solve_dense_warm",
]

#: daqp versions whose struct layout this module was written against
VERIFIED_VERSIONS = ("0.11.0",)

#: ``exitflag`` of :func:`solve_dense` when DAQP's C API is not available
EXIT_UNAVAILABLE = -100
#: ``exitflag`` of :func:`solve_dense` for arrays DAQP cannot read as they are
#: (not float64 / int32 / int64 where the struct says so, not C-contiguous,
#: inconsistent shapes, buffers too small)
EXIT_BAD_INPUT = -101

#: daqp 0.11.0 exit flags (constants.h), with the one of this module
DAQP_EXITS = {
    5: "feasible (branch and bound stopped early)",
    4: "optimal, inexact",
    3: "constrained point (hierarchy stopped early)",
    2: "soft optimal",
    1: "optimal",
    -1: "infeasible",
    -2: "cycling",
    -3: "unbounded",
    -4: "iteration limit",
    -5: "nonconvex",
    -6: "overdetermined initial active set",
    -7: "time limit",
    -8: "unsupported",
    EXIT_UNAVAILABLE: "DAQP's C API is not available",
    EXIT_BAD_INPUT: "arrays DAQP cannot read (dtype, layout, shape)",
}

#: ``sense`` of an equality row (DAQP_ACTIVE + DAQP_IMMUTABLE, constants.h)
SENSE_EQUALITY = 5
#: ``sense`` of a row that starts active at its upper bound (DAQP_ACTIVE)
SENSE_ACTIVE_UPPER = 1
#: ``sense`` of a row that starts active at its lower bound (DAQP_ACTIVE + DAQP_LOWER)
SENSE_ACTIVE_LOWER = 3

# struct sizes in bytes (see the module docstring)
_PROBLEM_BYTES = 80
_SETTINGS_BYTES = 136
_RESULT_BYTES = 64
_RESULT_EXITFLAG = 32  # the byte offset of DAQPResult.exitflag

# daqp 0.11.0 defaults (constants.h, set by daqp_default_settings in api.c)
_DEFAULT_PRIMAL_TOL = 1e-6
_DEFAULT_DUAL_TOL = 1e-12
_DEFAULT_ZERO_TOL = 1e-11
_DEFAULT_PIVOT_TOL = 1e-8
_DEFAULT_PROGRESS_TOL = 1e-14
_DEFAULT_CYCLE_TOL = 10
_DEFAULT_ITER_LIMIT = 10000
_DAQP_INF = 1e30
_DEFAULT_EPS_PROX = -1e-6
_DEFAULT_ETA_PROX = -1.0
_DEFAULT_RHO_SOFT = 1e-6
_DEFAULT_SING_TOL = 3.7e-11
_DEFAULT_REFACTOR_TOL = 1e-9


def _expected_defaults() -> bytes:
    """``DAQPSettings`` after ``daqp_default_settings``, packed at the offsets above."""
    return struct.pack(
        "<5d2i9dd2i",
        _DEFAULT_PRIMAL_TOL,
        _DEFAULT_DUAL_TOL,
        _DEFAULT_ZERO_TOL,
        _DEFAULT_PIVOT_TOL,
        _DEFAULT_PROGRESS_TOL,
        _DEFAULT_CYCLE_TOL,
        _DEFAULT_ITER_LIMIT,
        _DAQP_INF,  # fval_bound
        _DEFAULT_EPS_PROX,
        _DEFAULT_ETA_PROX,
        _DEFAULT_RHO_SOFT,
        0.0,  # rel_subopt
        0.0,  # abs_subopt
        _DEFAULT_SING_TOL,
        _DEFAULT_REFACTOR_TOL,
        0.0,  # time_limit
        0.0,  # w_soft
        0,  # eq_reduction: DAQP_EQ_REDUCTION_AUTO
        1,  # presolve
    )


def _bind() -> tuple[bool, str]:
    """Load daqp's shared object if its version and layout are verified."""
    if struct.calcsize("P") != 8 or ctypes.sizeof(ctypes.c_int) != 4:
        return False, "not a platform with 8-byte pointers and 4-byte int"
    try:
        version = importlib.metadata.version("daqp")
    except importlib.metadata.PackageNotFoundError:
        return False, "daqp is not installed"
    if version not in VERIFIED_VERSIONS:
        return False, (
            f"daqp {version} is installed; the struct layout was verified for daqp "
            f"{', '.join(VERIFIED_VERSIONS)} only"
        )
    spec = importlib.util.find_spec("daqp")
    origin = getattr(spec, "origin", None)
    if spec is None or not origin or not origin.endswith((".so", ".pyd", ".dylib")):
        return False, "daqp's extension module was not found"
    try:
        library = ctypes.CDLL(origin)
        probe = library.daqp_default_settings
        library.daqp_quadprog  # noqa: B018 - the symbol must exist
    except (OSError, AttributeError) as error:
        return False, f"daqp's C API is not exported by {origin}: {error}"
    # the layout check: the defaults land at the offsets this module writes
    guard = _SETTINGS_BYTES + 64
    buffer = ctypes.create_string_buffer(b"\xa5" * guard, guard)
    probe.restype = None
    probe.argtypes = [ctypes.c_void_p]
    probe(buffer)
    raw = buffer.raw
    if raw[:_SETTINGS_BYTES] != _expected_defaults():
        return False, "daqp_default_settings does not match the verified DAQPSettings layout"
    if raw[_SETTINGS_BYTES:] != b"\xa5" * (guard - _SETTINGS_BYTES):
        return False, "daqp_default_settings writes past the verified DAQPSettings size"
    from llvmlite import binding

    binding.load_library_permanently(origin)
    return True, ""


AVAILABLE, REASON = _bind()
"""Whether :func:`solve_dense` calls DAQP, and why not (empty when it does)."""


def _typed(*arrays):  # pragma: no cover - replaced by the overload in compiled code
    """Every argument is a float64 array (compiled: decided from the types)."""
    return all(isinstance(a, np.ndarray) and a.dtype == np.float64 for a in arrays)


def _typed_int(problem, result, sense):  # pragma: no cover - as _typed
    """The struct buffers are int64 arrays and ``sense`` an int32 array."""
    return problem.dtype == np.int64 and result.dtype == np.int64 and sense.dtype == np.int32


@overload(_typed)
def _typed_impl(*arrays):
    ok = all(isinstance(a, types.Array) and a.dtype == types.float64 for a in arrays)
    return lambda *arrays: ok


@overload(_typed_int)
def _typed_int_impl(problem, result, sense):
    ok = (
        all(isinstance(a, types.Array) for a in (problem, result, sense))
        and problem.dtype == types.int64
        and result.dtype == types.int64
        and sense.dtype == types.int32
    )
    return lambda problem, result, sense: ok


@njit(cache=True)
def make_settings(
    primal_tol=_DEFAULT_PRIMAL_TOL,
    iter_limit=_DEFAULT_ITER_LIMIT,
    eps_prox=_DEFAULT_EPS_PROX,
    time_limit=0.0,
    dual_tol=_DEFAULT_DUAL_TOL,
):
    """A ``DAQPSettings`` buffer: DAQP's defaults with the given values.

    Args:
        primal_tol: primal feasibility tolerance.
        iter_limit: iteration limit.
        eps_prox: proximal regularization: negative selects DAQP's automatic
            choice (on a singular ``H``), 0 disables it, positive forces the
            proximal-point iterations with that weight (exact on a
            semidefinite ``H``).
        time_limit: time limit [s] of one call (0: none).
        dual_tol: dual feasibility tolerance.

    Returns:
        The struct as 17 float64 (136 bytes), for :func:`solve_dense`.
    """
    buf = np.zeros(_SETTINGS_BYTES // 8)
    ints = buf.view(np.int32)
    buf[0] = primal_tol
    buf[1] = dual_tol
    buf[2] = _DEFAULT_ZERO_TOL
    buf[3] = _DEFAULT_PIVOT_TOL
    buf[4] = _DEFAULT_PROGRESS_TOL
    ints[10] = _DEFAULT_CYCLE_TOL
    ints[11] = iter_limit
    buf[6] = _DAQP_INF  # fval_bound
    buf[7] = eps_prox
    buf[8] = _DEFAULT_ETA_PROX
    buf[9] = _DEFAULT_RHO_SOFT
    buf[10] = 0.0  # rel_subopt
    buf[11] = 0.0  # abs_subopt
    buf[12] = _DEFAULT_SING_TOL
    buf[13] = _DEFAULT_REFACTOR_TOL
    buf[14] = time_limit
    buf[15] = 0.0  # w_soft
    ints[32] = 0  # eq_reduction: automatic
    ints[33] = 1  # presolve (mixed-integer problems only)
    return buf


@njit(cache=True)
def set_time_limit(settings, seconds):
    """Write ``time_limit`` [s] (0: none) into a ``DAQPSettings`` buffer, in place."""
    settings[14] = seconds


def profile_settings(profile: object = "default", time_limit: float | None = None) -> np.ndarray:
    """The ``DAQPSettings`` buffer of a tpqp tolerance profile (as ``hqp-daqp`` solves).

    Args:
        profile: a profile name or :class:`tpqp.profiles.Profile`.
        time_limit: time limit [s] of one call; the profile's when None.

    Returns:
        The buffer of :func:`make_settings` with the solver table's daqp settings.
    """
    from ..qp.table import solver_settings

    s = solver_settings("daqp", profile)  # type: ignore[arg-type]
    limit = float(s["time_limit"] if time_limit is None else time_limit)
    return make_settings(float(s["primal_tol"]), int(s["iter_limit"]), float(s["eps_prox"]), limit)


@njit(cache=True)
def make_workspace(n, m):
    """The reusable buffers of :func:`solve_dense` for ``n`` variables and ``m`` rows.

    Returns:
        ``(problem, result, x, lam, sense)``: the ``DAQPProblem`` and
        ``DAQPResult`` structs (int64 arrays of 10 and 8), the primal and dual
        outputs (float64, length ``n`` and ``m``) and the rows' ``sense``
        (int32, length ``m``). Buffers for larger sizes can be reused for
        smaller problems.
    """
    problem = np.zeros(_PROBLEM_BYTES // 8, dtype=np.int64)
    result = np.zeros(_RESULT_BYTES // 8, dtype=np.int64)
    x = np.zeros(max(n, 1))
    lam = np.zeros(max(m, 1))
    sense = np.zeros(max(m, 1), dtype=np.int32)
    return problem, result, x, lam, sense


_STUB_TYPE = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p)


@_STUB_TYPE
def _unavailable(result, problem, settings):  # pragma: no cover - called from C
    """``daqp_quadprog`` where DAQP is not bound: the exit flag says so."""
    ctypes.c_int32.from_address(result + _RESULT_EXITFLAG).value = EXIT_UNAVAILABLE


if not AVAILABLE:  # the cached machine code links to this stub instead of DAQP
    from llvmlite import binding as _binding

    _binding.add_symbol("daqp_quadprog", ctypes.cast(_unavailable, ctypes.c_void_p).value)

_daqp_quadprog = types.ExternalFunction(
    "daqp_quadprog", types.void(types.voidptr, types.voidptr, types.voidptr)
)


@njit(cache=True)
def _call(problem, result, settings):  # pragma: no cover - compiled
    _daqp_quadprog(result.ctypes.data, problem.ctypes.data, settings.ctypes.data)


@njit(cache=True)
def solve_dense(H, f, C, lo, hi, settings, problem, result, x, lam, sense):
    """Solve ``min 1/2 x'Hx + f'x, lo <= Cx <= hi`` with one ``daqp_quadprog`` call.

    DAQP starts from the equality rows alone (a cold start);
    :func:`solve_dense_warm` starts it from a working set.

    Args:
        H: Hessian, shape (n, n), C-contiguous float64 (positive definite, or
            semidefinite with ``eps_prox > 0`` in ``settings``).
        f: gradient, shape (n,), contiguous float64.
        C: constraint rows, shape (m, n), C-contiguous float64.
        lo: lower bounds, shape (m,) (``-inf`` allowed).
        hi: upper bounds, shape (m,) (``+inf`` allowed); ``lo[i] == hi[i]``
            makes row ``i`` an equality (DAQP's immutable active row).
        settings: the ``DAQPSettings`` buffer of :func:`make_settings`.
        problem: the ``DAQPProblem`` buffer of :func:`make_workspace`.
        result: the ``DAQPResult`` buffer of :func:`make_workspace`.
        x: primal output buffer, length at least ``n``.
        lam: dual output buffer, length at least ``m``.
        sense: int32 buffer of the rows' ``sense``, length at least ``m``
            (the buffers of :func:`make_workspace` are overwritten).

    Returns:
        ``(x, lam, exitflag, iterations)``: views of length ``n`` and ``m`` of
        the ``x`` and ``lam`` buffers (DAQP's primal point and multipliers,
        signed as in the module docstring; ``lam`` is only written when
        ``exitflag > 0``), DAQP's exit flag (:data:`DAQP_EXITS`) and its
        iteration count.
    """
    cold = np.bool_(False)
    return _solve(H, f, C, lo, hi, settings, problem, result, x, lam, sense, sense, cold)


@njit(cache=True)
def solve_dense_warm(H, f, C, lo, hi, settings, problem, result, x, lam, sense, start):
    """:func:`solve_dense` with DAQP's working set started from ``start``.

    DAQP (``daqp_activate_constraints``, csrc/src/auxiliary.c of 0.11.0) builds
    its first working set from the rows whose ``sense`` has the ACTIVE bit
    (1; with the LOWER bit, 2, at the lower bound): the equality rows first,
    then the flagged inequality rows in row order until the first one that is
    linearly dependent on those before it, which is dropped with every
    flagged row after it. So a guess of independent rows is taken whole, and
    a wrong guess costs iterations, never the answer (DAQP's own iterations
    and the caller's certificate decide what is optimal).

    Args:
        H: Hessian, as :func:`solve_dense`.
        f: gradient, as :func:`solve_dense`.
        C: constraint rows, as :func:`solve_dense`.
        lo: lower bounds, as :func:`solve_dense`.
        hi: upper bounds, as :func:`solve_dense`.
        settings: the ``DAQPSettings`` buffer, as :func:`solve_dense`.
        problem: the ``DAQPProblem`` buffer, as :func:`solve_dense`.
        result: the ``DAQPResult`` buffer, as :func:`solve_dense`.
        x: primal output buffer, as :func:`solve_dense`.
        lam: dual output buffer, as :func:`solve_dense`.
        sense: int32 buffer of the rows' ``sense``, as :func:`solve_dense`.
        start: the guess, an integer array of length at least ``m``: ``1``
            starts row ``i`` active at its upper bound, ``-1`` at its lower
            bound, ``0`` inactive (an equality row is active whatever it says;
            a side that is infinite is not started).

    Returns:
        As :func:`solve_dense`.
    """
    return _solve(H, f, C, lo, hi, settings, problem, result, x, lam, sense, start, np.bool_(True))


@njit(cache=True)
def _solve(H, f, C, lo, hi, settings, problem, result, x, lam, sense, start, warm):
    """The body of :func:`solve_dense` and :func:`solve_dense_warm`."""
    n = H.shape[0]
    m = C.shape[0]
    xs = x[:n]
    ls = lam[:m]
    if warm and start.shape[0] < m:
        return xs, ls, EXIT_BAD_INPUT, 0
    if not (
        _typed(H, f, C, lo, hi, settings, x, lam) and _typed_int(problem, result, sense)
    ):  # decided at compile time: DAQP reads float64, int32 and int64 as laid out
        return xs, ls, EXIT_BAD_INPUT, 0
    if H.shape[1] != n or f.shape[0] != n or lo.shape[0] != m or hi.shape[0] != m:
        return xs, ls, EXIT_BAD_INPUT, 0
    if (m > 0 and C.shape[1] != n) or x.shape[0] < n or lam.shape[0] < m or sense.shape[0] < m:
        return xs, ls, EXIT_BAD_INPUT, 0
    if problem.shape[0] * 8 < _PROBLEM_BYTES or result.shape[0] * 8 < _RESULT_BYTES:
        return xs, ls, EXIT_BAD_INPUT, 0
    if settings.shape[0] * 8 < _SETTINGS_BYTES:
        return xs, ls, EXIT_BAD_INPUT, 0
    contiguous = (
        H.flags.c_contiguous
        and C.flags.c_contiguous
        and f.flags.c_contiguous
        and lo.flags.c_contiguous
        and hi.flags.c_contiguous
        and settings.flags.c_contiguous
        and x.flags.c_contiguous
        and lam.flags.c_contiguous
        and problem.flags.c_contiguous
        and result.flags.c_contiguous
        and sense.flags.c_contiguous
    )
    if not contiguous:
        return xs, ls, EXIT_BAD_INPUT, 0
    for i in range(m):
        if lo[i] == hi[i]:
            sense[i] = SENSE_EQUALITY
        elif warm and start[i] > 0 and hi[i] < np.inf:
            sense[i] = SENSE_ACTIVE_UPPER
        elif warm and start[i] < 0 and lo[i] > -np.inf:
            sense[i] = SENSE_ACTIVE_LOWER
        else:
            sense[i] = 0
        ls[i] = 0.0
    ints = problem.view(np.int32)
    ints[0] = n
    ints[1] = m
    ints[2] = 0  # ms: every row is a general row of A
    ints[3] = 0
    problem[2] = H.ctypes.data
    problem[3] = f.ctypes.data
    problem[4] = C.ctypes.data if m > 0 else 0
    problem[5] = hi.ctypes.data if m > 0 else 0  # bupper
    problem[6] = lo.ctypes.data if m > 0 else 0  # blower
    problem[7] = sense.ctypes.data if m > 0 else 0
    problem[8] = 0  # break_points
    ints[18] = 0  # nh
    ints[19] = 0  # problem_type: QP
    result[:] = 0
    result[0] = x.ctypes.data
    result[1] = lam.ctypes.data if m > 0 else 0
    _call(problem, result, settings)
    rints = result.view(np.int32)
    return xs, ls, int(rints[8]), int(rints[9])


@njit(cache=True)
def certify_kkt(H, f, C, lo, hi, x, lam):
    """KKT certificate of ``x`` with DAQP's multipliers ``lam`` (no factorization).

    The tolerances are those of the exact polish of
    :func:`tpqp.kernels.levelqp.polish_qp`:

    - primal: ``lo_i - t_i <= C_i x <= hi_i + t_i`` with
      ``t_i = 1e-9 (1 + ||C_i|| (1 + ||x||_inf)) (1 + |bound|)``;
    - stationarity: ``||H x + f + C^T lam||_inf <= t_d`` with
      ``t_d = 1e-10 (1 + ||H x||_inf + ||f||_inf)``;
    - signs and complementarity: ``lam_i > t_d`` only on a row within
      ``t_i`` of its (finite) upper bound, ``lam_i < -t_d`` only within
      ``t_i`` of its lower bound (an equality row takes either sign).

    Args:
        H: Hessian, shape (n, n).
        f: gradient, shape (n,).
        C: constraint rows, shape (m, n).
        lo: lower bounds, shape (m,) (``-inf`` allowed).
        hi: upper bounds, shape (m,) (``+inf`` allowed).
        x: the point, shape (n,).
        lam: the multipliers, shape (m,), signed as DAQP's.

    Returns:
        ``(passed, stationarity, primal, dual)``: whether all three hold, the
        stationarity residual, the largest bound violation beyond the
        tolerance (0 when none) and the largest multiplier beyond ``t_d`` on a
        row that is not at the matching bound (0 when none).
    """
    passed, stationarity, primal, dual, _exact = kkt_residuals(H, f, C, lo, hi, x, lam)
    return passed, stationarity, primal, dual


@njit(cache=True)
def kkt_residuals(H, f, C, lo, hi, x, lam):
    """:func:`certify_kkt` and whether every row is within round-off of its bounds.

    One pass over ``C`` for both. The round-off test: every row satisfies its
    bounds within ``1e-12 (1 + ||C_i|| ||x||_inf) (1 + |b|)``. The
    certificate's primal tolerance (the polish's, ``1e-9``) is meant for a
    polished point, exact on its working set: a C solver's answer accepted
    with a row ``1e-8`` past its bound leaves a held row by that much, and a
    lower level gains its square root on a degenerate stack. So the cascade
    accepts an answer whose multipliers pass the certificate only when it is
    that exact too (otherwise it polishes it).

    Returns:
        ``(passed, stationarity, primal, dual, exact)``: those of
        :func:`certify_kkt`, and whether the round-off test holds.
    """
    n = H.shape[0]
    m = C.shape[0]
    x_inf = 0.0
    f_inf = 0.0
    for j in range(n):
        x_inf = max(x_inf, abs(x[j]))
        f_inf = max(f_inf, abs(f[j]))
    grad = np.empty(n)
    hx_inf = 0.0
    for i in range(n):
        s = 0.0
        for j in range(n):
            s += H[i, j] * x[j]
        hx_inf = max(hx_inf, abs(s))
        grad[i] = s + f[i]
    t_d = 1e-10 * (1.0 + hx_inf + f_inf)
    primal = 0.0
    dual = 0.0
    finite = True
    exact = True
    for i in range(m):
        li = lam[i]
        if not np.isfinite(li):
            finite = False
        cx = 0.0
        cn = 0.0
        for j in range(n):
            c = C[i, j]
            cx += c * x[j]
            cn += c * c
            grad[j] += c * li
        norm = np.sqrt(cn)
        scale = 1e-9 * (1.0 + norm * (1.0 + x_inf))
        tight = 1e-12 * (1.0 + norm * x_inf)
        at_lo = False
        at_hi = False
        if lo[i] > -np.inf:
            t = scale * (1.0 + abs(lo[i]))
            primal = max(primal, lo[i] - cx - t)
            at_lo = cx - lo[i] <= t
            if np.isfinite(lo[i]) and lo[i] - cx > tight * (1.0 + abs(lo[i])):
                exact = False
        if hi[i] < np.inf:
            t = scale * (1.0 + abs(hi[i]))
            primal = max(primal, cx - hi[i] - t)
            at_hi = hi[i] - cx <= t
            if np.isfinite(hi[i]) and cx - hi[i] > tight * (1.0 + abs(hi[i])):
                exact = False
        if not np.isfinite(cx):
            finite = False
        if lo[i] == hi[i]:
            continue
        if li > t_d and not at_hi:
            dual = max(dual, li - t_d)
        elif li < -t_d and not at_lo:
            dual = max(dual, -li - t_d)
    stationarity = 0.0
    for j in range(n):
        if not np.isfinite(grad[j]) or not np.isfinite(x[j]):
            finite = False
        stationarity = max(stationarity, abs(grad[j]))
    passed = finite and stationarity <= t_d and primal <= 0.0 and dual <= 0.0
    return passed, stationarity, primal, dual, exact
