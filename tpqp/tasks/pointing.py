"""Pointing tasks: camera centering and vehicle alignment towards a target.

Both keep the angle ``x = ||rho(u, e)||`` between an axis ``u`` of a frame and
the direction ``e`` from the frame origin to a fixed target below a
threshold. With ``udot = omega x u`` and
``edot = -(I - e e^T) v / r`` (``r`` the distance to the target), the
Jacobian follows from :func:`tpqp.tasks.geometry.angle_between`. With
``horizontal=True`` both vectors are first projected on the world's
horizontal plane (a heading-like angle, for a vehicle that keeps its
attitude horizontal).
"""

from __future__ import annotations

import math
from typing import Any, cast

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._util import check_flag, check_vector
from .exceptions import TaskError
from .geometry import angle_between, so3
from .robot import Robot, VehicleRobot
from .task import Category, InequalityTask
from .vehicle import _check_norm_threshold

__all__ = ["PointingTask", "CameraCenteringTask", "VehicleAlignmentTask"]

_KERNELS = ("numba", "numpy")


class PointingTask(InequalityTask):
    """Angle between a frame axis and the direction to a target, ``<= maximum``.

    Args:
        target: target point, world [m], shape (3,).
        frame: the pointing frame.
        axis: pointing axis in the frame's coordinates, shape (3,) (normalized).
        maximum: threshold [rad].
        band: activation band [rad], ``0 < band <= maximum``.
        horizontal: project axis and direction on the horizontal plane.
        kernel: ``"numba"`` (default) computes the angle and its Jacobian in
            one compiled call (:func:`tpqp.tasks._kernels.pointing`, compiled
            or loaded from numba's cache on the first evaluation), but for
            an angle within 1e-9 of pi; ``"numpy"`` in Python floats and
            numpy, the reference the tests check it against.
        **kwargs: ``gain``, ``max_rate`` [rad/s], ``category``, ``name``.

    Raises:
        TaskError: bad target or axis, ``band <= 0``, ``band > maximum``, an
            unknown ``kernel``; at evaluation, a target at the frame origin
            (or, horizontally, right above or below it, or a vertical axis).
    """

    default_category = Category.PREREQUISITE
    default_name = "pointing"

    def __init__(
        self,
        target: ArrayLike,
        *,
        frame: str | None,
        axis: ArrayLike,
        maximum: float = 0.1,
        band: float = 0.05,
        horizontal: bool = False,
        kernel: str = "numba",
        **kwargs: Any,
    ) -> None:
        super().__init__(maximum=maximum, band=band, **kwargs)
        _check_norm_threshold(self, maximum, band)
        if kernel not in _KERNELS:
            raise TaskError(
                f"{self._label()}: kernel must be one of {list(_KERNELS)}, got {kernel!r}"
            )
        self.kernel = kernel
        self._compiled: Any = None
        axis_arr = check_vector(axis, "axis", self._label(), 3, error=TaskError)
        norm = float(np.linalg.norm(axis_arr))
        if norm < 1e-12:
            raise TaskError(f"{self._label()}: axis must be non-zero")
        self.axis = axis_arr / norm
        self.frame = frame
        self.horizontal = check_flag(horizontal, "horizontal", self._label(), error=TaskError)
        self.set_target(target)

    def set_target(self, target: ArrayLike) -> None:
        """Set the target point, world [m], shape (3,)."""
        self.target = check_vector(target, "target", self._label(), 3, error=TaskError)

    def _frame_name(self, robot: Robot) -> str:
        if self.frame is None:
            raise TaskError(f"{self._label()}: no frame given")
        return self.frame

    def _bind(self, robot: Robot) -> None:
        self._fid = robot.frame_id(self._frame_name(robot))
        self._check_rows(1)

    def _evaluate(self, robot: Robot) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        if self.kernel == "numba":
            kernel = self._compiled
            if kernel is None:
                from . import _kernels  # numba: on first use only

                kernel = self._compiled = _kernels.pointing
            R, p = robot.frame_pose(self._fid)
            J6 = robot.frame_jacobian(self._fid)
            J = np.empty((1, J6.shape[1]))
            theta = kernel(R, p, J6, self.axis, self.target, self.horizontal, J)
            if theta >= 0.0:
                return np.array((theta,)), J
            # a vertical axis or a target at the origin: the numpy path raises; an angle
            # near pi: its general rule
        return self._evaluate_numpy(robot)

    def _evaluate_numpy(self, robot: Robot) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """:meth:`_evaluate` in Python floats and numpy: the reference of the compiled kernel."""
        # 3-vectors in Python floats, one (6,) @ (6, n) product for the Jacobian:
        # with A = -[a x] J_w (adot = omega x a) and V = -J_v (rdot = -v), angle_between's
        # J = -(t_u . A) / |a| - (t_e . V) / |r| = [t_e / |r|, (t_u x a) / |a|] @ J6,
        # since t_u^T [a x] = (t_u x a)^T (and, projected, t_u and t_e have no z).
        R, p = robot.frame_pose(self._fid)
        J6 = robot.frame_jacobian(self._fid)
        a0, a1, a2 = R.dot(self.axis).tolist()  # ndarray.dot: cheaper than @ on small operands
        t0, t1, t2 = self.target.tolist()
        p0, p1, p2 = p.tolist()
        r0, r1, r2 = t0 - p0, t1 - p1, t2 - p2
        full = (a0, a1, a2)  # the turning axis a is the unprojected one
        if self.horizontal:  # projection on the horizontal plane: drop the z components
            a2 = r2 = 0.0
        a_norm = math.sqrt(a0 * a0 + a1 * a1 + a2 * a2)
        r_norm = math.sqrt(r0 * r0 + r1 * r1 + r2 * r2)
        if a_norm < 1e-9:
            raise TaskError(f"{self._label()}: the pointing axis is vertical, no heading")
        if r_norm < 1e-9:
            where = "above or below" if self.horizontal else "at"
            raise TaskError(f"{self._label()}: the target is {where} the frame origin")
        u = (a0 / a_norm, a1 / a_norm, a2 / a_norm)
        e = (r0 / r_norm, r1 / r_norm, r2 / r_norm)
        sin_theta = math.sqrt(
            (u[1] * e[2] - u[2] * e[1]) ** 2
            + (u[2] * e[0] - u[0] * e[2]) ** 2
            + (u[0] * e[1] - u[1] * e[0]) ** 2
        )
        cos_theta = u[0] * e[0] + u[1] * e[1] + u[2] * e[2]
        theta = math.atan2(sin_theta, cos_theta)
        if theta < 1e-9:  # the minimum of a norm: zero Jacobian
            return np.array((theta,)), np.zeros((1, J6.shape[1]))
        if math.pi - theta < 1e-9:  # no unique plane: the general rule picks one
            U = -so3().skew(np.array(full)) @ J6[3:]
            E = -J6[:3]
            if self.horizontal:
                U[2] = 0.0
                E[2] = 0.0
            theta, J = angle_between(np.array(u), U / a_norm, np.array(e), E / r_norm)
            return np.array((theta,)), J
        t_u = [(e[i] - cos_theta * u[i]) / sin_theta for i in range(3)]
        t_e = [(u[i] - cos_theta * e[i]) / sin_theta for i in range(3)]
        f0, f1, f2 = full
        c = np.array(
            (
                t_e[0] / r_norm,
                t_e[1] / r_norm,
                t_e[2] / r_norm,
                (t_u[1] * f2 - t_u[2] * f1) / a_norm,
                (t_u[2] * f0 - t_u[0] * f2) / a_norm,
                (t_u[0] * f1 - t_u[1] * f0) / a_norm,
            )
        )
        return np.array((theta,)), c.dot(J6).reshape(1, -1)


class CameraCenteringTask(PointingTask):
    """Camera centering: the target near the optical axis, ``angle <= maximum`` [I, prerequisite].

    Args:
        target: target point, world [m], shape (3,).
        maximum: threshold [rad].
        band: activation band [rad].
        frame: camera frame (default: the robot's camera frame).
        axis: optical axis in the camera frame (default z, ROS optical frames).
        **kwargs: ``kernel`` (see :class:`PointingTask`), ``gain``,
            ``max_rate`` [rad/s], ``category``, ``name``.
    """

    default_category = Category.PREREQUISITE
    default_name = "camera centering"

    def __init__(
        self,
        target: ArrayLike,
        maximum: float = 0.1,
        band: float = 0.05,
        *,
        frame: str | None = None,
        axis: ArrayLike = (0.0, 0.0, 1.0),
        **kwargs: Any,
    ) -> None:
        super().__init__(
            target, frame=frame, axis=axis, maximum=maximum, band=band, horizontal=False, **kwargs
        )

    def _frame_name(self, robot: Robot) -> str:
        if self.frame is not None:
            return self.frame
        camera = getattr(robot, "camera_frame", None)
        if camera is None:
            raise TaskError(f"{self._label()}: robot {robot.name!r} has no camera frame")
        return camera


class VehicleAlignmentTask(PointingTask):
    """Vehicle alignment: the vehicle x axis towards the target [I, optional].

    The objective is ``angle <= maximum``, horizontal by default: the angle
    between the horizontal projections of the vehicle's x axis and of the
    direction to the target.

    Args:
        target: target point, world [m], shape (3,).
        maximum: threshold [rad].
        band: activation band [rad].
        axis: vehicle axis to align (default x, forward).
        horizontal: project on the horizontal plane (default True).
        **kwargs: ``kernel`` (see :class:`PointingTask`), ``gain``,
            ``max_rate`` [rad/s], ``category``, ``name``.
    """

    default_category = Category.OPTIONAL
    default_name = "vehicle alignment"

    def __init__(
        self,
        target: ArrayLike,
        maximum: float = 0.1,
        band: float = 0.05,
        *,
        axis: ArrayLike = (1.0, 0.0, 0.0),
        horizontal: bool = True,
        **kwargs: Any,
    ) -> None:
        super().__init__(
            target,
            frame=None,
            axis=axis,
            maximum=maximum,
            band=band,
            horizontal=horizontal,
            **kwargs,
        )

    def _frame_name(self, robot: Robot) -> str:
        self._require_vehicle(robot)
        return cast(VehicleRobot, robot).vehicle_frame
