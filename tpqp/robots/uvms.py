"""Underwater vehicle-manipulator system (UVMS) on Pinocchio.

The state is: the vehicle pose
``eta = [x y z phi theta psi]`` (position [m] of the vehicle frame origin in
the world, roll-pitch-yaw [rad] with ``wRb = Rz(psi) Ry(theta) Rx(phi)``) and
the arm joints ``q`` [rad]. The control vector is
``ydot = [qdot; v_b; w_b]``, ``n = l + 6`` (see :mod:`tpqp.robots.model` for
the one place where it is converted to Pinocchio's ordering).

World and vehicle axes follow ROS REP-103: world z up, vehicle x forward,
y to port, z up. Depth is ``-z``; the seafloor is below.

Shipped models (``tpqp/data``): ``"uvms7"``, a 1.5 m intervention AUV with a
7-joint arm (1.0 m reach) under its bow, and ``"uvms4"``, the same vehicle
with a 4-joint arm (0.87 m reach). Both have the frames ``base_link``
(vehicle), ``camera`` (optical axis z, looking forward and 30 deg down) and
``tool``.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

from .._util import readonly
from .exceptions import ModelError, StateError
from .model import RobotModel

__all__ = ["UVMS", "load_uvms", "UVMS_VARIANTS", "rpy_to_matrix", "matrix_to_rpy"]

#: shipped URDF models: name -> description
UVMS_VARIANTS = {
    "uvms7": "1.5 m intervention AUV, 7-joint arm under the bow (1.0 m reach)",
    "uvms4": "1.5 m intervention AUV, 4-joint arm under the bow (0.87 m reach)",
}


def rpy_to_matrix(phi: float, theta: float, psi: float) -> NDArray[np.float64]:
    """``wRb = Rz(psi) Ry(theta) Rx(phi)``, shape (3, 3); angles [rad]."""
    return np.array(pin.rpy.rpyToMatrix(float(phi), float(theta), float(psi)))


def matrix_to_rpy(R: ArrayLike) -> NDArray[np.float64]:
    """Inverse of :func:`rpy_to_matrix`: ``[phi, theta, psi]`` with ``theta`` in [-pi/2, pi/2]."""
    return np.array(pin.rpy.matrixToRpy(np.asarray(R, dtype=float)))


class UVMS(RobotModel):
    """A free-floating vehicle carrying an arm, and its state ``(eta, q)``.

    Args:
        model: Pinocchio model whose joint 1 is a free flyer (the vehicle)
            and whose other joints are the arm's 1-DoF joints.
        vehicle_frame: frame of the vehicle body ``<b>``; it must be the free
            flyer's own frame (placement identity on joint 1), since ``eta`` is
            its pose.
        tool_frame: end-effector frame.
        camera_frame: camera frame, or None if the vehicle has none.
        name: name used in messages.

    Attributes:
        vehicle_frame, tool_frame, camera_frame: frame names.

    Raises:
        ModelError: joint 1 is not a free flyer, the vehicle frame is not the
            free flyer's frame, or a named frame is missing.

    Example::

        robot = load_uvms("uvms7")
        robot.set_state(eta=[0, 0, -20, 0, 0, 0.3], q=np.zeros(7))
        J = robot.frame_jacobian("tool")  # (6, 13), columns [qdot; v_b; w_b]
    """

    has_vehicle = True
    _eta: NDArray[np.float64] | None

    def __init__(
        self,
        model: pin.Model,
        *,
        vehicle_frame: str = "base_link",
        tool_frame: str = "tool",
        camera_frame: str | None = "camera",
        name: str | None = None,
    ) -> None:
        super().__init__(model, tool_frame=tool_frame, floating=True, name=name)
        fid = self.frame_id(vehicle_frame)
        frame = model.frames[fid]
        if frame.parentJoint != 1 or not frame.placement.isIdentity(1e-12):
            raise ModelError(
                f"model {self.name!r}: vehicle frame {vehicle_frame!r} must sit on the free "
                "flyer (joint 1) with an identity placement, since eta is its pose"
            )
        if camera_frame is not None:
            self.frame_id(camera_frame)
        self.vehicle_frame = vehicle_frame
        self.camera_frame = camera_frame
        self._on_configuration()

    @classmethod
    def from_urdf(cls, path: str | Path, **frames: str | None) -> UVMS:
        """Build a UVMS from a URDF with no floating joint (one is added).

        Args:
            path: URDF file.
            **frames: ``vehicle_frame``, ``tool_frame``, ``camera_frame``, ``name``.

        Raises:
            ModelError: the file is missing or Pinocchio cannot parse it.
        """
        path = Path(path)
        if not path.is_file():
            raise ModelError(f"URDF file {str(path)!r} does not exist")
        try:
            model = pin.buildModelFromUrdf(str(path), pin.JointModelFreeFlyer())
        except (RuntimeError, ValueError) as exc:
            raise ModelError(f"cannot build a model from {str(path)!r}: {exc}") from None
        return cls(model, **frames)  # type: ignore[arg-type]

    # --- columns of ydot -----------------------------------------------------

    @property
    def vehicle_columns(self) -> slice:
        """Columns of ``ydot`` holding ``[v_b; w_b]``."""
        return slice(self.n_arm, self.n_arm + 6)

    @property
    def linear_columns(self) -> slice:
        """Columns of ``ydot`` holding ``v_b`` (vehicle linear velocity, vehicle axes)."""
        return slice(self.n_arm, self.n_arm + 3)

    @property
    def angular_columns(self) -> slice:
        """Columns of ``ydot`` holding ``w_b`` (vehicle angular velocity, vehicle axes)."""
        return slice(self.n_arm + 3, self.n_arm + 6)

    # --- state -----------------------------------------------------------------

    @property
    def eta(self) -> NDArray[np.float64]:
        """Vehicle pose ``[x y z phi theta psi]`` [m, rad], shape (6,) (a copy).

        Read from the vehicle frame's placement (``pin.rpy.matrixToRpy``:
        ``theta`` in [-pi/2, pi/2], ``phi`` and ``psi`` in [-pi, pi]), once
        per state.
        """
        if self._eta is None:
            R, p = self.frame_pose(self.vehicle_frame)
            self._eta = readonly(np.concatenate((p, pin.rpy.matrixToRpy(R))))
        return self._eta.copy()

    @property
    def vehicle_rotation(self) -> NDArray[np.float64]:
        """``wRb``, shape (3, 3), read-only."""
        return self.frame_pose(self.vehicle_frame)[0]

    @property
    def vehicle_position(self) -> NDArray[np.float64]:
        """Vehicle frame origin in the world [m], shape (3,), read-only."""
        return self.frame_pose(self.vehicle_frame)[1]

    def set_state(self, eta: ArrayLike, q: ArrayLike) -> None:
        """Set the vehicle pose and the joint positions, and update the kinematics.

        Args:
            eta: ``[x y z phi theta psi]`` [m, rad], shape (6,).
            q: arm joint positions [rad], shape (l,). Positions outside the
                joint limits are accepted (the joint-limit task handles them).

        Raises:
            StateError: wrong shape or non-finite entry; the message names it.
        """
        self.set_configuration(self.to_configuration(eta, q))

    def to_configuration(self, eta: ArrayLike, q: ArrayLike) -> NDArray[np.float64]:
        """Pinocchio configuration ``[x y z qx qy qz qw, q]`` of ``(eta, q)``."""
        eta_arr = self._vector(eta, 6, "eta")
        q_arr = self._vector(q, self.n_arm, "q")
        quaternion = pin.Quaternion(rpy_to_matrix(*eta_arr[3:])).coeffs()
        return np.concatenate((eta_arr[:3], quaternion, q_arr))

    def from_configuration(
        self, configuration: ArrayLike
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``(eta, q)`` of a Pinocchio configuration (inverse of :meth:`to_configuration`).

        The attitude comes back with ``theta`` in [-pi/2, pi/2] and ``phi,
        psi`` in [-pi, pi].
        """
        c = self._vector(configuration, self.model.nq, "configuration")
        norm = float(np.linalg.norm(c[3:7]))
        if norm < 1e-9:
            raise StateError(f"{self.name}: configuration[3:7] (quaternion) is zero")
        quaternion = pin.Quaternion(c[6], c[3], c[4], c[5])  # (w, x, y, z)
        quaternion.normalize()
        rpy = matrix_to_rpy(quaternion.toRotationMatrix())
        return np.concatenate((c[:3], rpy)), c[7:].copy()

    def _on_configuration(self) -> None:
        self._eta = None  # computed when asked for


def load_uvms(variant: str = "uvms7") -> UVMS:
    """Load a shipped UVMS model, at the neutral state (``eta = 0``, ``q = 0``).

    Args:
        variant: ``"uvms7"`` (7-joint arm) or ``"uvms4"`` (4-joint arm).

    Raises:
        ModelError: unknown variant (the message lists them).
    """
    if variant not in UVMS_VARIANTS:
        known = ", ".join(f"{key!r} ({text})" for key, text in UVMS_VARIANTS.items())
        raise ModelError(f"unknown UVMS variant {variant!r}; shipped variants: {known}")
    with resources.as_file(resources.files("tpqp") / "data" / f"{variant}.urdf") as path:
        return UVMS.from_urdf(path, name=variant)
