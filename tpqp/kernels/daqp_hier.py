"""The glue of the ``daqp-hier`` backend as loops: DAQP's rows and the check of its answer.

Compiled by numba (``cache=True``); importing this module imports numba, so
the backend imports it on first use only, never at ``import tpqp``. The
numpy reference of every function, vectorized, is in
:mod:`tpqp.backends.daqp_hier_` (``kernel="numpy"``), and the tests
cross-check the two.

:func:`prepare` builds the rows DAQP's hierarchy is called with from the
stacked levels (hard levels first): rows imposing nothing and zero rows
dropped, each soft level scaled by its largest row norm, each hard row by its
own norm, and the pairs of rows parallel to a higher equality row.

:func:`check` tests DAQP's answer against what the hierarchy requires, level
by level (see :func:`check`).
"""

from __future__ import annotations

import numpy as np
from numba import njit

#: a row parallel to another: ``|a_i^T a_j| >= (1 - PARALLEL) ||a_i|| ||a_j||``
PARALLEL = 1e-9


@njit(cache=True)
def row_norm(J: np.ndarray, i: int) -> float:
    """Norm of row ``i`` of ``J`` without overflow.

    Where the plain sum of squares could have over- or underflowed, the row is
    divided by its largest magnitude first.
    """
    n = J.shape[1]
    s = 0.0
    for j in range(n):
        s += J[i, j] * J[i, j]
    if 1e-290 < s < 1e290:
        return np.sqrt(s)
    big = 0.0
    for j in range(n):
        a = abs(J[i, j])
        if a > big:
            big = a
    if big == 0.0:
        return 0.0
    s = 0.0
    for j in range(n):
        t = J[i, j] / big
        s += t * t
    return big * np.sqrt(s)


@njit(cache=True)
def prepare(J, lower, upper, activation, sizes, hard, rtol):
    """DAQP's rows of the stacked levels ``J`` (member levels in DAQP's order, hard ones first).

    Args:
        J: the member levels' rows stacked, shape (m, n).
        lower: their lower bounds, shape (m,).
        upper: their upper bounds, shape (m,).
        activation: their activations, shape (m,).
        sizes: rows of each member level, int array.
        hard: whether each member level is hard (all hard levels come first).
        rtol: a soft row of norm at most ``rtol`` times its level's largest is a zero row.

    Returns:
        ``(A, lo, hi, unit_lo, unit_hi, unit, row_level, kept, zero, hard_rows, hard_norm,
        breaks, pairs)``: the scaled rows and bounds, the rows normalized and their bounds,
        each kept row's DAQP level (0 for the hard rows), the stacked indices of the kept and
        of the zero rows, the stacked indices of the active hard rows and their norms, the
        cumulative end row of every DAQP level, and the pairs ``(i, j)`` (kept-row indices)
        of parallel rows where ``i`` is an equality row of a higher DAQP level than ``j``.
    """
    m, n = J.shape
    levels = sizes.shape[0]
    hard_count = 0
    for k in range(levels):
        if hard[k]:
            hard_count += 1
    nlev = 1 + levels - hard_count
    norms = np.empty(m)
    for i in range(m):
        norms[i] = row_norm(J, i)
    rows = np.empty(m, dtype=np.bool_)
    for i in range(m):
        rows[i] = activation[i] > 0.0 and (np.isfinite(lower[i]) or np.isfinite(upper[i]))
    scale = np.empty(m)
    keep = np.zeros(m, dtype=np.bool_)
    zero_row = np.zeros(m, dtype=np.bool_)
    daqp_level = np.empty(m, dtype=np.int64)
    start = 0
    for k in range(levels):
        end = start + sizes[k]
        lv = 0 if hard[k] else 1 + k - hard_count
        top = 0.0
        for i in range(start, end):
            if rows[i] and norms[i] > top:
                top = norms[i]
        for i in range(start, end):
            daqp_level[i] = lv
            if hard[k]:
                zero_row[i] = rows[i] and norms[i] == 0.0
                scale[i] = norms[i] if norms[i] > 0.0 else 1.0
            else:
                zero_row[i] = rows[i] and norms[i] <= rtol * top
                scale[i] = top if top > 0.0 else 1.0
            keep[i] = rows[i] and not zero_row[i]
        start = end
    count = 0
    for i in range(m):
        if keep[i]:
            count += 1
    kept = np.empty(count, dtype=np.int64)
    c = 0
    for i in range(m):
        if keep[i]:
            kept[c] = i
            c += 1
    zeros = np.empty(m - count, dtype=np.int64)
    z = 0
    for i in range(m):
        if zero_row[i]:
            zeros[z] = i
            z += 1
    zeros = zeros[:z]
    A = np.empty((count, n))
    unit = np.empty((count, n))
    lo = np.empty(count)
    hi = np.empty(count)
    unit_lo = np.empty(count)
    unit_hi = np.empty(count)
    row_level = np.empty(count, dtype=np.int64)
    breaks = np.zeros(nlev, dtype=np.int64)
    for c in range(count):
        i = kept[c]
        d = scale[i]
        r = norms[i]
        for j in range(n):
            A[c, j] = J[i, j] / d
            unit[c, j] = J[i, j] / r
        lo[c] = lower[i] / d
        hi[c] = upper[i] / d
        unit_lo[c] = lower[i] / r
        unit_hi[c] = upper[i] / r
        row_level[c] = daqp_level[i]
        breaks[daqp_level[i]] += 1
    for k in range(1, nlev):
        breaks[k] += breaks[k - 1]
    hard_total = 0
    for i in range(m):
        if activation[i] > 0.0 and daqp_level[i] == 0:
            hard_total += 1
    hard_rows = np.empty(hard_total, dtype=np.int64)
    hard_norm = np.empty(hard_total)
    h = 0
    for i in range(m):
        if activation[i] > 0.0 and daqp_level[i] == 0:
            hard_rows[h] = i
            hard_norm[h] = norms[i] if norms[i] > 0.0 else 1.0
            h += 1
    pairs = parallel_pairs(unit, lo, hi, row_level)
    return (
        A,
        lo,
        hi,
        unit_lo,
        unit_hi,
        unit,
        row_level,
        kept,
        zeros,
        hard_rows,
        hard_norm,
        breaks,
        pairs,
    )


@njit(cache=True)
def parallel_pairs(unit, lo, hi, row_level):
    """Pairs ``(i, j)`` of parallel unit rows, ``i`` an equality row of a level above ``j``'s."""
    count, n = unit.shape
    out = np.empty((0, 2), dtype=np.int64)
    if count < 2:
        return out
    last = 0
    for c in range(count):
        if row_level[c] > last:
            last = row_level[c]
    found = []
    for i in range(count):
        if lo[i] != hi[i] or row_level[i] >= last:
            continue
        for j in range(count):
            if row_level[i] < row_level[j]:
                s = 0.0
                for t in range(n):
                    s += unit[i, t] * unit[j, t]
                if abs(s) >= 1.0 - PARALLEL:
                    found.append((i, j))
    if len(found) == 0:
        return out
    out = np.empty((len(found), 2), dtype=np.int64)
    for p in range(len(found)):
        out[p, 0] = found[p][0]
        out[p, 1] = found[p][1]
    return out


@njit(cache=True)
def hard_violation(J, lower, upper, hard_rows, hard_norm, member_of_row, x, tol):
    """``(member level, worst violation)`` of the first hard level violated beyond ``tol``.

    Each hard row is measured in its own units (violation over its norm); a zero
    row is violated when its bounds exclude 0. ``(-1, 0.0)`` when none is.
    """
    n = J.shape[1]
    first = -1
    for h in range(hard_rows.shape[0]):
        i = hard_rows[h]
        s = 0.0
        for j in range(n):
            s += J[i, j] * x[j]
        s /= hard_norm[h]
        v = max(s - upper[i] / hard_norm[h], 0.0) + max(lower[i] / hard_norm[h] - s, 0.0)
        if v > tol and (first < 0 or member_of_row[i] < first):
            first = member_of_row[i]
    if first < 0:
        return -1, 0.0
    worst = 0.0
    for h in range(hard_rows.shape[0]):
        i = hard_rows[h]
        if member_of_row[i] != first:
            continue
        s = 0.0
        for j in range(n):
            s += J[i, j] * x[j]
        s /= hard_norm[h]
        v = max(s - upper[i] / hard_norm[h], 0.0) + max(lower[i] / hard_norm[h] - s, 0.0)
        worst = max(worst, v)
    return first, worst


@njit(cache=True)
def nnls(M, b, maxiter):
    """``min ||M c - b||`` over ``c >= 0`` (Lawson and Hanson's active-set method).

    The least-squares problem of each passive set is solved on the Gram matrix
    ``M^T M`` (at most ``n`` columns in the passive set, independent ones:
    a column enters only while the residual has a component along it).

    Returns:
        ``(c, residual norm)``.
    """
    n, p = M.shape
    G = M.T @ M
    Mb = M.T @ b
    c = np.zeros(p)
    passive = np.zeros(p, dtype=np.bool_)
    scale = 1.0
    for j in range(p):
        scale = max(scale, G[j, j])
    bn = 0.0
    for t in range(n):
        bn = max(bn, abs(b[t]))
    eps = 1e-13 * scale * max(bn, 1e-300)
    it = 0
    while it < maxiter:
        w = Mb - G @ c
        best, j_best = eps, -1
        for j in range(p):
            if not passive[j] and w[j] > best:
                best, j_best = w[j], j
        if j_best < 0:
            break
        passive[j_best] = True
        while it < maxiter:
            it += 1
            idx = np.flatnonzero(passive)
            k = idx.shape[0]
            Gp = np.empty((k, k))
            bp = np.empty(k)
            for a in range(k):
                bp[a] = Mb[idx[a]]
                for e in range(k):
                    Gp[a, e] = G[idx[a], idx[e]]
            z_p = np.linalg.lstsq(Gp, bp)[0]
            ok = True
            for q in range(k):
                if z_p[q] <= 0.0:
                    ok = False
            if ok:
                for q in range(k):
                    c[idx[q]] = z_p[q]
                break
            alpha = 1.0
            for q in range(k):
                if z_p[q] <= 0.0:
                    cq = c[idx[q]]
                    a = cq / (cq - z_p[q]) if cq - z_p[q] > 0.0 else 0.0
                    if a < alpha:
                        alpha = a
            for q in range(k):
                j = idx[q]
                c[j] += alpha * (z_p[q] - c[j])
                if c[j] <= 1e-15 * max(1.0, abs(z_p[q])):
                    c[j] = 0.0
                    passive[j] = False
    r = b - M @ c
    return c, np.sqrt(r @ r)


@njit(cache=True)
def _classify(B, lo, hi, x, tol):
    """Each row's value and signed violation, and whether it is fixed, at its upper or lower bound.

    A row violated by more than ``tol`` is *fixed* (its value is the same at every
    optimal point of its level); a row within ``tol (1 + |bound|)`` of a bound is at it.
    """
    m = B.shape[0]
    r = B @ x
    v = np.empty(m)
    fixed = np.zeros(m, dtype=np.bool_)
    up = np.zeros(m, dtype=np.bool_)
    low = np.zeros(m, dtype=np.bool_)
    for i in range(m):
        v[i] = max(r[i] - hi[i], 0.0) - max(lo[i] - r[i], 0.0)
        if abs(v[i]) > tol:
            fixed[i] = True
        else:
            up[i] = r[i] >= hi[i] - tol * (1.0 + abs(hi[i]))
            low[i] = r[i] <= lo[i] + tol * (1.0 + abs(lo[i]))
    return r, v, fixed, up, low


@njit(cache=True)
def _columns(B, above, fixed, up, low):
    """The constraint normals the higher rows offer, each one's row and sign.

    A fixed or two-sided row's multiplier has either sign: two columns,
    ``+a`` (sign 1) and ``-a`` (sign -1); a row at its upper bound gives
    ``+a``, at its lower bound ``-a``.
    """
    m, n = B.shape
    count = 0
    for i in range(m):
        if above[i]:
            if fixed[i] or (up[i] and low[i]):
                count += 2
            elif up[i] or low[i]:
                count += 1
    M = np.empty((n, count))
    row = np.empty(count, dtype=np.int64)
    sign = np.empty(count)
    c = 0
    for i in range(m):
        if not above[i]:
            continue
        both = fixed[i] or (up[i] and low[i])
        for s in (1.0, -1.0):
            if both or (s > 0.0 and up[i]) or (s < 0.0 and low[i]):
                for t in range(n):
                    M[t, c] = s * B[i, t]
                row[c] = i
                sign[c] = s
                c += 1
    return M, row, sign


@njit(cache=True)
def _gap(M, row, sign, fixed, r, lo, hi, c, x, nx):
    """``2 (1/2 ||x||^2 - q(c)) / ||x||``, ``q(c)`` the Lagrangian bound of multipliers ``c``."""
    w = M @ c
    # support function of each row's admissible values at its multiplier: the
    # row's value if fixed, else its bound on the column's side
    sigma = 0.0
    for q in range(c.shape[0]):
        i = row[q]
        if c[q] == 0.0:
            continue
        if fixed[i]:
            sigma += c[q] * sign[q] * r[i]
        elif sign[q] > 0.0:
            sigma += c[q] * hi[i]
        else:
            sigma -= c[q] * lo[i]
    q_bound = -0.5 * (w @ w) - sigma
    return 2.0 * max(0.5 * (x @ x) - q_bound, 0.0) / nx


@njit(cache=True)
def check(B, lo, hi, row_level, nlev, x, min_norm, tight, wide, tol):
    """The first DAQP level at which ``x`` is not optimal, and by how much.

    Level ``k`` (objective ``1/2 ||v_k||^2``, ``v_k`` the signed violations of
    its rows) is optimal over the optimal set of the levels above when its
    gradient ``g = B_k^T v_k`` is minus a combination of the higher rows'
    normals: any sign for a row that is fixed (violated: its value is the same
    over the higher optimal set) or two-sided, a non-negative one for a row at
    its upper bound, non-positive at its lower bound. The residual of that
    non-negative least-squares problem over ``max(1, ||v_k||)`` must be at
    most ``tol``, with the rows at a bound found within ``tight``, or else
    within ``wide``. With ``min_norm``, last, ``||x||`` must be the least over
    the whole hierarchy's optimal set: the multipliers of the same problem for
    the gradient ``x`` give a Lagrangian lower bound ``q`` on ``1/2 ||x*||^2``,
    and ``2 (1/2 ||x||^2 - q) / ||x|| >= ||x|| - ||x*||`` must be at most
    ``tol`` (the rows at a bound found within ``wide``).

    Returns:
        ``(level, value)``: the first failing DAQP level (``nlev`` for the minimum
        norm) and its measure, or ``(-1, worst measure)``.
    """
    worst = 0.0
    m = B.shape[0]
    for k in range(1, nlev):
        value = 0.0
        for attempt in range(2):
            r, v, fixed, up, low = _classify(B, lo, hi, x, tight if attempt == 0 else wide)
            g = np.zeros(B.shape[1])
            vn = 0.0
            for i in range(m):
                if row_level[i] == k:
                    g += v[i] * B[i]
                    vn += v[i] * v[i]
            gn = np.sqrt(g @ g)
            if gn <= tol * max(1.0, np.sqrt(vn)):
                value = gn / max(1.0, np.sqrt(vn))
                break
            M, row, sign = _columns(B, row_level < k, fixed, up, low)
            norm = max(1.0, np.sqrt(vn))
            if M.shape[1] == 0:
                value = gn / norm
                continue
            value = nnls(M, -g, 50 * M.shape[1] + 50)[1] / norm
            if value <= tol:
                break
        if value > tol:
            return k, value
        worst = max(worst, value)
    if min_norm:
        nx = np.sqrt(x @ x)
        if nx == 0.0:
            return -1, worst
        r, v, fixed, up, low = _classify(B, lo, hi, x, wide)
        M, row, sign = _columns(B, row_level < nlev, fixed, up, low)
        if M.shape[1] == 0:
            gap = nx
        else:
            c = nnls(M, -x, 50 * M.shape[1] + 50)[0]
            gap = _gap(M, row, sign, fixed, r, lo, hi, c, x, nx)
        if gap > tol:
            return nlev, gap
        worst = max(worst, gap)
    return -1, worst
