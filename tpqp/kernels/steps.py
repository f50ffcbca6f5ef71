"""Compiled steps of the hierarchical-QP cascade (numba, ``cache=True``).

The ``hqp-<solver>`` backends other than the exact compiled path run the
cascade of :class:`tpqp.backends.hqp_.HierarchicalQP` in Python, one QP
solver call per level. Around each call the cascade does a level's glue:
select and scale the rows, split equalities from inequalities, the SVD of
the equality rows in the free subspace, the closed-form steps, the level
QP's assembly, then, once the level is solved, the fix decision (violated
inequality rows into the null space, satisfied ones held) and the null-space
update. With ``kernel="numba"`` that glue is two compiled calls per level:

- :func:`prepare_level`: everything before the QP solver (the path the level
  takes, its rank, the closed-form point or the arrays of its
  :class:`~tpqp.kernels.levelqp.LevelQP`);
- :func:`fix_level`: everything after it (the new free subspace, the held
  rows appended in place, the level's violation for the hard-level check);

and the polish of the solver's answer with its Tikhonov de-bias rounds in one
call (:func:`polish_level`, the compiled
:func:`tpqp.kernels.levelqp.polish_level`),

plus the held-row checks :func:`held_holds`, :func:`held_include` and
:func:`held_in_subspace`. The numpy functions of ``tpqp/backends/hqp_.py``
(``select_rows``, ``prepare_level``, ``build_level_qp``, ``_Held`` and
``HierarchicalQP._fix_level``) are the reference of these, ``kernel="numpy"``,
and the tests cross-check them step by step and solve by solve.

The whole compiled cascade (:func:`tpqp.kernels.cascade.run_cascade`) runs
its levels through the same :func:`prepare_level` and :func:`fix_level`: one
implementation of a level's glue, called from Python by the ``hqp-<solver>``
cascades and from compiled code by the exact ones.

Held rows live in preallocated buffers ``G`` (capacity, n), ``hlo``, ``hhi``
of which the first ``nh`` rows are in use. Importing this module imports
numba; ``import tpqp`` never imports it.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .levelqp_numba import polish_level  # the polish and its de-bias rounds, compiled

__all__ = [
    "PATH_CLOSED",
    "PATH_EMPTY",
    "PATH_NO_FREEDOM",
    "PATH_QP",
    "PATH_SATISFIED",
    "PATH_SEPARABLE",
    "SEPARABLE_COSINE",
    "fix_level",
    "held_holds",
    "held_in_subspace",
    "held_include",
    "polish_level",
    "prepare_level",
]

#: per-level path codes of the cascade (:func:`prepare_level`, and
#: :func:`tpqp.kernels.cascade.run_cascade`, which adds its retried QP path)
PATH_NONE = 0
PATH_EMPTY = 1
PATH_CLOSED = 2
PATH_SATISFIED = 3
PATH_NO_FREEDOM = 4
PATH_QP = 5
#: the closed form of a level whose rows are pairwise orthogonal in the free subspace
#: (:func:`separable_step`); 6 and 7 are the QP paths of ``run_cascade``
PATH_SEPARABLE = 8

#: rows ``a_i, a_j`` count as orthogonal when ``|a_i . a_j| <= SEPARABLE_COSINE |a_i| |a_j|``
#: (see :func:`separable_step`)
SEPARABLE_COSINE = 1e-14
#: a row's squared (weighted) norm must be at least this many times the level QP's
#: ``epsilon`` for the closed form (see :func:`separable_step`)
SEPARABLE_MARGIN = 1e4


@njit(cache=True)
def _held_holds(G, hlo, hhi, nh, y, slack):
    """Every held row holds at ``y`` within ``slack``."""
    n = y.shape[0]
    for i in range(nh):
        v = 0.0
        for j in range(n):
            v += G[i, j] * y[j]
        if v < hlo[i] - slack or v > hhi[i] + slack:
            return False
    return True


@njit(cache=True)
def _held_in_subspace(G, hlo, hhi, nh, y, Z, row_tol):
    """Held rows in ``z``: ``lo - G y <= (G Z) z <= hi - G y``, constant rows dropped."""
    n, r = Z.shape
    C = np.ascontiguousarray(G[:nh]) @ Z
    lo = np.zeros(nh)
    hi = np.zeros(nh)
    count = 0
    for i in range(nh):  # row i of G Z moved to row `count`, kept if it is not constant
        gy = 0.0
        for k in range(n):
            gy += G[i, k] * y[k]
        s = 0.0
        for j in range(r):
            s += C[i, j] * C[i, j]
        if s > row_tol * row_tol:
            if count < i:
                for j in range(r):
                    C[count, j] = C[i, j]
            lo[count] = hlo[i] - gy
            hi[count] = hhi[i] - gy
            count += 1
    if count == nh:
        return C, lo, hi
    return np.ascontiguousarray(C[:count]), lo[:count].copy(), hi[:count].copy()


#: ``held_holds(G, hlo, hhi, nh, y, slack)``: every held row holds at ``y`` within ``slack``
held_holds = _held_holds
#: ``held_in_subspace(G, hlo, hhi, nh, y, Z, row_tol)``: the held rows in ``z``,
#: ``(G Z, lo - G y, hi - G y)`` with the rows ``Z`` makes constant dropped
held_in_subspace = _held_in_subspace


@njit(cache=True)
def held_include(G, hlo, hhi, nh, y, margin):
    """Widen the first ``nh`` held bounds in place so that ``y`` satisfies them with ``margin``."""
    n = y.shape[0]
    for i in range(nh):
        v = 0.0
        for j in range(n):
            v += G[i, j] * y[j]
        hlo[i] = min(hlo[i], v - margin)
        hhi[i] = max(hhi[i], v + margin)


@njit(cache=True)
def separable_step(Ae, te, AiZ, lo, hi, wi, row_tol, regularization):
    r"""The closed form of a level whose rows are pairwise orthogonal in ``z``.

    With the rows ``a_i`` of ``[A_e; J_I Z]`` pairwise orthogonal, a row of
    norm 0 left aside, the level's rows constrain independent directions:
    every row reaches its target at once (violation 0, the optimum of the
    level), and the point of least norm that does is

    .. math::

        z = \sum_i a_i \, t_i / \|a_i\|^2,\quad
        t_i = b_i \text{ (equality)},\; \operatorname{clip}(0, l_i, u_i)
        \text{ (inequality)},

    the limit of the level QP's Tikhonov-regularized answer as its de-bias
    rounds go on (row ``i``'s error shrinks by ``epsilon / (epsilon +
    |a_i|^2)`` per round), as the least-squares closed form is for a level of
    equality rows. Activation weights change no row's target: the cost is 0 at this
    point either way. A row that is zero in ``z`` cannot move (the QP leaves
    its slack where it is, as this point does); a row of norm at or below
    ``row_tol`` but not zero is not decided here: the QP's answer on it is its
    regularization's, not a limit this point equals. Nor is a row whose weighted
    squared norm ``w_i^2 |a_i|^2`` is below ``SEPARABLE_MARGIN epsilon``: the
    rounds shrink its error by ``epsilon / (epsilon + w_i^2 |a_i|^2)`` each,
    too slowly to reach this point (a row entering at a small activation with
    ``weight_by_activation``, a row a few orders below the level's largest):
    the closed form is taken only where it is the QP path's answer to
    round-off, ``(1e-4)^4`` relative after the first answer and three rounds.

    Orthogonal means ``|a_i . a_j| <= SEPARABLE_COSINE |a_i| |a_j|``: then row
    ``i`` misses its target by at most ``SEPARABLE_COSINE sqrt(m) |a_i| ||z||``
    (the sum of the other rows' components along it), 1e-12 relative for up
    to 1e4 rows, below the round-off threshold that decides whether a row is
    at its bound (``1e-9 (1 + ||J_i||_1 ||y||_inf)``, the level's fix), and
    the point is the least-norm one to the same order. Rows orthogonal in
    exact arithmetic (a box, permuted or scaled identity rows, rows of an
    orthogonal matrix) compute to cosines of a few 1e-16.

    Args:
        Ae: equality rows in ``z`` (activation-weighted or not), shape (m_E, r).
        te: their targets (weighted as ``Ae``), shape (m_E,).
        AiZ: inequality rows in ``z``, shape (m_I, r).
        lo: their lower bounds minus their value at ``y``, shape (m_I,).
        hi: their upper bounds minus their value at ``y``, shape (m_I,).
        wi: the inequality rows' slack weights (activations, or ones), shape (m_I,).
        row_tol: the level's rank tolerance.
        regularization: the level QP's ``epsilon``.

    Returns:
        ``(z, separable)``: the step (zeros when not separable) and whether
        the rows are separable.
    """
    me, r = Ae.shape
    mi = AiZ.shape[0]
    m = me + mi
    A = np.empty((m, r))
    t = np.empty(m)
    for i in range(me):
        for j in range(r):
            A[i, j] = Ae[i, j]
        t[i] = te[i]
    for i in range(mi):
        for j in range(r):
            A[me + i, j] = AiZ[i, j]
        t[me + i] = min(max(0.0, lo[i]), hi[i])
    z = np.zeros(r)
    gram = A @ A.T  # BLAS: faster than the loops even where most pairs are tested
    for i in range(m):
        s = gram[i, i]
        if s > 0.0 and np.sqrt(s) <= row_tol:
            return z, False
        w = wi[i - me] if i >= me else 1.0  # the equality rows come weighted
        if s > 0.0 and w * w * s < SEPARABLE_MARGIN * regularization:
            return z, False
    for i in range(m):
        if gram[i, i] == 0.0:
            continue
        for k in range(i + 1, m):
            if gram[k, k] == 0.0:
                continue
            bound = SEPARABLE_COSINE * np.sqrt(gram[i, i]) * np.sqrt(gram[k, k])
            if abs(gram[i, k]) > bound:
                return z, False
    for i in range(m):
        if gram[i, i] > 0.0 and t[i] != 0.0:
            c = t[i] / gram[i, i]
            for j in range(r):
                z[j] += A[i, j] * c
    return z, True


@njit(cache=True)
def prepare_level(
    J, lower, upper, activation, hard, rtol, weighted, regularization, y, Z, G, hlo, hhi, nh
):  # fmt: skip
    """:func:`prepare_step` with its closed forms all tried (``separable=True``)."""
    return prepare_step(
        J, lower, upper, activation, hard, rtol, weighted, regularization, y, Z, G, hlo, hhi,
        nh, np.bool_(True),
    )  # fmt: skip


@njit(cache=True)
def prepare_step(
    J, lower, upper, activation, hard, rtol, weighted, regularization, y, Z, G, hlo, hhi, nh,
    separable,
):  # fmt: skip
    """One level of the cascade up to its QP solver call.

    Args:
        J: the level's rows, shape (m, n).
        lower: their lower bounds, shape (m,) (``-inf`` allowed).
        upper: their upper bounds, shape (m,) (``+inf`` allowed).
        activation: their activations, shape (m,).
        hard: whether the level is hard (rows scaled one by one, not by the
            largest row norm).
        rtol: rank tolerance relative to the scaled rows' Frobenius norm.
        weighted: weight each row's cost by its activation (a soft level's:
            a hard level's rows hold whatever their activation).
        regularization: ``epsilon``, the weight of ``||z||^2`` in the level QP.
        y: current point, shape (n,).
        Z: free subspace, shape (n, r), C-contiguous.
        G: held rows' buffer, shape (capacity, n); its first ``nh`` rows are held.
        hlo: their lower bounds, shape (capacity,).
        hhi: their upper bounds, shape (capacity,).
        nh: number of held rows.
        separable: try the closed form of a level whose rows are pairwise
            orthogonal in the free subspace (:func:`separable_step`, kept if
            it satisfies every held row); False leaves such a level to its QP.

    Returns:
        ``(path, rank, row_tol, Vt, Je, be, Ji, li, ui, y_new, H, f, C, lo, hi,
        x0, held)``: the path code (``PATH_EMPTY``, ``PATH_CLOSED``,
        ``PATH_SATISFIED``, ``PATH_SEPARABLE``, ``PATH_NO_FREEDOM`` or
        ``PATH_QP``: a QP to solve),
        the rank of the equality rows in the free subspace and their right
        singular vectors (shape (r, r); unused when the rank is 0), the rank
        tolerance, the scaled equality rows and right-hand sides, the scaled
        inequality rows and bounds, the point of a closed-form path (``y``
        otherwise), and on ``PATH_QP`` the level QP (``H, f, C, lo, hi, x0``
        and its number of held rows; empty arrays otherwise).
    """
    # a hard level's rows must hold whatever their activation: weights are for
    # the trade-offs of soft levels
    weigh = weighted and not hard
    m_all, n = J.shape
    r = Z.shape[1]
    # --- the rows that constrain anything (activation > 0, a finite bound), their
    # norms, and how many are equalities: one pass -----------------------------------
    m = 0
    me = 0
    for i in range(m_all):
        if activation[i] > 0.0 and (np.isfinite(lower[i]) or np.isfinite(upper[i])):
            m += 1
    empty2 = np.zeros((0, 0))
    empty1 = np.zeros(0)
    if m == 0:
        return (PATH_EMPTY, 0, 0.0, empty2, np.zeros((0, n)), empty1, np.zeros((0, n)),
                empty1, empty1, y, empty2, empty1, empty2, empty1, empty1, empty1, 0)  # fmt: skip
    rows = np.zeros(m, dtype=np.int64)
    norms = np.zeros(m)
    q = 0
    biggest = 0.0
    for i in range(m_all):
        if activation[i] > 0.0 and (np.isfinite(lower[i]) or np.isfinite(upper[i])):
            rows[q] = i
            big = 0.0
            for j in range(n):
                big = max(big, abs(J[i, j]))
            s = 0.0
            if 1e-100 < big < 1e100:  # no overflow, no underflow that matters: no division
                for j in range(n):
                    s += J[i, j] * J[i, j]
                norms[q] = np.sqrt(s)
            elif big > 0.0:  # scaled by the largest entry first
                for j in range(n):
                    v = J[i, j] / big
                    s += v * v
                norms[q] = big * np.sqrt(s)
            biggest = max(biggest, norms[q])
            q += 1
    # --- scaled: a hard level row by row, a soft one by its largest row norm ---
    # (each row's divisor; 1 leaves a row as it is)
    for i in range(m):
        if hard:
            if not norms[i] > 0.0:
                norms[i] = 1.0
        else:
            norms[i] = biggest if biggest > 0.0 else 1.0
    for i in range(m):
        d = norms[i]
        if d != 1.0:
            if lower[rows[i]] / d == upper[rows[i]] / d:
                me += 1
        elif lower[rows[i]] == upper[rows[i]]:
            me += 1
    mi = m - me
    Je = np.zeros((me, n))
    be = np.zeros(me)
    we = np.ones(me)
    Ji = np.zeros((mi, n))
    li = np.zeros(mi)
    ui = np.zeros(mi)
    wi = np.ones(mi)
    qe = 0
    qi = 0
    for i in range(m):
        src = rows[i]
        d = norms[i]
        lo_i = lower[src]
        hi_i = upper[src]
        if d != 1.0:
            lo_i = lo_i / d
            hi_i = hi_i / d
        if lo_i == hi_i:
            for j in range(n):
                Je[qe, j] = J[src, j] / d if d != 1.0 else J[src, j]
            be[qe] = lo_i
            if weigh:
                we[qe] = activation[src]
            qe += 1
        else:
            for j in range(n):
                Ji[qi, j] = J[src, j] / d if d != 1.0 else J[src, j]
            li[qi] = lo_i
            ui[qi] = hi_i
            if weigh:
                wi[qi] = activation[src]
            qi += 1
    # rtol times ||J||_F of the scaled rows: the largest row norm is 1 (or the rows
    # are 0), so their squares neither overflow nor all underflow
    s = 0.0
    for i in range(me):
        for j in range(n):
            s += Je[i, j] * Je[i, j]
    for i in range(mi):
        for j in range(n):
            s += Ji[i, j] * Ji[i, j]
    row_tol = rtol * np.sqrt(s)
    Aw = Je @ Z  # BLAS: the dense products of a level are faster there than in loops
    bw = be - Je @ y
    if weigh:
        for i in range(me):
            for j in range(r):
                Aw[i, j] *= we[i]
            bw[i] *= we[i]
    # --- SVD of the (weighted) equality rows in the free subspace ------------------
    rank = 0
    Vt = empty2
    U = empty2
    sv = empty1
    if me > 0 and r > 0:
        Uf, sv, Vtf = np.linalg.svd(Aw, full_matrices=True)
        U, Vt = np.ascontiguousarray(Uf), np.ascontiguousarray(Vtf)
        for j in range(sv.shape[0]):
            if sv[j] > row_tol:
                rank += 1
    # --- closed forms ---------------------------------------------------------------
    path = PATH_QP
    y_new = y
    if mi == 0 and r > 0:
        z = np.zeros(r)  # V_rank diag(1/s) U_rank' b_w
        for k in range(rank):
            c = 0.0
            for i in range(me):
                c += U[i, k] * bw[i]
            c /= sv[k]
            for j in range(r):
                z[j] += Vt[k, j] * c
        candidate = y + Z @ z
        if _held_holds(G, hlo, hhi, nh, candidate, 0.0):
            y_new = candidate
            path = PATH_CLOSED
    elif me == 0:
        inside = True
        for i in range(mi):
            v = 0.0
            for j in range(n):
                v += Ji[i, j] * y[j]
            if not (v >= li[i] and v <= ui[i]):
                inside = False
                break
        if inside:
            path = PATH_SATISFIED
    JiZ = empty2
    if path == PATH_QP and r > 0:
        JiZ = Ji @ Z
    if path == PATH_QP and separable and mi > 0 and r > 0:
        lo_z = np.zeros(mi)
        hi_z = np.zeros(mi)
        for i in range(mi):
            jy = 0.0
            for k in range(n):
                jy += Ji[i, k] * y[k]
            lo_z[i] = li[i] - jy
            hi_z[i] = ui[i] - jy
        z, ok = separable_step(Aw, bw, JiZ, lo_z, hi_z, wi, row_tol, regularization)
        if ok:
            candidate = y + Z @ z
            if _held_holds(G, hlo, hhi, nh, candidate, 0.0):
                y_new = candidate
                path = PATH_SEPARABLE
    if path == PATH_QP and r == 0:
        path = PATH_NO_FREEDOM
    if path != PATH_QP:
        return (path, rank, row_tol, Vt, Je, be, Ji, li, ui, y_new, empty2, empty1,
                empty2, empty1, empty1, empty1, 0)  # fmt: skip
    # --- the level QP in x = [z; w_I] -------------------------------------------------
    nx = r + mi
    H = np.zeros((nx, nx))
    f = np.zeros(nx)
    for j in range(r):
        for k in range(j, r):
            v = 0.0
            for i in range(me):
                v += Aw[i, j] * Aw[i, k]
            H[j, k] = v
            H[k, j] = v
        H[j, j] += regularization
        v = 0.0
        for i in range(me):
            v += Aw[i, j] * bw[i]
        f[j] = -v
    for i in range(mi):
        H[r + i, r + i] = max(wi[i] * wi[i], 1e-12) if weigh else 1.0
    Ch, hl, hh = _held_in_subspace(G, hlo, hhi, nh, y, Z, row_tol)
    nc = Ch.shape[0]
    C = np.zeros((nc + mi, nx))
    lo_q = np.zeros(nc + mi)
    hi_q = np.zeros(nc + mi)
    x0 = np.zeros(nx)
    for i in range(nc):
        for j in range(r):
            C[i, j] = Ch[i, j]
        lo_q[i] = hl[i]
        hi_q[i] = hh[i]
    for i in range(mi):
        row = nc + i
        jy = 0.0
        for k in range(n):
            jy += Ji[i, k] * y[k]
        for j in range(r):
            C[row, j] = JiZ[i, j]
        C[row, r + i] = -1.0
        lo_q[row] = li[i] - jy
        hi_q[row] = ui[i] - jy
        x0[r + i] = jy - min(max(jy, li[i]), ui[i])  # z = 0 with the row's slack: feasible
    return (path, rank, row_tol, Vt, Je, be, Ji, li, ui, y, H, f, C, lo_q, hi_q, x0, nc)


@njit(cache=True)
def fix_level(
    Z, Vt, rank, Je, be, Ji, li, ui, y_new, exact, fix_threshold, row_tol, G, hlo, hhi, nh,
    hold_margin,
):  # fmt: skip
    """Fix a solved level at ``y_new`` for every lower level.

    Equality rows leave the free subspace by ``Vt[rank:]``; an inequality row
    whose slack exceeds the threshold (on an exact point round-off,
    ``1e-9 (1 + ||J_i||_1 ||y||_inf)``, else ``fix_threshold``) is violated
    and fixed by the null space of the violated rows in ``Z``; the others are
    appended to the held rows (buffers of sufficient capacity), their bounds
    widened by ``hold_margin``.

    Returns:
        ``(Z, nh, violation)``: the new free subspace, the number of held rows,
        and the level's violation at ``y_new``, the larger of the inequality
        slack's and the equality residual's norms (for a hard level's check).
    """
    n = y_new.shape[0]
    if rank > 0:
        Z = Z @ np.ascontiguousarray(Vt[rank:]).T
    mi = Ji.shape[0]
    slack = 0.0
    if mi > 0:
        ymax = 0.0
        for j in range(n):
            ymax = max(ymax, abs(y_new[j]))
        violated = np.zeros(mi, dtype=np.bool_)
        nv = 0
        for i in range(mi):
            jy = 0.0
            norm1 = 0.0
            for j in range(n):
                jy += Ji[i, j] * y_new[j]
                norm1 += abs(Ji[i, j])
            w = jy - min(max(jy, li[i]), ui[i])
            slack += w * w
            if exact:
                threshold = 1e-9 * (1.0 + norm1 * ymax)
            else:
                threshold = fix_threshold
            if abs(w) > threshold:
                violated[i] = True
                nv += 1
        r = Z.shape[1]
        if nv > 0 and r > 0:
            Jv = np.zeros((nv, n))
            q = 0
            for i in range(mi):
                if violated[i]:
                    Jv[q] = Ji[i]
                    q += 1
            _u, sv, Vtv = np.linalg.svd(Jv @ Z, full_matrices=True)
            rv = 0
            for j in range(sv.shape[0]):
                if sv[j] > row_tol:
                    rv += 1
            Z = Z @ np.ascontiguousarray(Vtv[rv:]).T
        for i in range(mi):
            if not violated[i]:
                G[nh] = Ji[i]
                hlo[nh] = li[i] - hold_margin
                hhi[nh] = ui[i] + hold_margin
                nh += 1
    residual = 0.0
    for i in range(Je.shape[0]):
        e = 0.0
        for j in range(n):
            e += Je[i, j] * y_new[j]
        e -= be[i]
        residual += e * e
    return np.ascontiguousarray(Z), nh, max(np.sqrt(slack), np.sqrt(residual))
