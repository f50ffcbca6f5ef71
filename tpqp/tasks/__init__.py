"""UVMS control-objective tasks, priority stacks and action transitions.

A task turns a robot state into rows of a :class:`tpqp.Level`: value,
Jacobian with respect to ``ydot = [qdot; v_b; w_b]``, reference rate,
activation (analytic backends) and bounds (QP backends). A
:class:`PriorityStack` groups tasks into levels; :meth:`PriorityStack.build`
returns them for one state. Tasks read the kinematics from a
:class:`tpqp.robots.RobotModel` (Pinocchio, ``pip install 'tpqp[robot]'``),
or any object of the :class:`Robot` protocol; importing this package imports
no Pinocchio (the tasks' SO(3) maps load it when first evaluated).

Typical use::

    from tpqp import tasks
    stack = tasks.PriorityStack([
        [tasks.JointLimitsTask()],
        [tasks.HorizontalAttitudeTask(maximum=0.1, band=0.05)],
        [tasks.ToolPositionTask(goal), tasks.ToolOrientationTask(goal_rotation)],
        [tasks.MinimumVelocityTask()],
    ], robot=robot)
    levels = stack.build(robot).levels
"""

from __future__ import annotations

from .actions import Action, ActionManager
from .activation import (
    RAMPS,
    greater_than_activation,
    less_than_activation,
    raised_cosine_ramp,
    smoothstep_ramp,
)
from .arm import ArmFixedTask, ArmShapeTask, JointLimitsTask, ManipulabilityTask
from .exceptions import TaskError
from .obstacle import BodySphere, Obstacle, ObstacleAvoidanceTask
from .pointing import CameraCenteringTask, PointingTask, VehicleAlignmentTask
from .robot import Robot, VehicleRobot
from .stack import PriorityGroup, PriorityStack, StackProblem
from .task import Category, EqualityTask, InequalityTask, Kind, Task, TaskRows, VelocityTask
from .tool import ToolOrientationTask, ToolPositionTask
from .vehicle import (
    AltitudeTask,
    HorizontalAttitudeTask,
    VehicleHeadingTask,
    VehicleMotionTask,
    VehicleOrientationTask,
    VehiclePositionTask,
)
from .velocity import MinimumVelocityTask

__all__ = [
    "Action",
    "ActionManager",
    "AltitudeTask",
    "ArmFixedTask",
    "ArmShapeTask",
    "BodySphere",
    "CameraCenteringTask",
    "Category",
    "EqualityTask",
    "HorizontalAttitudeTask",
    "InequalityTask",
    "JointLimitsTask",
    "Kind",
    "ManipulabilityTask",
    "MinimumVelocityTask",
    "Obstacle",
    "ObstacleAvoidanceTask",
    "PointingTask",
    "PriorityGroup",
    "PriorityStack",
    "RAMPS",
    "Robot",
    "StackProblem",
    "Task",
    "TaskError",
    "TaskRows",
    "ToolOrientationTask",
    "ToolPositionTask",
    "VehicleAlignmentTask",
    "VehicleHeadingTask",
    "VehicleMotionTask",
    "VehicleOrientationTask",
    "VehiclePositionTask",
    "VehicleRobot",
    "VelocityTask",
    "greater_than_activation",
    "less_than_activation",
    "raised_cosine_ramp",
    "smoothstep_ramp",
]
