"""Cross products and angles between unit vectors, with their derivatives; SO(3) from Pinocchio.

The tasks take the SO(3) maps from Pinocchio (``pin.log3``, ``pin.Jlog3``,
``pin.skew``), through :func:`so3`, which imports it on first use: a task
only evaluates against a robot, and a robot needs Pinocchio anyway, while
``import tpqp.tasks`` stays free of it. Pinocchio has no cross product nor
an angle between vectors with its Jacobian; those two are here, in NumPy.
"""

from __future__ import annotations

import importlib
import math
from types import ModuleType

import numpy as np
from numpy.typing import NDArray

__all__ = ["so3", "rotation_error", "cross", "angle_between"]

_PINOCCHIO: ModuleType | None = None


def so3() -> ModuleType:
    """The ``pinocchio`` module, imported on the first call.

    Raises:
        tpqp.robots.MissingDependency: Pinocchio is not installed (the
            message names the ``robot`` extra).
    """
    global _PINOCCHIO
    if _PINOCCHIO is None:
        from .. import robots  # noqa: F401 - first: without Pinocchio, MissingDependency

        _PINOCCHIO = importlib.import_module("pinocchio")
    return _PINOCCHIO


_NEXT = np.array([1, 2, 0])  # i + 1 (mod 3)
_AFTER = np.array([2, 0, 1])  # i + 2 (mod 3)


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


def angle_between(
    u: NDArray[np.float64],
    U: NDArray[np.float64],
    e: NDArray[np.float64],
    E: NDArray[np.float64] | None = None,
) -> tuple[float, NDArray[np.float64]]:
    r"""Angle between two unit vectors and its Jacobian.

    ``theta = |rho(u, e)|`` with ``u x e = n sin(theta)``, ``u . e =
    cos(theta)``. With ``udot = U ydot`` and ``edot = E ydot``:

    .. math::

        \dot\theta = -\frac{\dot u \cdot e + u \cdot \dot e}{\sin\theta}
                     = -(t_u^T U + t_e^T E)\, \dot y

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


def rotation_error(
    R: NDArray[np.float64], goal: NDArray[np.float64], J_w: NDArray[np.float64], exact: bool
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``rho = log(R goal^T)`` and its Jacobian ``L(rho) J_w`` (``J_w`` if not ``exact``).

    ``L(rho) = pin.Jlog3(R goal^T)^T``: Pinocchio's ``Jlog3`` maps a rate in
    the local (right) tangent space, and ``d(R goal^T) = [w x] R goal^T`` is a
    left one, so the rate matrix of a world-axes ``w`` is its transpose (the
    inverse of the left Jacobian of SO(3)).
    """
    pin = so3()
    # ndarray.dot, not @: the same BLAS product at a third of the cost on 3 x 3 operands
    error = R.dot(goal.T)
    rho = pin.log3(error)
    if exact:
        return rho, pin.Jlog3(error).T.dot(J_w)
    return rho, J_w
