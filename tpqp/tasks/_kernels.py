"""Compiled kernels of the tasks' hot path (numba).

Each kernel has its numpy reference in the task that calls it (selected
with the task's ``kernel="numpy"``) and the tests cross-check the two. This
module imports numba: a task imports it on its first evaluation with
``kernel="numba"``, never at ``import tpqp`` or ``import tpqp.tasks``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = [
    "horizontal_attitude",
    "manipulability_gradient",
    "pointing",
    "rows_valid",
    "stack_rows",
]


@njit(cache=True)
def rows_valid(J: np.ndarray, V: np.ndarray) -> bool:
    """The value test of stacked level rows in one pass (``tpqp.level._values_ok``'s rules).

    True means valid: ``J`` and ``xdot = V[0]`` finite (their sum is: NaN and
    infinities propagate through it), every activation ``V[1]`` in [0, 1],
    and ``upper - lower >= 0`` row by row (``V[3] - V[2]``: False, or NaN,
    exactly when ``lower > upper``, ``lower = +inf`` or ``upper = -inf``).
    False may be a false alarm (a sum of finite entries that overflows):
    the caller then runs the full validation, which names the field.

    Args:
        J: stacked Jacobians, shape (M, n).
        V: ``(xdot, activation, lower, upper)`` of the same rows, shape (4, M).
    """
    M, n = J.shape
    total = 0.0
    for i in range(M):
        for j in range(n):
            total += J[i, j]
    for i in range(M):
        total += V[0, i]
        a = V[1, i]
        if not (a >= 0.0 and a <= 1.0):
            return False
        if not (V[3, i] - V[2, i] >= 0.0):
            return False
    return math.isfinite(total)


@njit(cache=True)
def manipulability_gradient(
    J6: np.ndarray, joints: int, first: int, last: int, gradient: np.ndarray
) -> float:
    """``mu = prod(svd(J6[first:last, :joints]))`` and its gradient over the arm joints.

    The formulas of ``ManipulabilityTask._evaluate_numpy``: ``G = dmu/dJr =
    U diag(prod_{i != k} s_i) V^T`` (zero outside rows ``first:last``), from
    a Householder QR of the rows' arm Jacobian ``Jr`` where it is well
    conditioned (:func:`_product_gradient_qr`: the same ``mu`` and ``G`` to
    round-off, a fraction of an SVD's cost), else from its SVD
    (:func:`_product_gradient_svd`); then ``dmu/dq_j = w_j . sum_{i >= j}
    (v_i x Gv_i + w_i x Gw_i) + v_j . sum_{i < j} (Gv_i x w_i)``, each sum
    accumulated in one pass over the joints.

    Args:
        J6: frame Jacobian, rows ``[v; w]``, shape (6, >= joints); the arm
            joints are its first ``joints`` columns.
        joints: number of arm joints ``l``.
        first: the first row of ``J6`` whose manipulability it is.
        last: one past its last row (``rows = first:last``).
        gradient: output, shape (>= joints,): ``dmu/dq`` written in ``[:joints]``.

    Returns:
        ``mu``.
    """
    l = joints  # noqa: E741 - the arm's joint count, as in the formulas
    r = last - first
    Jr = np.empty((r, l))  # contiguous, for LAPACK
    for i in range(r):
        for j in range(l):
            Jr[i, j] = J6[first + i, j]
    G = np.zeros((6, l))
    mu = _product_gradient_qr(Jr, G[first:last])
    if mu < 0.0:  # (near-)singular or ill-conditioned: the SVD formulas
        mu = _product_gradient_svd(Jr, G[first:last])
    a0 = a1 = a2 = 0.0  # sum over i >= j of v_i x Gv_i + w_i x Gw_i
    for j in range(l - 1, -1, -1):
        v0, v1, v2 = J6[0, j], J6[1, j], J6[2, j]
        w0, w1, w2 = J6[3, j], J6[4, j], J6[5, j]
        g0, g1, g2 = G[0, j], G[1, j], G[2, j]
        h0, h1, h2 = G[3, j], G[4, j], G[5, j]
        a0 += (v1 * g2 - v2 * g1) + (w1 * h2 - w2 * h1)
        a1 += (v2 * g0 - v0 * g2) + (w2 * h0 - w0 * h2)
        a2 += (v0 * g1 - v1 * g0) + (w0 * h1 - w1 * h0)
        gradient[j] = w0 * a0 + w1 * a1 + w2 * a2
    b0 = b1 = b2 = 0.0  # sum over i < j of Gv_i x w_i
    for j in range(l):
        gradient[j] += J6[0, j] * b0 + J6[1, j] * b1 + J6[2, j] * b2
        g0, g1, g2 = G[0, j], G[1, j], G[2, j]
        w0, w1, w2 = J6[3, j], J6[4, j], J6[5, j]
        b0 += g1 * w2 - g2 * w1
        b1 += g2 * w0 - g0 * w2
        b2 += g0 * w1 - g1 * w0
    return mu


#: the largest ``||R||_F ||R^-1||_F`` (a bound on the condition number of the Jacobian)
#: for which :func:`_product_gradient_qr` answers: its round-off then stays near 1e-13
#: (relative) of the SVD formulas
QR_CONDITION_LIMIT = 1e5


@njit(cache=True)
def _product_gradient_svd(Jr: np.ndarray, G: np.ndarray) -> float:
    """``mu = prod(s)`` of ``Jr = U S V^T`` and ``G = dmu/dJr = U diag(prod_{i != k} s_i) V^T``.

    ``ManipulabilityTask._evaluate_numpy``'s formulas, singular states included
    (there the products of the other singular values, without division).

    Args:
        Jr: the rows' arm Jacobian, shape (r, l), C-contiguous.
        G: output, shape (r, l).
    """
    r, l = Jr.shape  # noqa: E741
    U, s, Vt = np.linalg.svd(Jr, full_matrices=False)
    k = s.shape[0]
    mu = 1.0
    for i in range(k):
        mu *= s[i]
    others = np.empty(k)  # coefficient of each singular value in d(prod s)
    if s[k - 1] > 1e-9 * s[0]:
        for i in range(k):
            others[i] = mu / s[i]
    else:  # (near-)singular: the products of the others, no division
        prefix = 1.0
        for i in range(k):
            others[i] = prefix
            prefix *= s[i]
        suffix = 1.0
        for i in range(k - 1, -1, -1):
            others[i] *= suffix
            suffix *= s[i]
    for a in range(r):
        for b in range(l):
            total = 0.0
            for i in range(k):
                total += U[a, i] * others[i] * Vt[i, b]
            G[a, b] = total
    return mu


@njit(cache=True)
def _product_gradient_qr(Jr: np.ndarray, G: np.ndarray) -> float:
    """:func:`_product_gradient_svd` from a Householder QR, or -1 where it is ill-conditioned.

    With ``M = Jr^T`` (``r <= l``) or ``M = Jr`` (``r > l``), shape (p, k),
    ``p >= k``, and its thin QR ``M = Q R``: the product of the singular
    values is ``mu = |prod_i R_ii|`` (``sqrt(det(Jr Jr^T))``, or of
    ``Jr^T Jr``), and for a full-rank ``Jr`` the SVD's ``G = mu (Jr^+)^T``,
    i.e. ``mu R^{-1} Q^T`` (``r <= l``) or ``mu Q R^{-T}`` (``r > l``). The
    QR works on ``Jr`` itself, not on ``Jr Jr^T``: its round-off grows with
    the condition number of ``Jr``, as the SVD's, not with its square.

    Returns:
        ``mu`` (``G`` written), or -1 (``G`` not written) when
        ``||R||_F ||R^{-1}||_F`` (at least the condition number of ``Jr``) is
        above :data:`QR_CONDITION_LIMIT` or not finite: near a singularity
        the SVD answers.
    """
    r, l = Jr.shape  # noqa: E741
    wide = r <= l
    p, k = (l, r) if wide else (r, l)
    A = np.empty((p, k))  # M, reduced to R in place (its upper triangle)
    for i in range(p):
        for j in range(k):
            A[i, j] = Jr[j, i] if wide else Jr[i, j]
    V = np.zeros((p, k))  # the Householder vectors, column j from row j
    beta = np.zeros(k)
    for j in range(k):
        norm = 0.0
        for i in range(j, p):
            norm += A[i, j] * A[i, j]
        norm = math.sqrt(norm)
        if norm == 0.0:
            return -1.0
        alpha = -norm if A[j, j] >= 0.0 else norm
        size = 0.0
        for i in range(j, p):
            V[i, j] = A[i, j]
        V[j, j] -= alpha
        for i in range(j, p):
            size += V[i, j] * V[i, j]
        beta[j] = 2.0 / size
        A[j, j] = alpha
        for i in range(j + 1, p):
            A[i, j] = 0.0
        for c in range(j + 1, k):
            dot = 0.0
            for i in range(j, p):
                dot += V[i, j] * A[i, c]
            dot *= beta[j]
            for i in range(j, p):
                A[i, c] -= dot * V[i, j]
    # R^{-1} (upper triangular), and the Frobenius norms of R and R^{-1}
    Ri = np.zeros((k, k))
    r_size = ri_size = 0.0
    for j in range(k):
        Ri[j, j] = 1.0 / A[j, j]
        for i in range(j - 1, -1, -1):
            total = 0.0
            for c in range(i + 1, j + 1):
                total += A[i, c] * Ri[c, j]
            Ri[i, j] = -total / A[i, i]
        for i in range(j + 1):
            r_size += A[i, j] * A[i, j]
            ri_size += Ri[i, j] * Ri[i, j]
    if not math.sqrt(r_size * ri_size) <= QR_CONDITION_LIMIT:  # NaN too
        return -1.0
    mu = 1.0
    for j in range(k):
        mu *= A[j, j]
    mu = abs(mu)
    # the thin Q (p, k): the reflections applied to the first k columns of the identity
    Q = np.zeros((p, k))
    for j in range(k):
        Q[j, j] = 1.0
    for j in range(k - 1, -1, -1):
        for c in range(k):
            dot = 0.0
            for i in range(j, p):
                dot += V[i, j] * Q[i, c]
            dot *= beta[j]
            for i in range(j, p):
                Q[i, c] -= dot * V[i, j]
    for a in range(r):
        for b in range(l):
            total = 0.0
            if wide:  # G = mu R^{-1} Q^T: G[a, b] = mu sum_c Ri[a, c] Q[b, c]
                for c in range(a, k):
                    total += Ri[a, c] * Q[b, c]
            else:  # G = mu Q R^{-T}: G[a, b] = mu sum_c Q[a, c] Ri[b, c]
                for c in range(b, k):
                    total += Q[a, c] * Ri[b, c]
            G[a, b] = mu * total
    return mu


#: the rules of :func:`stack_rows`, one per row
RULE_TARGET = 0  # equality: xdot = gain (x_star - x)
RULE_MINIMUM = 1  # inequality x >= x_min
RULE_MAXIMUM = 2  # inequality x <= x_max
RULE_NEARER = 3  # inequality with both thresholds: the nearer one rules
RULE_RATE = 4  # velocity: xdot = the given rate


@njit(cache=True)
def _rate_norm(V: np.ndarray, first: int, stop: int) -> float:
    """``tpqp.tasks.task._rate_norm`` of ``V[0, first:stop]``: the same operations."""
    total = 0.0
    for i in range(first, stop):
        total += V[0, i] * V[0, i]
    if total > 1e-300 and total < 1e300:
        return math.sqrt(total)
    scale = 0.0
    for i in range(first, stop):
        size = abs(V[0, i])
        if size > scale:
            scale = size
    if not (scale > 0.0 and scale < math.inf):
        return total
    total = 0.0
    for i in range(first, stop):
        ratio = V[0, i] / scale
        total += ratio * ratio
    return scale * math.sqrt(total)


@njit(cache=True)
def _saturate(V: np.ndarray, first: int, stop: int, max_rate: float) -> None:
    """Scale the rates ``V[0, first:stop]`` down to the norm ``max_rate`` if above it.

    ``Task``'s rate saturation, with the same operations (``inf``: none).
    """
    if max_rate < math.inf:
        norm = _rate_norm(V, first, stop)
        if norm > max_rate:
            scale = max_rate / norm
            for i in range(first, stop):
                V[0, i] = V[0, i] * scale


@njit(cache=True)
def stack_rows(
    J: np.ndarray,
    X: np.ndarray,
    rows: np.ndarray,
    segments: np.ndarray,
    transitions: np.ndarray,
    V: np.ndarray,
) -> bool:
    """The rows' fields of every task of a stack in one pass, then their value test.

    The operations of ``EqualityTask._objective``, ``VelocityTask._objective``
    and ``InequalityTask._scalar_rows`` (their reference), row by row, in the
    same order on the same numbers, then the transition activation: the
    same bits as ``Task.compute``. Min and max as Python's builtins
    (``min(a, b)`` is ``b if b < a else a``), so NaN goes where it goes there.

    Args:
        J: stacked Jacobians, shape (M, n) (only checked here).
        X: the tasks' values ``x``, shape (M,), followed by the targets
            ``x_star`` of the equality tasks and the rates of the velocity
            tasks (where ``segments`` says).
        rows: per row, shape (7, M): its rule (``RULE_*``), ``x_min``,
            ``x_max``, band, middle, ``x_min + band``, ``x_max - band``
            (inequality rows; ``-inf``/``+inf`` for a missing threshold).
        segments: per task, shape (T, 6): its first row, one past its last,
            1 if its rate is clamped row by row (an inequality task of one
            row) else 0, the offset of its target or rate in ``X`` (-1:
            none), its gain and its ``max_rate`` (``inf``: none).
        transitions: per task, its transition activation, shape (T,).
        V: output ``(xdot, activation, lower, upper)``, shape (4, M).

    Returns:
        :func:`rows_valid` of ``J`` and ``V``.
    """
    pi, inf = math.pi, math.inf
    for k in range(segments.shape[0]):
        first, stop = int(segments[k, 0]), int(segments[k, 1])
        clamp, target = segments[k, 2] != 0.0, int(segments[k, 3]) - first
        gain, max_rate, transition = segments[k, 4], segments[k, 5], transitions[k]
        rule = rows[0, first] if stop > first else RULE_TARGET
        if rule == RULE_TARGET or rule == RULE_RATE:
            for i in range(first, stop):
                if rule == RULE_TARGET:
                    V[0, i] = gain * (X[target + i] - X[i])
                else:
                    V[0, i] = X[target + i]
            _saturate(V, first, stop, max_rate)
            for i in range(first, stop):
                V[1, i] = 1.0 * transition
                V[2, i] = V[0, i]
                V[3, i] = V[0, i]
            continue
        for i in range(first, stop):
            value = X[i]
            rule = rows[0, i]
            if rule == RULE_MINIMUM or (rule == RULE_NEARER and value <= rows[4, i]):
                s = (value - rows[1, i]) / rows[3, i]
                x_star = rows[5, i]
            else:
                s = (rows[2, i] - value) / rows[3, i]
                x_star = rows[6, i]
            s = 0.0 if 0.0 > s else s  # min(max(s, 0.0), 1.0)
            s = 1.0 if 1.0 < s else s
            a = 0.5 + 0.5 * math.cos(pi * s)
            V[0, i] = gain * (x_star - value) if a > 0.0 else 0.0
            V[1, i] = a * transition
            if rule != RULE_MAXIMUM:
                low = gain * (rows[1, i] - value)
                V[2, i] = max_rate if max_rate < low else low
            else:
                V[2, i] = -inf
            if rule != RULE_MINIMUM:
                high = gain * (rows[2, i] - value)
                V[3, i] = -max_rate if -max_rate > high else high
            else:
                V[3, i] = inf
        if clamp:
            rate = V[0, first]
            rate = rate if rate < max_rate else max_rate  # min(max_rate, rate)
            V[0, first] = rate if rate > -max_rate else -max_rate  # max(-max_rate, rate)
        else:
            _saturate(V, first, stop, max_rate)
    return rows_valid(J, V)


#: pointing's codes for what it leaves to the numpy path (angles are >= 0)
POINTING_VERTICAL_AXIS = -1.0  # the projected axis vanishes: no heading
POINTING_TARGET_AT_ORIGIN = -2.0  # the (projected) direction to the target vanishes
POINTING_OPPOSITE = -3.0  # theta within 1e-9 of pi: no unique plane (angle_between's rule)


@njit(cache=True)
def pointing(
    R: np.ndarray,
    p: np.ndarray,
    J6: np.ndarray,
    axis: np.ndarray,
    target: np.ndarray,
    horizontal: bool,
    J: np.ndarray,
) -> float:
    """Angle between a frame axis and the direction to a target, and its Jacobian.

    The operations of ``PointingTask._evaluate_numpy`` in the same order
    but for the two products (``R axis`` and ``c J6``, summed here row by
    row, by BLAS there: round-off apart).

    Args:
        R: the frame's rotation, shape (3, 3).
        p: its origin, shape (3,).
        J6: its Jacobian ``[J_v; J_w]``, shape (6, n).
        axis: the unit pointing axis in the frame, shape (3,).
        target: the target point, world, shape (3,).
        horizontal: project the axis and the direction on the horizontal plane.
        J: output, shape (1, n): the angle's Jacobian.

    Returns:
        The angle [rad] in [0, pi] (``J`` written), or one of the negative
        ``POINTING_*`` codes (``J`` not written): the caller raises, or takes
        the numpy path.
    """
    a0 = R[0, 0] * axis[0] + R[0, 1] * axis[1] + R[0, 2] * axis[2]
    a1 = R[1, 0] * axis[0] + R[1, 1] * axis[1] + R[1, 2] * axis[2]
    a2 = R[2, 0] * axis[0] + R[2, 1] * axis[1] + R[2, 2] * axis[2]
    r0, r1, r2 = target[0] - p[0], target[1] - p[1], target[2] - p[2]
    f0, f1, f2 = a0, a1, a2  # the turning axis is the unprojected one
    if horizontal:
        a2 = 0.0
        r2 = 0.0
    a_norm = math.sqrt(a0 * a0 + a1 * a1 + a2 * a2)
    r_norm = math.sqrt(r0 * r0 + r1 * r1 + r2 * r2)
    if a_norm < 1e-9:
        return POINTING_VERTICAL_AXIS
    if r_norm < 1e-9:
        return POINTING_TARGET_AT_ORIGIN
    u0, u1, u2 = a0 / a_norm, a1 / a_norm, a2 / a_norm
    e0, e1, e2 = r0 / r_norm, r1 / r_norm, r2 / r_norm
    sin_theta = math.sqrt(
        (u1 * e2 - u2 * e1) ** 2 + (u2 * e0 - u0 * e2) ** 2 + (u0 * e1 - u1 * e0) ** 2
    )
    cos_theta = u0 * e0 + u1 * e1 + u2 * e2
    theta = math.atan2(sin_theta, cos_theta)
    n = J6.shape[1]
    if theta < 1e-9:  # the minimum of a norm: zero Jacobian
        for j in range(n):
            J[0, j] = 0.0
        return theta
    if math.pi - theta < 1e-9:
        return POINTING_OPPOSITE
    tu0 = (e0 - cos_theta * u0) / sin_theta
    tu1 = (e1 - cos_theta * u1) / sin_theta
    tu2 = (e2 - cos_theta * u2) / sin_theta
    c0 = (u0 - cos_theta * e0) / sin_theta / r_norm
    c1 = (u1 - cos_theta * e1) / sin_theta / r_norm
    c2 = (u2 - cos_theta * e2) / sin_theta / r_norm
    c3 = (tu1 * f2 - tu2 * f1) / a_norm
    c4 = (tu2 * f0 - tu0 * f2) / a_norm
    c5 = (tu0 * f1 - tu1 * f0) / a_norm
    for j in range(n):
        J[0, j] = (
            c0 * J6[0, j]
            + c1 * J6[1, j]
            + c2 * J6[2, j]
            + c3 * J6[3, j]
            + c4 * J6[4, j]
            + c5 * J6[5, j]
        )
    return theta


@njit(cache=True)
def horizontal_attitude(R: np.ndarray, J6: np.ndarray, J: np.ndarray) -> float:
    """Angle between the frame's z axis and the world's, and its Jacobian.

    The operations of ``HorizontalAttitudeTask._evaluate_numpy`` in the same
    order but for the product ``n^T J_w`` (a loop here, BLAS there).

    Args:
        R: the vehicle's rotation, shape (3, 3).
        J6: its Jacobian ``[J_v; J_w]``, shape (6, n).
        J: output, shape (1, n): the angle's Jacobian.

    Returns:
        The angle [rad] (``J`` written), or -1 within 1e-9 of 0 or pi (no
        unique axis: ``J`` not written, the caller takes the numpy path).
    """
    k0, k1, k2 = R[0, 2], R[1, 2], R[2, 2]
    sin_theta = math.sqrt(k0 * k0 + k1 * k1)
    theta = math.atan2(sin_theta, k2)
    if theta < 1e-9 or math.pi - theta < 1e-9:
        return -1.0
    n0, n1 = -k1 / sin_theta, k0 / sin_theta
    for j in range(J6.shape[1]):
        J[0, j] = n0 * J6[3, j] + n1 * J6[4, j]
    return theta
