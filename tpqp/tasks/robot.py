"""What a task needs from a robot: the types of the ``robot`` argument in :mod:`tpqp.tasks`.

Tasks read a robot's kinematics at its current state and nothing else, so
any object with these members will do; :class:`tpqp.robots.FixedBaseArm`
satisfies :class:`Robot` and :class:`tpqp.robots.UVMS` satisfies
:class:`VehicleRobot`. The protocols are structural (``typing.Protocol``):
nothing to inherit, and this module imports no Pinocchio, so that
``import tpqp.tasks`` stays light.

Conventions every implementation keeps: Jacobians have one column per entry
of the control vector ``ydot`` (arm joints first, then, with a vehicle, its
linear and angular velocity in vehicle axes), rows ``[v; w]`` in
world-aligned axes; frame poses are world rotation and origin. Both are
computed once per state and returned read-only (callers never write to
them).
"""

from __future__ import annotations

from typing import Protocol

import numpy as np
from numpy.typing import NDArray

__all__ = ["Frame", "Robot", "VehicleRobot"]

#: a frame, by name or by index
Frame = str | int


class Robot(Protocol):
    """An arm (possibly on a vehicle) at one state, as the tasks read it.

    Attributes:
        model: the kinematic model; a task binds to it once (names resolved,
            sizes checked) and binds again when the robot's model changes
            (compared by identity).
        name: the robot's name, for messages.
        n: size of the control vector ``ydot``.
        n_arm: number of arm joints ``l`` (the first ``l`` columns).
        has_vehicle: whether ``ydot`` ends with a vehicle's 6 velocities.
        joint_names: names of the arm joints, in ``q`` order.
        joint_lower, joint_upper: arm joint limits, shape (l,).
        tool_frame: name of the end-effector frame.
    """

    model: object
    name: str
    n: int
    n_arm: int
    has_vehicle: bool
    joint_names: tuple[str, ...]
    joint_lower: NDArray[np.float64]
    joint_upper: NDArray[np.float64]
    tool_frame: str

    @property
    def q(self) -> NDArray[np.float64]:
        """Arm joint positions, shape (l,)."""
        ...

    @property
    def arm_columns(self) -> slice:
        """Columns of ``ydot`` that hold the arm joint velocities."""
        ...

    def frame_id(self, frame: Frame) -> int:
        """Index of a frame given by name or index (an error naming the frame if unknown)."""
        ...

    def frame_pose(self, frame: Frame) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """World rotation (3, 3) and origin (3,) of a frame, read-only."""
        ...

    def frame_jacobian(self, frame: Frame) -> NDArray[np.float64]:
        """Jacobian (6, n) of a frame, rows ``[v; w]`` in world axes, read-only."""
        ...


class VehicleRobot(Robot, Protocol):
    """A :class:`Robot` on a free-floating vehicle (``has_vehicle`` is True).

    Attributes:
        vehicle_frame: name of the vehicle body frame.
    """

    vehicle_frame: str

    @property
    def vehicle_rotation(self) -> NDArray[np.float64]:
        """World rotation of the vehicle frame, shape (3, 3), read-only."""
        ...

    @property
    def vehicle_position(self) -> NDArray[np.float64]:
        """World position of the vehicle frame origin, shape (3,), read-only."""
        ...

    @property
    def eta(self) -> NDArray[np.float64]:
        """Vehicle pose ``[x y z phi theta psi]`` (roll-pitch-yaw ``Rz Ry Rx``), shape (6,)."""
        ...

    @property
    def vehicle_columns(self) -> slice:
        """Columns of ``ydot`` holding the vehicle's ``[v_b; w_b]``."""
        ...

    @property
    def angular_columns(self) -> slice:
        """Columns of ``ydot`` holding the vehicle's angular velocity ``w_b``."""
        ...
