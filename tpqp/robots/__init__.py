"""Robot models on Pinocchio: the UVMS (vehicle and arm) and fixed-base arms.

Needs the ``robot`` extra (``pip install 'tpqp[robot]'``, which installs
Pinocchio as ``pin``); ``import tpqp`` itself never imports this package.

Typical use::

    from tpqp.robots import load_uvms
    robot = load_uvms("uvms7")
    robot.set_state(eta=[0, 0, -20, 0, 0, 0.3], q=[0, 0.5, 0, 1.2, 0, 0.6, 0])
    R, p = robot.frame_pose("tool")
    J = robot.frame_jacobian("tool")  # (6, 13), columns [qdot; v_b; w_b]
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from .exceptions import FrameNotFound, MissingDependency, ModelError, StateError

try:
    import pinocchio  # noqa: F401
except ImportError:  # pragma: no cover - exercised only without the extra
    raise MissingDependency(
        "tpqp.robots needs Pinocchio, which is not installed: pip install 'tpqp[robot]'"
    ) from None

from .fixed_base import EXAMPLE_ROBOT_TOOL_FRAMES, FixedBaseArm, load_example_robot
from .model import RobotModel
from .uvms import UVMS, UVMS_VARIANTS, load_uvms, matrix_to_rpy, rpy_to_matrix

if TYPE_CHECKING:  # mypy checks that the robots are what the tasks read
    from ..tasks.robot import Robot, VehicleRobot

    def _conforms(arm: FixedBaseArm, uvms: UVMS) -> tuple[Robot, VehicleRobot]:
        return arm, uvms


__all__ = [
    "EXAMPLE_ROBOT_TOOL_FRAMES",
    "FixedBaseArm",
    "FrameNotFound",
    "MissingDependency",
    "ModelError",
    "RobotModel",
    "StateError",
    "UVMS",
    "UVMS_VARIANTS",
    "load_example_robot",
    "load_uvms",
    "matrix_to_rpy",
    "rpy_to_matrix",
]
