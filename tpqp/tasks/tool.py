"""Tool-frame tasks: position and orientation [E, action-defining]."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._util import check_flag, check_rotation, check_vector
from .exceptions import TaskError
from .geometry import rotation_error
from .robot import Robot
from .task import Category, EqualityTask

__all__ = ["ToolPositionTask", "ToolOrientationTask"]


class ToolPositionTask(EqualityTask):
    r"""Tool-frame position: ``x = p_t`` [m] (world), ``x0 = goal`` [E, action-defining].

    .. math:: \dot x = J_v \dot y

    where ``J_v`` holds the linear rows of the frame Jacobian: the velocity
    of the tool origin relative to the world, world axes.

    Args:
        goal: goal position in the world [m], shape (3,).
        frame: frame to move (default: the robot's tool frame).
        **kwargs: ``gain``, ``max_rate`` [m/s], ``category``, ``name`` (see
            :class:`tpqp.tasks.Task`).

    Raises:
        TaskError: ``goal`` not a finite 3-vector, or a bad gain.
    """

    default_category = Category.ACTION_DEFINING
    default_name = "tool position"

    def __init__(self, goal: ArrayLike, *, frame: str | None = None, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.frame = frame
        self.set_goal(goal)

    def set_goal(self, goal: ArrayLike) -> None:
        """Set the goal position [m], shape (3,)."""
        self.target = check_vector(goal, "goal", self._label(), 3, error=TaskError)

    def _bind(self, robot: Robot) -> None:
        self._fid = robot.frame_id(self.frame if self.frame is not None else robot.tool_frame)

    def _evaluate(self, robot: Robot) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        return robot.frame_pose(self._fid)[1], robot.frame_jacobian(self._fid)[:3]


class ToolOrientationTask(EqualityTask):
    r"""Tool-frame orientation: rotation-vector error to a goal [E, action-defining].

    ``x = rho = log(wRt wRg^T)``, the rotation vector (world axes) that takes
    the goal frame ``<g>`` onto the tool frame ``<t>``; the goal is
    ``x0 = 0`` and the reference rate ``-gain rho``. Its exact derivative
    (rotation vectors: ``docs/maths/tasks.md``) is

    .. math:: \dot\rho = [n n^T + N(\theta)]\, \omega_t = L(\rho) J_\omega \dot y

    With ``exact_jacobian=False`` the task uses ``J = J_omega`` instead (the
    usual orientation task: ``omega = -gain rho`` turns about the fixed
    axis ``n``); it is the derivative of ``rho`` only at ``rho = 0``. Both
    give the same motion when the task is alone, since ``L(rho) rho = rho``.
    ``rho`` is discontinuous at ``theta = pi``.

    Args:
        goal: goal rotation ``wRg``, shape (3, 3) (or a ``pin.SE3``).
        frame: frame to turn (default: the robot's tool frame).
        exact_jacobian: use ``L(rho) J_omega`` (default) or ``J_omega``.
        **kwargs: ``gain``, ``max_rate`` [rad/s], ``category``, ``name``.

    Raises:
        TaskError: ``goal`` is not a rotation matrix, or a bad gain.
    """

    default_category = Category.ACTION_DEFINING
    default_name = "tool orientation"

    def __init__(
        self,
        goal: Any,
        *,
        frame: str | None = None,
        exact_jacobian: bool = True,
        **kwargs: Any,
    ) -> None:
        super().__init__(**kwargs)
        self.frame = frame
        self.exact_jacobian = check_flag(
            exact_jacobian, "exact_jacobian", self._label(), error=TaskError
        )
        self.target = np.zeros(3)
        self.set_goal(goal)

    def set_goal(self, goal: Any) -> None:
        """Set the goal rotation ``wRg``, shape (3, 3)."""
        self.goal = check_rotation(goal, "goal", self._label(), error=TaskError)

    def _bind(self, robot: Robot) -> None:
        self._fid = robot.frame_id(self.frame if self.frame is not None else robot.tool_frame)

    def _evaluate(self, robot: Robot) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        R, J = robot.frame_pose(self._fid)[0], robot.frame_jacobian(self._fid)
        return rotation_error(R, self.goal, J[3:], self.exact_jacobian)
