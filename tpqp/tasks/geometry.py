"""Rotation vectors and angles between unit vectors, with their derivatives.

Pure NumPy (no Pinocchio), used by the tasks. Notation: a
rotation vector is ``rho = n theta``.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

__all__ = ["skew", "cross", "log3", "rotation_vector_rate_matrix", "angle_between"]

_NEAR_PI = 3.0  # [rad] above this, log3 reads the axis from the symmetric part
_NEXT = np.array([1, 2, 0])  # i + 1 (mod 3)
_AFTER = np.array([2, 0, 1])  # i + 2 (mod 3)


def skew(v: NDArray[np.float64]) -> NDArray[np.float64]:
    """``[v x]``, the matrix with ``[v x] u = v x u``; shape (3, 3)."""
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def cross(a: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.float64]:
    """Cross product along the last axis, broadcasting (faster than ``np.cross``)."""
    if a.ndim == 1 and b.ndim == 1:  # two 3-vectors: in Python floats, one array built
        a0, a1, a2 = a.tolist()
        b0, b1, b2 = b.tolist()
        return np.array((a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0))
    # a_(i+1) b_(i+2) - a_(i+2) b_(i+1), index i cyclic: four gathers, three products
    return a.take(_NEXT, axis=-1) * b.take(_AFTER, axis=-1) - a.take(_AFTER, axis=-1) * b.take(
        _NEXT, axis=-1
    )


def log3(R: NDArray[np.float64]) -> NDArray[np.float64]:
    """Rotation vector ``rho = n theta`` of a rotation matrix, ``theta`` in [0, pi].

    ``R = exp([rho x])``. Accurate near ``theta = 0`` and near ``pi`` (where
    the axis is read from the symmetric part of ``R``; at exactly ``pi`` the
    sign of ``n`` is arbitrary and ``rho`` is discontinuous there).

    Args:
        R: rotation matrix, shape (3, 3).

    Returns:
        Rotation vector [rad], shape (3,).
    """
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = R.tolist()
    cos_theta = 0.5 * (r00 + r11 + r22 - 1.0)
    w0, w1, w2 = 0.5 * (r21 - r12), 0.5 * (r02 - r20), 0.5 * (r10 - r01)  # n sin(theta)
    sin_theta = math.sqrt(w0 * w0 + w1 * w1 + w2 * w2)
    theta = math.atan2(sin_theta, cos_theta)
    w = np.array((w0, w1, w2))
    if theta < _NEAR_PI:
        # w theta / sin(theta); at theta = 0, w = 0 (theta / sin(theta) -> 1)
        return w * (theta / sin_theta) if sin_theta > 0.0 else w
    B = 0.5 * (R + R.T) - cos_theta * np.eye(3)  # (1 - cos) n n^T
    i = int(np.argmax(np.diag(B)))
    n = B[:, i] / math.sqrt(B[i, i] * (1.0 - cos_theta))
    if n @ w < 0.0:
        n = -n
    return n * theta


def rotation_vector_rate_matrix(rho: NDArray[np.float64]) -> NDArray[np.float64]:
    """The matrix ``L`` with ``D rho = L w`` (notes, "Derivative of rotation vector").

    For ``rho = log(R)`` with ``Rdot = [w x] R`` (``w`` the angular velocity
    of the moving frame with respect to the fixed one, world axes):

    .. math::

        L = n n^T + N(\\theta), \\quad
        N(\\theta) = \\frac{\\theta}{2}
        \\left[\\cot\\frac{\\theta}{2} I - [n \\times]\\right] (I - n n^T)

    which equals ``I - [rho x]/2 + beta [rho x]^2`` with
    ``beta = (1 - (theta/2) cot(theta/2)) / theta^2`` (the inverse of the
    left Jacobian of SO(3)). ``n n^T`` changes ``|rho|``, ``N`` rotates it.

    Args:
        rho: rotation vector [rad], shape (3,), ``|rho| < 2 pi``.

    Returns:
        Shape (3, 3).
    """
    x, y, z = rho.tolist()
    theta2 = x * x + y * y + z * z
    theta = math.sqrt(theta2)
    if theta < 1e-2:
        beta = 1.0 / 12.0 + theta2 / 720.0 + theta2 * theta2 / 30240.0
    else:
        half = 0.5 * theta
        beta = (1.0 - half / math.tan(half)) / theta2
    # [rho x]^2 = rho rho^T - theta^2 I, written out entry by entry
    d = 1.0 - beta * theta2
    bx, by, bz = beta * x, beta * y, beta * z
    hx, hy, hz = 0.5 * x, 0.5 * y, 0.5 * z
    return np.array(
        (
            (d + bx * x, hz + bx * y, -hy + bx * z),
            (-hz + by * x, d + by * y, hx + by * z),
            (hy + bz * x, -hx + bz * y, d + bz * z),
        )
    )


def angle_between(
    u: NDArray[np.float64],
    U: NDArray[np.float64],
    e: NDArray[np.float64],
    E: NDArray[np.float64] | None = None,
) -> tuple[float, NDArray[np.float64]]:
    """Angle between two unit vectors and its Jacobian.

    ``theta = |rho(u, e)|`` with ``u x e = n sin(theta)``, ``u . e =
    cos(theta)``. With ``udot = U ydot`` and ``edot = E ydot``:

    .. math::

        \\dot\\theta = -\\frac{\\dot u \\cdot e + u \\cdot \\dot e}{\\sin\\theta}
                     = -(t_u^T U + t_e^T E)\\, \\dot y

    with ``t_u = (e - cos(theta) u) / sin(theta)`` (unit, orthogonal to ``u``
    towards ``e``) and ``t_e`` symmetric. ``theta`` is not differentiable at 0
    (it is a norm) nor at ``pi``: at ``theta < 1e-9`` the Jacobian returned is
    zero (the minimum), at ``pi - theta < 1e-9`` it is the derivative along an
    arbitrary direction orthogonal to ``u``.

    Only the parts of ``U`` orthogonal to ``u`` (and of ``E`` orthogonal to
    ``e``) matter, since ``t_u . u = 0`` and ``t_e . e = 0``: a caller may
    pass the rate Jacobian of an unnormalized vector divided by its norm.

    Args:
        u: unit vector, shape (3,).
        U: its rate Jacobian, shape (3, n) (up to a component along ``u``).
        e: unit vector, shape (3,).
        E: its rate Jacobian, shape (3, n) (up to a component along ``e``),
            or None if ``e`` is constant.

    Returns:
        ``(theta, J)``: angle [rad] in [0, pi] and Jacobian, shape (1, n).
    """
    n_sin = cross(u, e)
    sin_theta = math.sqrt(float(n_sin @ n_sin))
    cos_theta = float(u @ e)
    theta = math.atan2(sin_theta, cos_theta)
    if theta < 1e-9:
        return theta, np.zeros((1, U.shape[1]))
    if math.pi - theta < 1e-9:
        helper = np.eye(3)[int(np.argmin(np.abs(u)))]
        t_u = cross(cross(u, helper), u)
        t_u /= np.linalg.norm(t_u)
        t_e = t_u
    else:
        t_u = (e - cos_theta * u) / sin_theta
        t_e = (u - cos_theta * e) / sin_theta
    J = -(t_u @ U)
    if E is not None:
        J = J - t_e @ E
    return theta, J.reshape(1, -1)
