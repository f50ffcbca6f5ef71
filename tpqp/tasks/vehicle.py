"""Vehicle tasks: position, orientation, heading, horizontal attitude, altitude, motion.

Vehicle Jacobians follow the package's velocity convention: ``v_b, w_b`` are projected on the
vehicle frame, so a world-axes task reads them through ``wRb``
(``wJ = blockdiag(wRb) bJ``); e.g. the vehicle position has
``J = [0, wRb, 0]`` (the opposite sign of the goal-to-vehicle distance's
Jacobian, since here ``x`` is the vehicle position).
"""

from __future__ import annotations

import math
from typing import Any, cast

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._util import check_flag, check_rotation, check_vector
from .exceptions import TaskError
from .geometry import angle_between, rotation_error, so3
from .robot import Robot, VehicleRobot
from .task import Category, EqualityTask, InequalityTask, VelocityTask

__all__ = [
    "VehiclePositionTask",
    "VehicleOrientationTask",
    "VehicleHeadingTask",
    "HorizontalAttitudeTask",
    "AltitudeTask",
    "VehicleMotionTask",
]

_WORLD_UP = np.array([0.0, 0.0, 1.0])
_KERNELS = ("numba", "numpy")


class _VehicleTask:
    """Mixin: resolve the vehicle frame (the robot must have a vehicle)."""

    def _bind_vehicle(self, robot: Robot) -> VehicleRobot:
        self._require_vehicle(robot)  # type: ignore[attr-defined]
        vehicle = cast(VehicleRobot, robot)
        self._vehicle = vehicle.frame_id(vehicle.vehicle_frame)
        return vehicle


class VehiclePositionTask(_VehicleTask, EqualityTask):
    """Vehicle position ``x = eta1`` [m] (world), ``x0 = goal`` [E, action-defining].

    ``J = [0, wRb, 0]``: only ``v_b`` moves the vehicle origin.

    Args:
        goal: goal position [m], shape (3,).
        **kwargs: ``gain``, ``max_rate`` [m/s], ``category``, ``name``.
    """

    default_category = Category.ACTION_DEFINING
    default_name = "vehicle position"

    def __init__(self, goal: ArrayLike, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.set_goal(goal)

    def set_goal(self, goal: ArrayLike) -> None:
        """Set the goal position [m], shape (3,)."""
        self.target = check_vector(goal, "goal", self._label(), 3, error=TaskError)

    def _bind(self, robot: Robot) -> None:
        self._bind_vehicle(robot)

    def _evaluate(self, robot: Robot) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        return robot.frame_pose(self._vehicle)[1], robot.frame_jacobian(self._vehicle)[:3]


class VehicleOrientationTask(_VehicleTask, EqualityTask):
    """Vehicle attitude: rotation-vector error ``rho = log(wRb wRg^T)`` -> 0 [E, action-defining].

    ``J = L(rho) [0, 0, wRb]`` (see :class:`tpqp.tasks.ToolOrientationTask`
    for ``L`` and ``exact_jacobian``).

    Args:
        goal: goal attitude, a rotation matrix (3, 3) or roll-pitch-yaw
            ``[phi, theta, psi]`` [rad] (``wRg = Rz(psi) Ry(theta) Rx(phi)``).
        exact_jacobian: ``L(rho) J_omega`` (default) or ``J_omega``.
        **kwargs: ``gain``, ``max_rate`` [rad/s], ``category``, ``name``.
    """

    default_category = Category.ACTION_DEFINING
    default_name = "vehicle orientation"

    def __init__(self, goal: Any, *, exact_jacobian: bool = True, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.exact_jacobian = check_flag(
            exact_jacobian, "exact_jacobian", self._label(), error=TaskError
        )
        self.target = np.zeros(3)
        self.set_goal(goal)

    def set_goal(self, goal: Any) -> None:
        """Set the goal attitude: rotation matrix (3, 3) or ``[phi, theta, psi]`` [rad]."""
        if np.ndim(getattr(goal, "rotation", goal)) == 1:
            rpy = check_vector(goal, "goal (roll, pitch, yaw)", self._label(), 3, error=TaskError)
            self.goal = np.array(so3().rpy.rpyToMatrix(*rpy))  # Rz(psi) Ry(theta) Rx(phi)
        else:
            self.goal = check_rotation(goal, "goal", self._label(), error=TaskError)

    def _bind(self, robot: Robot) -> None:
        self._bind_vehicle(robot)

    def _evaluate(self, robot: Robot) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        R = robot.frame_pose(self._vehicle)[0]
        J_w = robot.frame_jacobian(self._vehicle)[3:]
        return rotation_error(R, self.goal, J_w, self.exact_jacobian)


class VehicleHeadingTask(_VehicleTask, EqualityTask):
    """Vehicle heading: ``x = psi - psi_goal`` wrapped to (-pi, pi] -> 0 [E, action-defining].

    With ``w_b = [p, q, r]``, the yaw rate of ``wRb = Rz(psi) Ry(theta) Rx(phi)``
    is ``psidot = (sin(phi) q + cos(phi) r) / cos(theta)``.

    Args:
        heading: goal yaw ``psi`` [rad].
        **kwargs: ``gain``, ``max_rate`` [rad/s], ``category``, ``name``.

    Raises:
        TaskError: non-finite heading; at evaluation, a pitch within 1e-6 of
            +-pi/2 (yaw undefined).
    """

    default_category = Category.ACTION_DEFINING
    default_name = "vehicle heading"

    def __init__(self, heading: float, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.target = np.zeros(1)
        self.set_goal(heading)

    def set_goal(self, heading: float) -> None:
        """Set the goal yaw [rad]."""
        heading_arr = check_vector([heading], "heading", self._label(), 1, error=TaskError)
        self.heading = float(heading_arr[0])

    def _bind(self, robot: Robot) -> None:
        self._columns = self._bind_vehicle(robot).angular_columns

    def _evaluate(self, robot: Robot) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        # the attitude of eta, from the rotation itself: one Pinocchio call, without eta's
        # position, stacking and copy
        R = robot.frame_pose(self._vehicle)[0]
        phi, theta, psi = so3().rpy.matrixToRpy(R).tolist()
        cos_theta = math.cos(theta)
        if abs(cos_theta) < 1e-6:
            raise TaskError(f"{self._label()}: yaw is undefined at pitch {theta!r} (+-pi/2)")
        error = math.remainder(psi - self.heading, 2.0 * math.pi)
        J = np.zeros((1, robot.n))
        start = self._columns.start
        J[0, start + 1] = math.sin(phi) / cos_theta
        J[0, start + 2] = math.cos(phi) / cos_theta
        return np.array([error]), J


class HorizontalAttitudeTask(_VehicleTask, InequalityTask):
    """Horizontal attitude: ``x = ||rho(k_b, k_w)|| <= maximum`` [I, prerequisite].

    ``x`` is the angle [rad] between the vehicle z axis ``k_b`` and the world
    z axis ``k_w`` (a scalar: one row). With ``n = (k_w x k_b) / sin(x)``,
    ``xdot = n . omega = n^T wRb w_b``; at ``x = 0`` the Jacobian is 0 (the
    norm's minimum, deep in the satisfied region whenever
    ``maximum - band > 0``).

    Args:
        maximum: threshold ``th`` [rad].
        band: activation band [rad], ``0 < band <= maximum``.
        kernel: ``"numba"`` (default) computes the angle and its Jacobian in
            one compiled call (:func:`tpqp.tasks._kernels.horizontal_attitude`,
            compiled or loaded from numba's cache on the first evaluation),
            but within 1e-9 of 0 or pi; ``"numpy"`` in Python floats and
            numpy, the reference the tests check it against.
        **kwargs: ``gain``, ``max_rate`` [rad/s], ``category``, ``name``.

    Raises:
        TaskError: ``band <= 0``, ``maximum <= 0``, ``band > maximum`` or an
            unknown ``kernel``.
    """

    default_category = Category.PREREQUISITE
    default_name = "horizontal attitude"

    def __init__(
        self, maximum: float = 0.1, band: float = 0.05, *, kernel: str = "numba", **kwargs: Any
    ) -> None:
        super().__init__(maximum=maximum, band=band, **kwargs)
        _check_norm_threshold(self, maximum, band)
        if kernel not in _KERNELS:
            raise TaskError(
                f"{self._label()}: kernel must be one of {list(_KERNELS)}, got {kernel!r}"
            )
        self.kernel = kernel
        self._compiled: Any = None

    def _bind(self, robot: Robot) -> None:
        self._bind_vehicle(robot)
        self._check_rows(1)

    def _evaluate(self, robot: Robot) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        if self.kernel == "numba":
            kernel = self._compiled
            if kernel is None:
                from ._kernels import horizontal_attitude  # numba: on first use only

                kernel = self._compiled = horizontal_attitude
            R = robot.frame_pose(self._vehicle)[0]
            J6 = robot.frame_jacobian(self._vehicle)
            J = np.empty((1, J6.shape[1]))
            theta = kernel(R, J6, J)
            if theta >= 0.0:
                return np.array((theta,)), J
        return self._evaluate_numpy(robot)  # the reference, and the rule at 0 and pi

    def _evaluate_numpy(self, robot: Robot) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """:meth:`_evaluate` in Python floats and numpy: the reference of the compiled kernel."""
        R = robot.frame_pose(self._vehicle)[0]
        J_w = robot.frame_jacobian(self._vehicle)[3:]
        k0, k1, k2 = R[:, 2].tolist()  # k_b
        sin_theta = math.sqrt(k0 * k0 + k1 * k1)  # |k_w x k_b|, k_w = [0, 0, 1]
        theta = math.atan2(sin_theta, k2)
        if theta < 1e-9 or math.pi - theta < 1e-9:  # no unique axis: the general rule
            theta, J = angle_between(R[:, 2], -so3().skew(R[:, 2]) @ J_w, _WORLD_UP)
            return np.array((theta,)), J
        # n = (k_w x k_b) / sin(theta) = [-k1, k0, 0] / sin(theta), xdot = n . omega:
        # one (1, 2) x (2, n) product (ndarray.dot: cheaper than @ or two scaled rows)
        n = np.array(((-k1 / sin_theta, k0 / sin_theta),))
        return np.array((theta,)), n.dot(J_w[:2])


class AltitudeTask(_VehicleTask, InequalityTask):
    """Altitude above a seafloor plane: ``x = n . (p_f - p_0) >= minimum`` [I, safety].

    ``p_f`` is the origin of ``frame`` (default the vehicle frame), ``p_0`` a
    point of the seafloor and ``n`` its unit normal pointing into the water.
    ``J = n^T J_v(frame)``.

    Args:
        seafloor_point: a point of the seafloor plane, world [m], shape (3,).
        minimum: minimum altitude [m].
        band: activation band [m].
        seafloor_normal: normal of the plane towards the water (normalized
            here), default world up ``[0, 0, 1]``.
        frame: frame whose altitude is kept (default the vehicle frame).
        **kwargs: ``gain``, ``max_rate`` [m/s], ``category``, ``name``.

    Raises:
        TaskError: bad point or normal (zero, non-finite), ``band <= 0``.
    """

    default_category = Category.SAFETY
    default_name = "altitude"

    def __init__(
        self,
        seafloor_point: ArrayLike,
        minimum: float = 1.0,
        band: float = 0.5,
        *,
        seafloor_normal: ArrayLike = (0.0, 0.0, 1.0),
        frame: str | None = None,
        **kwargs: Any,
    ) -> None:
        super().__init__(minimum=minimum, band=band, **kwargs)
        self.seafloor_point = check_vector(
            seafloor_point, "seafloor_point", self._label(), 3, error=TaskError
        )
        normal = check_vector(
            seafloor_normal, "seafloor_normal", self._label(), 3, error=TaskError
        )
        norm = float(np.linalg.norm(normal))
        if norm < 1e-12:
            raise TaskError(f"{self._label()}: seafloor_normal must be non-zero")
        self.seafloor_normal = normal / norm
        self.frame = frame

    def _bind(self, robot: Robot) -> None:
        if self.frame is None:
            self._bind_vehicle(robot)
            self._fid = self._vehicle
        else:
            self._fid = robot.frame_id(self.frame)
        self._check_rows(1)
        # [n^T, 0]: the Jacobian's row from the whole frame Jacobian in one (1, 6) product
        selector = np.zeros((1, 6))
        selector[0, :3] = self.seafloor_normal
        self._selector = selector

    def _evaluate(self, robot: Robot) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        # n . (p - p_0) in Python floats; n^T J_v as [n^T, 0] J6 (ndarray.dot: cheaper than
        # @ here, and no slice nor reshape)
        p0, p1, p2 = robot.frame_pose(self._fid)[1].tolist()
        n0, n1, n2 = self.seafloor_normal.tolist()
        s0, s1, s2 = self.seafloor_point.tolist()
        x = n0 * (p0 - s0) + n1 * (p1 - s1) + n2 * (p2 - s2)
        return np.array((x,)), self._selector.dot(robot.frame_jacobian(self._fid))


class VehicleMotionTask(_VehicleTask, VelocityTask):
    """Vehicle motion minimization: ``[v_b; w_b] = rate`` (default 0) [E, optional].

    ``J = [0, I_6]``. It is a constraint [E, constraint] when the vehicle
    must not move (e.g. resting on the seabed) and an optimization objective
    otherwise (categories: ``docs/maths/tasks.md``): pass
    ``category="constraint"`` for the former.

    Args:
        rate: desired ``[v_b; w_b]`` [m/s, rad/s], scalar or shape (6,).
        **kwargs: ``max_rate``, ``category``, ``name``.
    """

    default_category = Category.OPTIONAL
    default_name = "vehicle motion"

    def _bind(self, robot: Robot) -> None:
        vehicle = self._bind_vehicle(robot)
        J = np.zeros((6, robot.n))
        J[:, vehicle.vehicle_columns] = np.eye(6)
        J.flags.writeable = False
        self._J = J

    def _velocity_jacobian(self, robot: Robot) -> NDArray[np.float64]:
        return self._J


def _check_norm_threshold(task: InequalityTask, maximum: float, band: float) -> None:
    """For a norm-valued ``x <= maximum``: ``maximum > 0`` and ``band <= maximum``."""
    if not float(maximum) > 0.0:
        raise TaskError(f"{task._label()}: maximum must be > 0 for a norm, got {maximum!r}")
    if float(band) > float(maximum):
        raise TaskError(
            f"{task._label()}: band {band!r} is wider than the threshold {maximum!r}: "
            "x_star = maximum - band would be a negative norm"
        )
