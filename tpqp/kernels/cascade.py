"""The whole exact hierarchical-QP cascade in one compiled call (numba, ``cache=True``).

:func:`run_cascade` is the level loop of :class:`tpqp.backends.hqp_.HierarchicalQP`
(whose Python implementation, ``kernel="numpy"``, is the readable reference
and the test oracle of this one) with every level QP solved by the dense
active-set method of :func:`tpqp.kernels.levelqp.polish_qp`, compiled:

- the levels arrive packed once: all rows stacked, ``J`` of shape (M, n), the
  bounds and activations of shape (M,), and the level boundaries;
- per level, in the order hard levels first (the steps of
  :mod:`tpqp.kernels.steps`, which the Python cascade calls too): the rows
  that constrain anything, scaled (a soft level by its largest row norm, a hard level row by
  row); the equality rows' SVD in the free subspace; the closed-form steps
  (least squares, a satisfied level, rows orthogonal in the free subspace, no
  freedom left); otherwise the level QP
  in ``x = [z; w_I]`` (held rows of the higher levels and this level's
  inequality rows with a slack each), solved from its feasible start ``x0``
  (``z = 0`` with the rows' current slack) by the primal active-set method,
  then proximal rounds that remove the bias of the Tikhonov term, all KKT
  checked;
- the level is fixed on that exact point: equality rows and violated
  inequality rows (slack above round-off) by the null space, satisfied
  inequality rows held;
- a hard level whose optimal violation exceeds the tolerance ends the solve as
  infeasible at that level; the final step minimizes ``||ydot||`` on what is
  left.

A QP the active-set method cannot certify (iteration limit, singular reduced
Hessian), an answer that leaves the held rows, or a non-finite point ends the
kernel with a code and the level; the backend then reruns the solve on its
Python path (its QP solver and fallback), so such a stack is never reported
solved by this kernel. Importing this module imports numba (and compiles or
loads the machine code on first call); ``import tpqp`` never imports it.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
from numba import njit, types

from . import daqp_c as _daqp_c
from . import quadprog_c as _quadprog_c
from .daqp_c import kkt_residuals as _kkt_residuals
from .daqp_c import make_settings as _daqp_settings
from .daqp_c import make_workspace as _daqp_workspace
from .daqp_c import solve_dense as _daqp_dense
from .daqp_c import solve_dense_warm as _daqp_dense_warm
from .levelqp import POLISH_ACTIVE_SET, POLISH_CODES, POLISH_OK
from .levelqp_numba import polish_qp, working_set_rounds
from .quadprog_c import make_workspace as _quadprog_workspace
from .quadprog_c import solve_dense as _quadprog_dense
from .steps import (
    PATH_CLOSED,
    PATH_EMPTY,
    PATH_NO_FREEDOM,
    PATH_NONE,
    PATH_QP,
    PATH_SATISFIED,
    PATH_SEPARABLE,
    fix_level,
    held_include,
    polish_level,
    prepare_step,
)
from .steps import held_holds as _held_holds
from .steps import held_in_subspace as _held_in_subspace

__all__ = [
    "CASCADE_FAILURES",
    "DAQP_AVAILABLE",
    "OUTCOMES",
    "PATH_NAMES",
    "QUADPROG_AVAILABLE",
    "RECORD_COLUMNS",
    "SOLVER_CODES",
    "run_cascade",
]

#: a level QP that its C solver did not answer and the active set solved
PATH_QP_RETRIED = 6
#: a level QP whose feasible start is a degenerate vertex, solved by the active set
PATH_QP_VERTEX = 7
#: ``{solver}``: the level-QP solver's name (:data:`SOLVER_NAMES`)
PATH_NAMES = {
    PATH_NONE: "",
    PATH_EMPTY: "empty",
    PATH_CLOSED: "closed-form",
    PATH_SATISFIED: "satisfied",
    PATH_NO_FREEDOM: "no freedom",
    PATH_SEPARABLE: "separable",
    PATH_QP: "qp:{solver}",
    PATH_QP_RETRIED: "qp:{solver}->active-set",
    PATH_QP_VERTEX: "qp:active-set (degenerate vertex start)",
}

#: status codes of :func:`run_cascade`
CASCADE_OK = 0
CASCADE_HARD_VIOLATED = 1
CASCADE_QP_FAILED = 2
CASCADE_LEFT_HELD = 3
CASCADE_NOT_FINITE = 4
CASCADE_TIME_LIMIT = 5
CASCADE_FAILURES = {
    CASCADE_HARD_VIOLATED: "hard level violated",
    CASCADE_QP_FAILED: "QP not certified",
    CASCADE_LEFT_HELD: "answer leaves the held constraints",
    CASCADE_NOT_FINITE: "non-finite point",
    CASCADE_TIME_LIMIT: "no time left for the QP",
}

# a monotonic clock callable from nopython code, for the time spent in QP solves
# and the solve's deadline
_CLOCK_ID = getattr(time, "CLOCK_MONOTONIC", -1)
if _CLOCK_ID >= 0:
    _clock_gettime = types.ExternalFunction(
        "clock_gettime",
        types.int32(types.int32, types.voidptr),
    )

    @njit(cache=True)
    def _now() -> float:  # pragma: no cover - compiled
        ts = np.zeros(2, dtype=np.int64)
        _clock_gettime(_CLOCK_ID, ts.ctypes.data)  # type: ignore[call-overload]
        return float(ts[0]) + float(ts[1]) * 1e-9

else:  # no clock_gettime (Windows): QP time is not measured inside the kernel, and
    # the deadline stops a solve only when it starts with no time left

    @njit(cache=True)
    def _now() -> float:  # pragma: no cover - compiled
        return 0.0


# --- the C level-QP solvers ---------------------------------------------------
# DAQP (tpqp/kernels/daqp_c.py) and quadprog (tpqp/kernels/quadprog_c.py) are
# called through their C entry points when their binding modules verified the
# installed library (``AVAILABLE``); the backend keeps a solver that is not
# bound on its Python path (an unbound solver answers with an exit flag, never a
# point). The machine code is the same with or without them (an unbound
# solver's symbol resolves to a stub that answers "unavailable", see the binding
# modules), so the kernels are cached on every installation.
DAQP_AVAILABLE = bool(_daqp_c.AVAILABLE)
QUADPROG_AVAILABLE = bool(_quadprog_c.AVAILABLE)


#: level-QP solver codes of :func:`run_cascade`
SOLVER_ACTIVE_SET = 0
SOLVER_DAQP = 1
SOLVER_QUADPROG = 2
SOLVER_NAMES = {SOLVER_ACTIVE_SET: "active-set", SOLVER_DAQP: "daqp", SOLVER_QUADPROG: "quadprog"}
SOLVER_CODES = {name: code for code, name in SOLVER_NAMES.items()}

#: outcomes of a level QP beyond the polish codes: a C solver's answer that its
#: own multipliers certify (no polish), and a C solver that returned no answer
OUTCOME_CERTIFIED = 20
OUTCOME_SOLVER_FAILED = 21
OUTCOMES = {
    **POLISH_CODES,
    OUTCOME_CERTIFIED: "certified: the solver's multipliers pass the KKT check",
    OUTCOME_SOLVER_FAILED: "rejected: the solver returned no answer",
}
#: the columns of :func:`run_cascade`'s per-QP records
RECORD_COLUMNS = ("level", "outcome", "iterations", "active", "moved", "polish", "exitflag")


def solver_settings(solver: str, profile: Any) -> np.ndarray:
    """The C solver's settings buffer for a tolerance profile.

    DAQP's ``DAQPSettings`` (:func:`tpqp.kernels.daqp_c.make_settings`) with
    the iteration limit of its Python adapter, a primal tolerance of 1e-12
    (the rows are scaled to norm 1 or less: a constraint DAQP leaves violated
    by more than round-off costs a polish, see
    :func:`tpqp.kernels.daqp_c.kkt_residuals`) and no
    proximal iterations (``eps_prox = 0``: a level QP is strictly convex, its
    ``epsilon ||z||^2`` term included, and an answer off by the proximal
    tolerance would fail the certificate and cost a polish); no time limit
    per call (the cascade stops at the solve's deadline between QPs).
    quadprog has no settings (the same buffer, unused).
    """
    return np.asarray(_daqp_settings(1e-12, int(profile.max_iter), 0.0, 0.0))


@njit(cache=True)
def _exact(code):
    """An outcome that is an exact, KKT-checked optimum."""
    return code == POLISH_OK or code == POLISH_ACTIVE_SET or code == OUTCOME_CERTIFIED


@njit(cache=True)
def _active_set_qp(H, f, C, lo, hi, x0, act_tol, unbias, regularization, r):
    """Solve a level QP from its feasible start by the compiled active set.

    The primal active-set method of ``polish_qp`` from ``x0`` (its phase 2 at
    once: rounds of phase 1 from the working set at ``x0`` cost 10-20 % more
    on the benchmark stacks), then, on a level QP (``unbias``), up to three
    proximal rounds ``f - epsilon [z_j; 0]`` that remove the Tikhonov bias, as
    the Python path's polish does (:func:`tpqp.kernels.steps.polish_level`,
    the Python cascade's polish, from ``x0`` with no polish rounds: the rounds
    solved on the answer's working set with one factorization, a round that
    fails its certificate there polished in full, a round that cannot be
    certified not taken). Returns ``(x, outcome, iterations, active, seconds,
    calls)``: the whole call is the QP solver's time, and each round is a QP
    solver call (``calls`` counts the level QP and its rounds).
    """
    t0 = _now()
    iterations = 20 * (C.shape[0] + H.shape[0]) + 20
    epsilon = regularization if unbias else 0.0  # no rounds on the minimum-norm step
    x, code, used, active, rounds = polish_level(
        H, f, C, lo, hi, x0, x0, act_tol, np.int64(0), iterations, epsilon, r
    )
    return x, code, used, active, _now() - t0, 1 + rounds


@njit(cache=True)
def _working_guess(C, lo, hi, x, tol, start):
    """Guess a working set at ``x``: the rows within ``tol`` of a bound, independent ones.

    Row ``i`` is tight when it is within ``tol (1 + |b|)`` of a finite bound
    ``b`` of an inequality row or past it (at a feasible start: at the bound;
    equality rows are active anyway). The
    tight rows are taken in row order and kept while they are linearly
    independent of the equality rows and of the rows kept before them
    (modified Gram-Schmidt: a row whose part outside their span is below
    ``1e-9`` of its norm is dependent), so DAQP takes the whole guess (it
    stops at the first dependent flagged row, see
    :func:`tpqp.kernels.daqp_c.solve_dense_warm`).

    Writes ``start[:m]`` (``1`` upper, ``-1`` lower, ``0`` not started) and
    returns ``(tight, rank)``: the number of tight rows (equality rows
    included) and the rank of the tight rows.
    """
    tight, rank, _t, _r, _e = _guess_rows(C, lo, hi, x, tol, start, np.int64(0))
    return tight, rank


@njit(cache=True)
def _guess_rows(C, lo, hi, x, tol, start, split):
    """:func:`_working_guess`, and its counts over the inequality rows before ``split``.

    Returns ``(tight, rank, tight_before, rank_before, equalities)``: those of
    :func:`_working_guess`, the tight rows and their rank when the rows before
    ``split`` have been taken (the equality rows, taken first, included) and
    the number of equality rows. With no equality rows, the counts before
    ``split`` are those of :func:`_working_guess` on the rows ``C[:split]``
    alone, and on ``C[:split, :r]`` when those rows are zero past column ``r``
    (the held rows of a level QP, in ``z``): the same sums, the same
    Gram-Schmidt, one pass for the warm start and the vertex test.
    """
    m, n = C.shape
    basis = np.zeros((min(m, n), n))
    rank = 0
    tight = 0
    tight_before = 0
    rank_before = 0
    equalities = 0
    v = np.zeros(n)
    for sweep in range(2):  # the equality rows first, then the tight inequality rows
        for i in range(m):
            if sweep == 1 and i == split:
                tight_before, rank_before = tight, rank
            side = 0
            if lo[i] == hi[i]:
                if sweep == 0:
                    side = 2
                    equalities += 1
            elif sweep == 1:
                cx = 0.0
                for j in range(n):
                    cx += C[i, j] * x[j]
                if hi[i] < np.inf and hi[i] - cx <= tol * (1.0 + abs(hi[i])):
                    side = 1
                elif lo[i] > -np.inf and cx - lo[i] <= tol * (1.0 + abs(lo[i])):
                    side = -1
            if sweep == 1 or lo[i] == hi[i]:
                start[i] = 0
            if side == 0:
                continue
            tight += 1
            if rank == n:
                continue
            norm = 0.0
            for j in range(n):
                v[j] = C[i, j]
                norm += v[j] * v[j]
            norm = np.sqrt(norm)
            for q in range(rank):
                d = 0.0
                for j in range(n):
                    d += basis[q, j] * v[j]
                for j in range(n):
                    v[j] -= d * basis[q, j]
            rest = 0.0
            for j in range(n):
                rest += v[j] * v[j]
            rest = np.sqrt(rest)
            if norm == 0.0 or rest <= 1e-9 * norm:
                continue
            for j in range(n):
                basis[rank, j] = v[j] / rest
            rank += 1
            if side != 2:
                start[i] = side
    if split >= m:
        tight_before, rank_before = tight, rank
    return tight, rank, tight_before, rank_before, equalities


@njit(cache=True)
def _descent_sides(H, f, C, lo, hi, x, start):
    """Move a guessed row to its other bound where the descent from ``x`` crosses its band.

    The guess of :func:`_guess_rows` starts each tight row at the bound it is
    at. A row whose objective's descent points back into its band leaves that
    bound at the optimum; if the band is narrower than how far the Cauchy step
    (steepest descent, exact line search: ``t = g'g / g'Hg`` with ``g = H x + f``)
    moves the row, ``t |C_i g| >= hi_i - lo_i``, the row most likely ends at its
    other bound, where this guess starts it (a narrow held band that a lower
    level pulls across: the 30-variable stack of tasks' box below its first
    level, where DAQP then needs 2-9 iterations instead of about 40). A row
    the step moves less, or outward, keeps its side. Only the sides change:
    the rows started, their count and their independence (the vertex test)
    are those of :func:`_guess_rows`, and a wrong guess costs DAQP
    iterations, never the answer (its certificate decides).
    """
    m, n = C.shape
    g = H @ x + f
    Hg = H @ g
    gg = 0.0
    gHg = 0.0
    for j in range(n):
        gg += g[j] * g[j]
        gHg += g[j] * Hg[j]
    if gg == 0.0:
        return
    t = gg / gHg if gHg > 0.0 else np.inf
    for i in range(m):
        side = start[i]
        if side == 0 or lo[i] == hi[i] or not (np.isfinite(lo[i]) and np.isfinite(hi[i])):
            continue
        d = 0.0
        for j in range(n):
            d -= C[i, j] * g[j]
        if (side > 0 and d < 0.0) or (side < 0 and d > 0.0):  # the descent leaves this bound
            if t * abs(d) >= hi[i] - lo[i]:
                start[i] = -side


@njit(cache=True)
def _answer_guess(lam, start):
    """The working set of a DAQP answer as a guess: the sign of each multiplier.

    DAQP's ``lam`` is non-zero on its final working set (independent rows),
    positive at an upper bound, negative at a lower one.
    """
    for i in range(lam.shape[0]):
        start[i] = 1 if lam[i] > 0.0 else (-1 if lam[i] < 0.0 else 0)


@njit(cache=True)
def _external_answer(solver, H, f, C, lo, hi, x0, act_tol, settings, work):
    """One call of a C solver, then its certificate or the polish.

    ``work[2]`` is the warm start ``(start, rows)``: DAQP starts its working
    set from ``start[:m]`` (:func:`tpqp.kernels.daqp_c.solve_dense_warm`)
    when ``rows[0]`` is this QP's row count ``m``, else cold. After an
    accepted answer the guess becomes that answer's working set (DAQP's
    multipliers, or the rows at their bounds at a polished point), so the
    next call on the same rows, a proximal round, starts from the answer it
    rounds; after a rejected one it is cleared. A warm start changes the
    iterations, not what is accepted: the KKT certificate and
    the round-off test of :func:`tpqp.kernels.daqp_c.kkt_residuals` decide as on a
    cold start.

    Returns ``(x, outcome, solver_iterations, polish_iterations, active,
    exitflag, seconds)``; ``seconds`` is the time inside the C call only.
    """
    problem, result, xbuf, lbuf, sense = work[0]
    fwork, iwork, qx, qlam = work[1]
    start, rows = work[2]
    m = C.shape[0]
    warm = rows[0] == m and m > 0
    rows[0] = -1  # cleared unless an answer is accepted below
    t0 = _now()
    if solver == SOLVER_DAQP:
        if warm:
            xv, lam, exitflag, iters = _daqp_dense_warm(
                H, f, C, lo, hi, settings, problem, result, xbuf, lbuf, sense, start
            )
        else:
            xv, lam, exitflag, iters = _daqp_dense(
                H, f, C, lo, hi, settings, problem, result, xbuf, lbuf, sense
            )
        solved = exitflag == 1 or exitflag == 2
    else:  # no margin: quadprog's "no solution" on dependent tight rows is retried below
        xv, lam, exitflag, iters = _quadprog_dense(H, f, C, lo, hi, fwork, iwork, qx, qlam, 0.0)
        solved = exitflag == 0
    seconds = _now() - t0
    x = xv.copy()  # the answer is a view of the reused buffer
    if not solved:
        return x0, OUTCOME_SOLVER_FAILED, iters, 0, 0, exitflag, seconds
    for j in range(x.shape[0]):
        if not np.isfinite(x[j]):
            return x0, OUTCOME_SOLVER_FAILED, iters, 0, 0, exitflag, seconds
    passed, _s, _p, _d, exact = _kkt_residuals(H, f, C, lo, hi, x, lam)
    if passed and exact:
        active = 0
        for i in range(lam.shape[0]):
            if lam[i] != 0.0:
                active += 1
        if solver == SOLVER_DAQP:
            _answer_guess(lam, start)
            rows[0] = m
        return x, OUTCOME_CERTIFIED, iters, 0, active, exitflag, seconds
    # then the primal active set from x0 finishes, as the Python path's polish
    rounds = np.int64(8)
    limit = 20 * (C.shape[0] + H.shape[0]) + 20
    xp, code, used, active = polish_qp(H, f, C, lo, hi, x, x0, act_tol, rounds, limit)
    if code != POLISH_OK and code != POLISH_ACTIVE_SET:
        return x0, code, iters, used, active, exitflag, seconds
    if solver == SOLVER_DAQP:
        _working_guess(C, lo, hi, xp, act_tol, start)
        rows[0] = m
    return xp, code, iters, used, active, exitflag, seconds


@njit(cache=True)
def _solve_qp(solver, H, f, C, lo, hi, x0, act_tol, unbias, regularization, r, settings, work):
    """Solve a level QP with the chosen solver; every answer exact and KKT-checked.

    ``SOLVER_ACTIVE_SET``: :func:`_active_set_qp`. A C solver (DAQP, quadprog):
    its answer is accepted when its own multipliers pass the KKT certificate,
    otherwise polished from it (``polish_qp``), otherwise rejected; on a level
    QP (``unbias``) up to three proximal rounds ``f - epsilon [z_j; 0]`` remove
    the Tikhonov bias as the Python path's ``_unbiased`` does. The rounds are
    solved on the working set of the exact answer with one factorization
    (``working_set_rounds``: a matrix-vector product per round, each round's
    point certified on its own); a round that fails its certificate there (its
    working set changed) is solved in full by the same solver and certified
    (or polished) as the first answer, and a round that cannot be certified is
    not taken. The rounds stop when the point no longer moves. A C solver that
    returns no answer (dual active sets call some feasible, degenerate level
    QPs infeasible: ``x0`` is feasible by construction) is retried by the
    compiled active set from ``x0``, the Python path's proximal retry in one
    compiled step.

    Returns:
        ``(x, outcome, iterations, polish_iterations, active, exitflag,
        seconds, retried, calls)``: the point (``x0`` on a rejection), the outcome of
        the first answer (:data:`OUTCOMES`), the solver's iterations, the
        polish's (or the retry's) iterations, the final active-set size, the
        solver's last exit flag (0 for the active set), the time spent inside
        the QP solves (the C solver calls, the rounds and the retry: each is a
        QP solver), whether the active set retried, and the number of QP
        solves (the first answer, each round, a round's attempt on the working
        set that failed its certificate and the retry each count:
        ``Solution.qp_calls`` counts every QP solved, as on the Python path).
    """
    if solver == SOLVER_ACTIVE_SET:
        x, code, used, active, seconds, calls = _active_set_qp(
            H, f, C, lo, hi, x0, act_tol, unbias, regularization, r
        )
        return x, code, used, 0, active, 0, seconds, False, calls
    x, code, iters, used, active, exitflag, seconds = _external_answer(
        solver, H, f, C, lo, hi, x0, act_tol, settings, work
    )
    if code == OUTCOME_SOLVER_FAILED:
        x, code, used, active, retry, _calls = _active_set_qp(
            H, f, C, lo, hi, x0, act_tol, unbias, regularization, r
        )
        return x, code, iters, used, active, exitflag, seconds + retry, True, 1 + _calls
    if not _exact(code) or not unbias or regularization <= 0.0:
        return x, code, iters, used, active, exitflag, seconds, False, 1
    calls = 1
    left = np.int64(3)
    fx = f  # the gradient of the QP that x solves
    while left > 0:
        t0 = _now()
        x, taken, settled, k = working_set_rounds(
            H, f, C, lo, hi, x, fx, act_tol, regularization, r, left
        )
        seconds += _now() - t0
        calls += taken
        left -= taken
        if taken > 0:
            active = k
        if settled or left == 0:
            break
        # the round failed its certificate on that working set: the solver solves it
        calls += 2
        left -= 1
        shifted = f.copy()
        for j in range(r):
            shifted[j] -= regularization * x[j]
        xr, c2, it2, u2, a2, e2, s2 = _external_answer(
            solver, H, shifted, C, lo, hi, x0, act_tol, settings, work
        )
        iters += it2
        used += u2
        seconds += s2
        if not _exact(c2):
            break
        step = np.abs(xr - x).max() if xr.shape[0] else 0.0
        x, active, exitflag, fx = xr, a2, e2, shifted
        scale = 1.0 + (np.abs(x).max() if x.shape[0] else 0.0)
        if step <= 1e-14 * scale:
            break
    return x, code, iters, used, active, exitflag, seconds, False, calls


@njit(cache=True)
def run_cascade(
    J, lo_all, hi_all, act_all, offsets, hard, order, rtol, regularization, weighted,
    hold_margin, act_tol, held_tol, certify_tol, time_left, solver, settings, separable,
):  # fmt: skip
    """Run the exact cascade on packed levels (see the module docstring).

    Args:
        J: every level's rows stacked, shape (M, n), C-contiguous.
        lo_all: lower bounds, shape (M,) (``-inf`` allowed).
        hi_all: upper bounds, shape (M,) (``+inf`` allowed).
        act_all: activations, shape (M,).
        offsets: level ``k`` holds rows ``offsets[k]:offsets[k + 1]``, shape (L + 1,).
        hard: whether each level is hard, shape (L,).
        order: the order in which the levels are solved (hard first), shape (L,).
        rtol: rank tolerance relative to a level's Frobenius norm.
        regularization: ``epsilon``, the weight of ``||z||^2`` in a level QP.
        weighted: weight each row's slack cost by its activation.
        hold_margin: how far a held row may move past its optimal slack.
        act_tol: rows this close to a bound start in the active set.
        held_tol: how far a QP answer may leave a held row.
        certify_tol: largest violation of a hard level that counts as feasible.
        time_left: what is left of the solve's time limit [s]; a QP due after
            it has run out is not started (:data:`CASCADE_TIME_LIMIT` at its level).
        solver: the level-QP solver (:data:`SOLVER_NAMES`): the compiled active
            set, or DAQP or quadprog through their C entry points.
        settings: the C solver's settings (:func:`solver_settings`).
        separable: a level whose rows are pairwise orthogonal in the free
            subspace takes its closed form (path ``PATH_SEPARABLE``, see
            :func:`tpqp.kernels.steps.separable_step`) when it keeps the held
            rows; False solves its QP.

    Returns:
        ``(y, status, failed_level, value, ranks, paths, qp_calls, qp_time, polish)``:
        the point (the last good one on a failure), the status
        (:data:`CASCADE_FAILURES`, 0 solved), the level that failed (-1: the
        minimum-norm step or none), a value that goes with the status (the hard
        violation, or the polish code of a failed QP), each level's rank (-1 if not
        reached) and path code (:data:`PATH_NAMES`), the number of QP solves (a
        level's proximal rounds each count), the time spent inside the QP solves [s]
        (the solver calls and the rounds; a C solver's certificate and the polish are
        not in it; the active set is the solver), and one row per QP
        (:data:`RECORD_COLUMNS`): level (-1 for the minimum-norm step), outcome
        (:data:`OUTCOMES`), solver iterations, final working-set size, how far the
        answer is from the feasible start, polish iterations and the solver's exit
        flag.
    """
    t_end = _now() + time_left
    M, n = J.shape
    L = offsets.shape[0] - 1
    y = np.zeros(n)
    Z = np.eye(n)
    G = np.zeros((M + 1, n))
    hlo = np.zeros(M + 1)
    hhi = np.zeros(M + 1)
    nh = np.int64(0)  # np.int64, as every constant passed on below: numba
    # compiles a callee once more for a literal's type (Literal[int](0))
    ranks = np.full(L, -1, dtype=np.int64)
    paths = np.zeros(L, dtype=np.int64)
    polish = np.zeros((L + 1, len(RECORD_COLUMNS)))
    # the C solvers' buffers, for the largest level QP: r + m_I variables, held + m_I rows
    # and DAQP's warm start (see _external_answer): a guess per row, and the row
    # count it is for (-1: none)
    work = (
        _daqp_workspace(n + M, 2 * M + 1),
        _quadprog_workspace(n + M, 2 * M + 1),
        (np.zeros(2 * M + 1, dtype=np.int64), np.full(1, -1, dtype=np.int64)),
    )
    guess, guess_rows = work[2]
    pin = np.zeros(M + 1, dtype=np.int64)  # the held rows' guess, for the vertex test
    npolish = 0
    qp_calls = 0
    qp_time = 0.0
    for oi in range(L):
        k = order[oi]
        start, stop = offsets[k], offsets[k + 1]
        # rows, scaling, the equality SVD, the closed forms and the level QP
        # (tpqp/kernels/steps.py, the steps the Python cascade calls too)
        (path, rank, row_tol, Vt, Je, be, Ji, li, ui, y_new, H, f, C, lo_q, hi_q, x0,
         nc) = prepare_step(
            J[start:stop], lo_all[start:stop], hi_all[start:stop], act_all[start:stop],
            hard[k], rtol, weighted, regularization, y, Z, G, hlo, hhi, nh, separable,
        )  # fmt: skip
        ranks[k] = rank
        paths[k] = path
        if path == PATH_EMPTY:
            continue
        if path == PATH_QP:
            r = Z.shape[1]
            nx = H.shape[0]
            if _now() >= t_end:
                return (y, CASCADE_TIME_LIMIT, k, 0.0, ranks, paths, qp_calls, qp_time,
                        polish[:npolish])  # fmt: skip
            # the warm start: the rows at a bound at the feasible start (the held
            # rows the level above left at their bounds, this level's rows at the
            # bound their slack starts on; DAQP's guess turns a narrow band that
            # the descent crosses to its other bound). On a degenerate vertex (more of them
            # than variables, spanning all of them; or so for the held rows alone
            # in z: the levels above pinned what is left) a dual method goes
            # astray (DAQP calls such QPs infeasible) and the primal active set
            # from that vertex decides in a few iterations
            level_solver = solver
            if solver != SOLVER_ACTIVE_SET:  # the active set needs neither guess nor test
                tight, guess_rank, held_tight, held_rank, equalities = _guess_rows(
                    C, lo_q, hi_q, x0, act_tol, guess, np.int64(nc)
                )
                guess_rows[0] = C.shape[0]
                vertex = guess_rank == nx and tight > nx
                if not vertex and nc > r > 0:
                    if equalities > 0:  # taken before the held rows: count those alone
                        held_tight, held_rank = _working_guess(
                            np.ascontiguousarray(C[:nc, :r]), lo_q[:nc], hi_q[:nc], x0[:r],
                            act_tol, pin,
                        )  # fmt: skip
                    vertex = held_rank == r and held_tight > r
                if vertex:
                    level_solver = SOLVER_ACTIVE_SET
                    paths[k] = PATH_QP_VERTEX
                elif solver == SOLVER_DAQP:  # the only solver that starts from the guess
                    _descent_sides(H, f, C, lo_q, hi_q, x0, guess)
            x, code, used, polished, active, exitflag, seconds, retried, calls = _solve_qp(
                level_solver, H, f, C, lo_q, hi_q, x0, act_tol, np.bool_(True), regularization, r,
                settings, work,
            )  # fmt: skip
            if retried:
                paths[k] = PATH_QP_RETRIED
            qp_time += seconds
            qp_calls += calls
            polish[npolish, 0] = k
            polish[npolish, 1] = code
            polish[npolish, 2] = used
            polish[npolish, 3] = active
            polish[npolish, 4] = np.abs(x - x0).max() if nx else 0.0
            polish[npolish, 5] = polished
            polish[npolish, 6] = exitflag
            npolish += 1
            if not _exact(code):
                return (y, CASCADE_QP_FAILED, k, float(code), ranks, paths, qp_calls,
                        qp_time, polish[:npolish])  # fmt: skip
            y_new = y + Z @ np.ascontiguousarray(x[:r])
            if not _held_holds(G, hlo, hhi, nh, y_new, held_tol):
                return (y, CASCADE_LEFT_HELD, k, 0.0, ranks, paths, qp_calls, qp_time,
                        polish[:npolish])  # fmt: skip
            held_include(G, hlo, hhi, nh, y_new, 0.0)
        # --- fix the level at its optimum (the point is exact) -----------------
        Z, nh, worst = fix_level(
            Z, Vt, rank, Je, be, Ji, li, ui, y_new, np.bool_(True), 0.0, row_tol, G, hlo, hhi, nh,
            hold_margin,
        )  # fmt: skip
        if hard[k] and worst > certify_tol:
            return (y, CASCADE_HARD_VIOLATED, k, worst, ranks, paths, qp_calls,
                    qp_time, polish[:npolish])  # fmt: skip
        y = y_new
    # --- the remaining freedom minimizes ||ydot|| --------------------------------
    r = Z.shape[1]
    if r > 0:
        candidate = y - Z @ (Z.T @ y)
        if _held_holds(G, hlo, hhi, nh, candidate, 0.0):
            y = candidate
        else:
            C, lo_q, hi_q = _held_in_subspace(G, hlo, hhi, nh, y, Z, 1e-12)
            H = np.eye(r)
            f = Z.T @ y
            x0 = np.zeros(r)
            if _now() >= t_end:
                return (y, CASCADE_TIME_LIMIT, -1, 0.0, ranks, paths, qp_calls, qp_time,
                        polish[:npolish])  # fmt: skip
            if solver == SOLVER_DAQP:  # the only solver that starts from a guess
                _working_guess(C, lo_q, hi_q, x0, act_tol, guess)
                guess_rows[0] = C.shape[0]
            x, code, used, polished, active, exitflag, seconds, _retried, calls = _solve_qp(
                solver, H, f, C, lo_q, hi_q, x0, act_tol, np.bool_(False), 0.0, r, settings, work
            )
            qp_time += seconds
            qp_calls += calls
            polish[npolish, 0] = -1
            polish[npolish, 1] = code
            polish[npolish, 2] = used
            polish[npolish, 3] = active
            polish[npolish, 4] = np.abs(x).max()
            polish[npolish, 5] = polished
            polish[npolish, 6] = exitflag
            npolish += 1
            if not _exact(code):
                return (y, CASCADE_QP_FAILED, -1, float(code), ranks, paths, qp_calls,
                        qp_time, polish[:npolish])  # fmt: skip
            y_new = y + Z @ x
            if not _held_holds(G, hlo, hhi, nh, y_new, held_tol):
                return (y, CASCADE_LEFT_HELD, -1, 0.0, ranks, paths, qp_calls, qp_time,
                        polish[:npolish])  # fmt: skip
            y = y_new
    for j in range(n):
        if not np.isfinite(y[j]):
            return (y, CASCADE_NOT_FINITE, -1, 0.0, ranks, paths, qp_calls, qp_time,
                    polish[:npolish])  # fmt: skip
    return y, CASCADE_OK, -1, 0.0, ranks, paths, qp_calls, qp_time, polish[:npolish]
