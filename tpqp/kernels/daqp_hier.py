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

:func:`hard_violation` measures the hard rows at DAQP's answer.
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
        ``(A, lo, hi, unit_lo, unit_hi, unit, row_level, kept, zero, hard_rows,
        hard_norm, breaks, pairs, any_parallel)``: the scaled rows and bounds, the
        rows normalized and their bounds, each kept row's DAQP level (0 for the
        hard rows), the stacked indices of the kept and of the zero rows, the
        stacked indices of the active hard rows and their norms, the cumulative
        end row of every DAQP level, the pairs ``(i, j)`` (kept-row indices) of
        parallel rows where ``i`` is an equality row of a higher DAQP level than
        ``j``, and whether any two rows of different DAQP levels are parallel.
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
    pairs, any_parallel = parallel_pairs(unit, unit_lo, unit_hi, row_level)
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
        any_parallel,
    )


@njit(cache=True)
def parallel_pairs(unit, lo, hi, row_level):
    """Parallel unit rows in different levels.

    Returns:
        ``(pairs, any_parallel)``: the pairs ``(i, j)`` where ``i`` is an equality
        row of a level above ``j``'s, and whether any two rows of different
        levels are parallel (``|a_i^T a_j| >= 1 - PARALLEL``).
    """
    count = unit.shape[0]
    found = []
    any_parallel = False
    if count < 2:
        return np.empty((0, 2), dtype=np.int64), any_parallel
    rows = np.ascontiguousarray(unit)
    G = rows @ rows.T
    for i in range(count):
        for j in range(i + 1, count):
            if row_level[i] == row_level[j] or abs(G[i, j]) < 1.0 - PARALLEL:
                continue
            any_parallel = True
            if lo[i] == hi[i] and row_level[i] < row_level[j]:
                found.append((i, j))
            elif lo[j] == hi[j] and row_level[j] < row_level[i]:
                found.append((j, i))
    out = np.empty((len(found), 2), dtype=np.int64)
    for p in range(len(found)):
        out[p, 0] = found[p][0]
        out[p, 1] = found[p][1]
    return out, any_parallel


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
def prepare_into(J, lower, upper, activation, sizes, hard, rtol, rows, reals, ints):
    """:func:`prepare`, its results written into the caller's arrays.

    No array is returned: each array numba hands back to Python costs
    microseconds to box.

    Args:
        J: as :func:`prepare`.
        lower: as :func:`prepare`.
        upper: as :func:`prepare`.
        activation: as :func:`prepare`.
        sizes: as :func:`prepare`.
        hard: as :func:`prepare`.
        rtol: as :func:`prepare`.
        rows: shape (2, m, n): ``A`` and the normalized rows in ``[:, :c]``.
        reals: shape (>= 5 m): the bounds ``lo, hi, unit_lo, unit_hi`` (``c`` each),
            then the hard rows' norms.
        ints: the rows' DAQP levels (``c``), the breaks, the zero rows, the hard rows,
            then the pairs flattened, as many as fit.

    Returns:
        ``(c, levels, zero rows, hard rows, pairs, any_parallel)``; when the pairs
        did not fit in ``ints`` they are not written (call again with more room).
    """
    out = prepare(J, lower, upper, activation, sizes, hard, rtol)
    A, lo, hi, ulo, uhi, unit, row_level = out[0], out[1], out[2], out[3], out[4], out[5], out[6]
    zeros, hard_rows, hard_norm, breaks, pairs, any_parallel = (
        out[8],
        out[9],
        out[10],
        out[11],
        out[12],
        out[13],
    )
    c = A.shape[0]
    rows[0, :c] = A
    rows[1, :c] = unit
    h = hard_rows.shape[0]
    reals[:c] = lo
    reals[c : 2 * c] = hi
    reals[2 * c : 3 * c] = ulo
    reals[3 * c : 4 * c] = uhi
    reals[4 * c : 4 * c + h] = hard_norm
    nlev, z, p = breaks.shape[0], zeros.shape[0], pairs.shape[0]
    ints[:c] = row_level
    ints[c : c + nlev] = breaks
    ints[c + nlev : c + nlev + z] = zeros
    e = c + nlev + z + h
    ints[c + nlev + z : e] = hard_rows
    if e + 2 * p <= ints.shape[0]:
        ints[e : e + 2 * p] = pairs.ravel()
    return c, nlev, z, h, p, any_parallel
