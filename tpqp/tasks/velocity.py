"""The closing level: minimum velocity ``ydot = 0`` [E, optional]."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from .robot import Robot
from .task import Category, VelocityTask

__all__ = ["MinimumVelocityTask"]


class MinimumVelocityTask(VelocityTask):
    """Minimum velocity: ``J = I_n``, ``xdot = 0`` [E, optional].

    The usual last level of an iCAT hierarchy: it picks the
    least-norm ``ydot`` among those that satisfy every higher level.
    """

    default_category = Category.OPTIONAL
    default_name = "minimum velocity"

    def _bind(self, robot: Robot) -> None:
        J = np.eye(robot.n)
        J.flags.writeable = False
        self._J = J

    def _velocity_jacobian(self, robot: Robot) -> NDArray[np.float64]:
        return self._J
