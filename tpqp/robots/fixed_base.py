"""Fixed-base arms: ``ydot = qdot``.

:class:`FixedBaseArm` wraps any Pinocchio model without a floating base,
e.g. a shipped UVMS URDF with its vehicle bolted to the world
(``FixedBaseArm.from_urdf(path)``) or an arm of ``example-robot-data``
(:func:`load_example_robot`). ``example-robot-data`` is an optional extra
(``pip install 'tpqp[example-robots]'``, about 400 MB) and is never required.
"""

from __future__ import annotations

import importlib
from pathlib import Path

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike

from .exceptions import MissingDependency, ModelError
from .model import RobotModel

__all__ = ["FixedBaseArm", "load_example_robot", "EXAMPLE_ROBOT_TOOL_FRAMES"]

#: default tool frame of the example-robot-data arms tpqp knows
EXAMPLE_ROBOT_TOOL_FRAMES = {
    "panda": ("panda_hand_tcp", "panda_hand"),
    "ur3": ("tool0", "ee_link"),
    "ur5": ("tool0", "ee_link"),
    "ur10": ("tool0", "ee_link"),
}


class FixedBaseArm(RobotModel):
    """An arm on a fixed base, and its joint positions ``q``.

    Args:
        model: Pinocchio model without a floating joint; every joint 1-DoF.
        tool_frame: end-effector frame.
        name: name used in messages.

    Raises:
        ModelError: unsupported joint or missing tool frame.
    """

    has_vehicle = False

    def __init__(self, model: pin.Model, *, tool_frame: str, name: str | None = None) -> None:
        super().__init__(model, tool_frame=tool_frame, floating=False, name=name)

    @classmethod
    def from_urdf(cls, path: str | Path, tool_frame: str = "tool", name: str | None = None):
        """Build a fixed-base arm from a URDF (its root link fixed to the world)."""
        path = Path(path)
        if not path.is_file():
            raise ModelError(f"URDF file {str(path)!r} does not exist")
        try:
            model = pin.buildModelFromUrdf(str(path))
        except (RuntimeError, ValueError) as exc:
            raise ModelError(f"cannot build a model from {str(path)!r}: {exc}") from None
        return cls(model, tool_frame=tool_frame, name=name)

    def set_state(self, q: ArrayLike) -> None:
        """Set the joint positions [rad or m], shape (l,), and update the kinematics.

        Raises:
            StateError: wrong shape or non-finite entry.
        """
        self.set_configuration(q)


def load_example_robot(name: str = "panda", tool_frame: str | None = None) -> FixedBaseArm:
    """Load a fixed-base arm of ``example-robot-data`` (optional extra).

    Args:
        name: robot name as ``example_robot_data.load`` knows it, e.g.
            ``"panda"``, ``"ur5"``.
        tool_frame: end-effector frame; default from
            :data:`EXAMPLE_ROBOT_TOOL_FRAMES` (the first one the model has),
            else the model's last frame.

    Raises:
        MissingDependency: ``example-robot-data`` is not installed (the
            message gives ``pip install 'tpqp[example-robots]'``).
        ModelError: unknown robot, a floating-base robot, or unsupported joints.
    """
    try:
        erd = importlib.import_module("example_robot_data")
    except ImportError:
        raise MissingDependency(
            f"loading example robot {name!r} needs example-robot-data, which is not installed: "
            "pip install 'tpqp[example-robots]'"
        ) from None
    try:
        wrapper = erd.load(name)
    except Exception as exc:  # example_robot_data raises bare exceptions on unknown names
        raise ModelError(f"example-robot-data cannot load {name!r}: {exc}") from None
    model = wrapper.model
    if model.njoints > 1 and model.joints[1].shortname() == "JointModelFreeFlyer":
        raise ModelError(f"example robot {name!r} has a floating base; use a fixed-base arm")
    if tool_frame is None:
        names = [frame.name for frame in model.frames]
        candidates = [f for f in EXAMPLE_ROBOT_TOOL_FRAMES.get(name, ()) if f in names]
        tool_frame = candidates[0] if candidates else names[-1]
    arm = FixedBaseArm(model, tool_frame=tool_frame, name=name)
    arm.set_configuration(np.clip(pin.neutral(model), arm.joint_lower, arm.joint_upper))
    return arm
