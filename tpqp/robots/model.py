r"""A Pinocchio model with its current state (pink's ``Configuration``).

:class:`RobotModel` holds the Pinocchio model, its data and one state. Setting
the state computes the kinematics once (``pin.computeJointJacobians``, which
includes forward kinematics, then ``pin.updateFramePlacements``); every task
then reads frame placements and frame Jacobians from the cache, so a stack of
ten tasks costs one kinematics pass, not ten.

Velocity convention, stated once here and converted at this edge
only: tpqp's control vector is

.. math:: \dot y = [\dot q; v_b; \omega_b] \in R^{l + 6}

(arm joints first, then the vehicle linear and angular velocity projected on
the vehicle frame ``<b>``), whereas Pinocchio's free-flyer velocity is
``v = [v_b; w_b; qdot]`` (the base's spatial velocity in its LOCAL frame
first). :meth:`RobotModel.velocity_to_pinocchio` and
:meth:`RobotModel.velocity_from_pinocchio` swap the blocks;
:meth:`RobotModel.frame_jacobian` returns columns in ``ydot`` order. A
fixed-base arm has ``ydot = qdot`` and nothing to swap.
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

from .._util import readonly
from .exceptions import FrameNotFound, ModelError, StateError

__all__ = ["RobotModel"]

Frame = str | int

_QUATERNION_TOLERANCE = 1e-6
_LOCAL_WORLD_ALIGNED = pin.LOCAL_WORLD_ALIGNED
_FLOAT = np.dtype(np.float64)


class RobotModel:
    """Kinematic model of an arm, possibly on a free-floating vehicle, and its state.

    Use :class:`tpqp.robots.UVMS` or :class:`tpqp.robots.FixedBaseArm`; this
    base class holds what both share.

    Args:
        model: the Pinocchio model. With ``floating=True`` its joint 1 must
            be a free flyer (the vehicle) and every other joint a 1-DoF joint
            of the arm; with ``floating=False`` every joint is an arm joint.
        tool_frame: name of the end-effector (tool) frame.
        floating: the model has a free-floating base.
        name: name used in messages (default: the model's name).

    Attributes:
        model: the Pinocchio model.
        data: its Pinocchio data, holding the kinematics of the current state.
        name: the robot's name.
        n_arm: number of arm joints ``l``.
        n: size of the control vector ``ydot`` (``l + 6`` with a vehicle,
            ``l`` without).
        joint_names: names of the arm joints, in ``q`` order.
        joint_lower: lower joint limits [rad or m], shape (l,).
        joint_upper: upper joint limits [rad or m], shape (l,).
        joint_velocity_limit: joint speed limits [rad/s or m/s], shape (l,).
        tool_frame: name of the tool frame.

    Raises:
        ModelError: a joint has more than one configuration variable (a
            continuous or spherical joint: ``q`` would not be in ``R^l``),
            a floating model whose joint 1 is not a free flyer, or a missing
            tool frame.
    """

    has_vehicle: bool = False

    def __init__(
        self, model: pin.Model, *, tool_frame: str, floating: bool, name: str | None = None
    ) -> None:
        if not isinstance(model, pin.Model):
            raise ModelError(f"expected a pinocchio.Model, got {type(model).__name__}")
        self.model = model
        self.data = model.createData()
        self.name = name or model.name or "robot"
        self._frame_ids: dict[str, int] = {}
        self._resolved: dict[Frame, int] = {}  # frame_id of the names and indices asked for
        for index, frame in enumerate(model.frames):
            self._frame_ids.setdefault(frame.name, index)

        first_arm_joint = 1
        if floating:
            if model.njoints < 2 or model.joints[1].shortname() != "JointModelFreeFlyer":
                kind = model.joints[1].shortname() if model.njoints >= 2 else "nothing"
                raise ModelError(
                    f"model {self.name!r}: joint 1 must be the vehicle's free flyer, got {kind} "
                    "(build it with pin.buildModelFromUrdf(path, pin.JointModelFreeFlyer()))"
                )
            first_arm_joint = 2
        for joint_id in range(first_arm_joint, model.njoints):
            joint = model.joints[joint_id]
            if joint.nq != 1 or joint.nv != 1:
                raise ModelError(
                    f"model {self.name!r}: joint {model.names[joint_id]!r} is a "
                    f"{joint.shortname()} with nq={joint.nq}, nv={joint.nv}; tpqp supports "
                    "1-DoF arm joints only (give continuous joints finite limits)"
                )
        self._floating = floating
        # Pinocchio's columns [v_b, w_b, qdot] -> ydot's [qdot, v_b, w_b]
        self._columns = np.r_[6 : model.nv, 0:6] if floating else None
        self._base_nq = 7 if floating else 0
        self._base_nv = 6 if floating else 0
        self.n_arm = model.nv - self._base_nv
        self.n = model.nv
        self._nq_shape = (model.nq,)
        if self.n_arm < 1 and not floating:
            raise ModelError(f"model {self.name!r} has no joints")
        self.joint_names = tuple(model.names[first_arm_joint:])
        arm_q = slice(self._base_nq, self._base_nq + self.n_arm)
        arm_v = slice(self._base_nv, self._base_nv + self.n_arm)
        self.joint_lower = readonly(np.array(model.lowerPositionLimit[arm_q], dtype=float))
        self.joint_upper = readonly(np.array(model.upperPositionLimit[arm_q], dtype=float))
        self.joint_velocity_limit = readonly(np.array(model.velocityLimit[arm_v], dtype=float))
        self.tool_frame = tool_frame
        self.frame_id(tool_frame)  # validates

        self._q = pin.neutral(model)
        self._placements: dict[Frame, pin.SE3] = {}  # live references into data.oMf
        self._jacobians: dict[Frame, NDArray[np.float64]] = {}
        self._poses: dict[Frame, tuple[NDArray[np.float64], NDArray[np.float64]]] = {}
        self._update_kinematics()

    # --- columns of ydot -----------------------------------------------------

    @property
    def arm_columns(self) -> slice:
        """Columns of ``ydot`` (and of every Jacobian) that hold ``qdot``."""
        return slice(0, self.n_arm)

    # --- frames ----------------------------------------------------------------

    def frame_id(self, frame: Frame) -> int:
        """Index of a frame, given its name (or its index, checked).

        Raises:
            FrameNotFound: no frame of that name (the message lists the frames).
        """
        if isinstance(frame, (int, np.integer)) and not isinstance(frame, bool):
            if 0 <= frame < len(self.model.frames):
                return int(frame)
            raise ModelError(
                f"model {self.name!r}: frame index {frame} out of range "
                f"[0, {len(self.model.frames)})"
            )
        index = self._frame_ids.get(frame) if isinstance(frame, str) else None
        if index is None:
            raise FrameNotFound(str(frame), self.name, list(self._frame_ids))
        return index

    def has_frame(self, name: str) -> bool:
        """Whether the model has a frame called ``name``."""
        return name in self._frame_ids

    @property
    def frame_names(self) -> list[str]:
        """Names of every frame of the model."""
        return list(self._frame_ids)

    def frame_pose(self, frame: Frame) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """World rotation and position of a frame in the current state.

        Returns:
            ``(wRf, p)``: rotation matrix shape (3, 3) and origin [m] shape
            (3,), both read-only.
        """
        pose = self._poses.get(frame)  # cached under the name or index given
        if pose is None:
            placement = self._placements.get(frame)
            if placement is None:
                placement = self._placement_reference(frame)
            # one copy (placement.rotation and .translation are views of Pinocchio's storage,
            # which it updates in place): the homogeneous matrix, a new (4, 4) array, whose
            # blocks are returned as views (not contiguous: numpy and Pinocchio accept them)
            H = placement.homogeneous
            H.setflags(write=False)  # (cheaper than through ndarray.flags)
            pose = (H[:3, :3], H[:3, 3])
            self._poses[frame] = pose
        return pose

    def _placement_reference(self, frame: Frame) -> pin.SE3:
        """``data.oMf[frame]`` as a reference Pinocchio updates in place, resolved once."""
        placement = self.data.oMf[self.frame_id(frame)]
        self._placements[frame] = placement
        return placement

    def frame_placement(self, frame: Frame) -> pin.SE3:
        """World placement of a frame as a ``pin.SE3`` (a copy)."""
        return pin.SE3(self.data.oMf[self.frame_id(frame)])

    def frame_jacobian(self, frame: Frame) -> NDArray[np.float64]:
        """Jacobian of a frame with respect to ``ydot``, in world-aligned axes.

        Rows ``[v; w]``: the linear velocity of the frame origin and the
        angular velocity of the frame, both relative to the world and
        projected on the world axes (Pinocchio's ``LOCAL_WORLD_ALIGNED``).
        Columns in ``ydot`` order (arm joints, then vehicle ``v_b, w_b``).

        Returns:
            Read-only array of shape (6, n), computed once per state.
        """
        J = self._jacobians.get(frame)  # cached under the name or index given
        if J is None:
            fid = self._resolved.get(frame) if type(frame) is int or type(frame) is str else None
            if fid is None:
                fid = self.frame_id(frame)
                if type(frame) is int or type(frame) is str:
                    self._resolved[frame] = fid
            J = pin.getFrameJacobian(self.model, self.data, fid, _LOCAL_WORLD_ALIGNED)
            if self._columns is not None:
                J = J.take(self._columns, axis=1)
            J.setflags(write=False)  # a new array either way
            self._jacobians[frame] = J
        return J

    # --- state -----------------------------------------------------------------

    @property
    def configuration(self) -> NDArray[np.float64]:
        """Pinocchio configuration vector, shape (nq,) (a copy)."""
        return self._q.copy()

    @property
    def q(self) -> NDArray[np.float64]:
        """Arm joint positions [rad or m], shape (l,) (a copy)."""
        return self._q[self._base_nq :].copy()

    def set_configuration(self, configuration: ArrayLike) -> None:
        """Set the state from a Pinocchio configuration vector and update the kinematics.

        Args:
            configuration: shape (nq,). With a vehicle: ``[x y z qx qy qz qw,
                q_arm]``, the quaternion of unit norm (within 1e-6; it is
                renormalized).

        Raises:
            StateError: wrong shape, a non-finite entry, or a quaternion that
                is not of unit norm.
        """
        q = self._configuration_vector(configuration)
        if self._floating:
            quaternion = q[3:7]
            norm = math.sqrt(float(quaternion.dot(quaternion)))  # np.linalg.norm's own formula
            if abs(norm - 1.0) > _QUATERNION_TOLERANCE:
                raise StateError(
                    f"{self.name}: configuration[3:7] is the vehicle quaternion (x, y, z, w) "
                    f"and must have unit norm; got norm {norm!r}"
                )
            if norm != 1.0:  # x / 1.0 is x: nothing to renormalize
                q[3:7] /= norm
        self._q = q
        self._on_configuration()
        self._update_kinematics()

    def velocity_to_pinocchio(self, ydot: ArrayLike) -> NDArray[np.float64]:
        """Convert ``ydot = [qdot; v_b; w_b]`` to Pinocchio's ``v = [v_b; w_b; qdot]``."""
        ydot_arr = self._vector(ydot, self.n, "ydot")
        if not self._floating:
            return ydot_arr
        return np.concatenate((ydot_arr[self.n_arm :], ydot_arr[: self.n_arm]))

    def velocity_from_pinocchio(self, v: ArrayLike) -> NDArray[np.float64]:
        """Convert Pinocchio's ``v = [v_b; w_b; qdot]`` to ``ydot = [qdot; v_b; w_b]``."""
        v_arr = self._vector(v, self.n, "v")
        if not self._floating:
            return v_arr
        return np.concatenate((v_arr[6:], v_arr[:6]))

    def integrate(self, ydot: ArrayLike, dt: float = 1.0) -> NDArray[np.float64]:
        """Configuration reached by applying ``ydot`` during ``dt``, on the manifold.

        ``pin.integrate``: the vehicle pose moves by the exponential map of
        the body twist ``(v_b, w_b) dt`` (exact for a twist constant during
        ``dt``), the joints by ``qdot dt``. The state is not changed.

        Args:
            ydot: control vector, shape (n,).
            dt: time step [s]; any finite value (negative integrates backwards).

        Returns:
            Pinocchio configuration vector, shape (nq,).

        Raises:
            StateError: wrong shape or non-finite ``ydot`` or ``dt``.
        """
        if not np.isfinite(dt):
            raise StateError(f"{self.name}: dt must be finite, got {dt!r}")
        v = self.velocity_to_pinocchio(ydot)
        return pin.integrate(self.model, self._q, v * float(dt))

    def integrate_inplace(self, ydot: ArrayLike, dt: float) -> None:
        """Apply ``ydot`` during ``dt`` [s] and update the state and kinematics."""
        self._q = self.integrate(ydot, dt)
        self._on_configuration()
        self._update_kinematics()

    def copy(self) -> RobotModel:
        """A new robot sharing the (immutable) model, with its own data and state."""
        other = object.__new__(type(self))
        other.__dict__.update(self.__dict__)
        other.data = self.model.createData()
        other._q = self._q.copy()
        other._placements = {}
        other._jacobians = {}
        other._poses = {}
        other._update_kinematics()
        return other

    # --- internals ---------------------------------------------------------------

    def _configuration_vector(self, configuration: ArrayLike) -> NDArray[np.float64]:
        """A new float64 copy of a configuration, checked as :meth:`_vector` checks it.

        A float64 ndarray of shape (nq,) with finite entries (one sum tells:
        NaN and infinities propagate through it; summed as Python floats, a
        fifth of a numpy reduction's cost on a few entries) is copied at
        once; anything else, or a sum that overflows, goes through
        :meth:`_vector`, which names the bad entry.
        """
        if (
            type(configuration) is np.ndarray
            and configuration.dtype == _FLOAT
            and configuration.shape == self._nq_shape
            and math.isfinite(sum(configuration.tolist()))
        ):
            return configuration.copy()
        return self._vector(configuration, self.model.nq, "configuration")

    def _vector(self, value: ArrayLike, size: int, field: str) -> NDArray[np.float64]:
        try:
            arr = np.array(value, dtype=float).reshape(-1) if np.ndim(value) <= 1 else None
        except (TypeError, ValueError) as exc:
            raise StateError(f"{self.name}: {field} must be numbers: {exc}") from None
        if arr is None or arr.shape != (size,):
            raise StateError(
                f"{self.name}: {field} must have shape ({size},); got shape {np.shape(value)}"
            )
        bad = ~np.isfinite(arr)
        if bad.any():
            index = int(np.flatnonzero(bad)[0])
            raise StateError(
                f"{self.name}: {field}[{index}] is {float(arr[index])!r}, expected a finite number"
            )
        return arr

    def _on_configuration(self) -> None:
        """Hook: the configuration changed (subclasses refresh derived state)."""

    def _update_kinematics(self) -> None:
        pin.computeJointJacobians(self.model, self.data, self._q)
        pin.updateFramePlacements(self.model, self.data)
        self._jacobians.clear()
        self._poses.clear()

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.name!r}, l={self.n_arm}, n={self.n})"
