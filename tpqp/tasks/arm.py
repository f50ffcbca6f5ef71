"""Arm tasks: joint limits, manipulability, preferred shape, arm fixed."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._util import check_vector
from .exceptions import TaskError
from .geometry import cross
from .robot import Robot
from .task import Category, EqualityTask, InequalityTask, VelocityTask

__all__ = ["JointLimitsTask", "ManipulabilityTask", "ArmShapeTask", "ArmFixedTask"]

_accumulate, _sum = np.add.accumulate, np.add.reduce
_UNLIMITED = 1e10  # |limit| above this is "no limit" (Pinocchio stores +-DBL_MAX)
_KERNELS = ("numba", "numpy")


def _joint_indices(task: Any, robot: Robot, joints: Sequence[str] | None) -> NDArray[np.intp]:
    if joints is None:
        return np.arange(robot.n_arm)
    names = list(robot.joint_names)
    indices = []
    for joint in joints:
        if joint not in names:
            raise TaskError(
                f"{task._label()}: robot {robot.name!r} has no arm joint {joint!r}; "
                f"its joints are {names}"
            )
        indices.append(names.index(joint))
    if len(set(indices)) != len(indices):
        raise TaskError(f"{task._label()}: joints {list(joints)} has duplicates")
    if not indices:
        raise TaskError(f"{task._label()}: joints is empty")
    return np.array(indices, dtype=np.intp)


def _all_joints(indices: NDArray[np.intp], robot: Robot) -> bool:
    """Whether ``indices`` are the arm joints in order (``q[indices]`` is ``q``)."""
    return indices.size == robot.n_arm and bool((indices == np.arange(robot.n_arm)).all())


def _selection(indices: NDArray[np.intp], n: int) -> NDArray[np.float64]:
    J = np.zeros((indices.size, n))
    J[np.arange(indices.size), indices] = 1.0
    J.flags.writeable = False
    return J


class JointLimitsTask(InequalityTask):
    """Joint limits: ``q_min <= q_i <= q_max`` for every limited joint [I, safety].

    One row per joint with both thresholds (the activation is the bell of
    the nearer limit), ``J = [e_i^T, 0]``. The limits are the robot's URDF
    limits shrunk by ``margin``; joints without limits get no row.

    Args:
        band: activation band [rad] (scalar or per joint).
        margin: distance [rad] kept from the URDF limits, >= 0.
        joints: names of the joints to limit (default: every limited joint).
        **kwargs: ``gain``, ``max_rate`` [rad/s], ``category``, ``name``.

    Raises:
        TaskError: ``band <= 0``, ``margin < 0``, an unknown joint, or a
            joint range narrower than ``2 (band + margin)``.
    """

    default_category = Category.SAFETY
    default_name = "joint limits"

    def __init__(
        self,
        band: ArrayLike = 0.1,
        *,
        margin: float = 0.0,
        joints: Sequence[str] | None = None,
        **kwargs: Any,
    ) -> None:
        super().__init__(minimum=None, maximum=None, band=band, **kwargs)
        margin = float(margin)
        if not (np.isfinite(margin) and margin >= 0.0):
            raise TaskError(f"{self._label()}: margin must be finite and >= 0, got {margin!r}")
        self.margin = margin
        self.joints = None if joints is None else list(joints)
        self._joint_band = np.asarray(band, dtype=float)

    def _bind(self, robot: Robot) -> None:
        indices = _joint_indices(self, robot, self.joints)
        lower = np.asarray(robot.joint_lower)[indices]
        upper = np.asarray(robot.joint_upper)[indices]
        limited = (np.abs(lower) < _UNLIMITED) | (np.abs(upper) < _UNLIMITED)
        if self.joints is not None and not limited.all():
            name = self.joints[int(np.flatnonzero(~limited)[0])]
            raise TaskError(f"{self._label()}: joint {name!r} has no limits")
        self._indices = indices[limited]
        self._all_joints = _all_joints(self._indices, robot)
        self._minimum_spec = np.where(np.abs(lower) < _UNLIMITED, lower + self.margin, -np.inf)[
            limited
        ]
        self._maximum_spec = np.where(np.abs(upper) < _UNLIMITED, upper - self.margin, np.inf)[
            limited
        ]
        band = self._joint_band
        if band.ndim == 1:
            if band.shape[0] != indices.size:
                raise TaskError(
                    f"{self._label()}: band has {band.shape[0]} entries for {indices.size} joints"
                )
            band = band[limited]
        self._band_spec = band
        self._m = None
        self._set_thresholds(self._indices.size)
        self._J = _selection(self._indices, robot.n)

    def _evaluate(self, robot: Robot) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        q = robot.q  # a new array: no need to gather every joint into another one
        return (q if self._all_joints else q[self._indices]), self._J


class ManipulabilityTask(InequalityTask):
    """Arm manipulability ``mu(q) >= minimum`` [I, prerequisite].

    ``mu = sqrt(det(J J^T))`` of the arm's tool Jacobian ``J`` (the arm
    columns of the frame Jacobian, rows as chosen), i.e. the product of its
    singular values; when ``J`` has more rows than joints (e.g. 6 rows and a
    4-joint arm) this is ``sqrt(det(J^T J))``. ``mu`` depends on ``q`` only
    (the vehicle pose rotates ``J``, which leaves ``mu`` unchanged), so the
    vehicle columns of its Jacobian are zero.

    The gradient is analytic: with ``J = U S V^T`` and
    ``G = U diag(prod_{i != k} s_i) V^T``,
    ``dmu/dq_j = <G, dJ/dq_j>``, where ``dJ/dq_j`` is the kinematic Hessian
    of a chain of 1-DoF joints (columns ``[J_v; J_w]`` at the tool point):
    ``d col_i / dq_j = [w_j x v_i; w_j x w_i]`` for ``j <= i`` and
    ``[w_i x v_j; 0]`` for ``j > i``; regrouped with triple products, the
    gradient costs O(l): ``dmu/dq_j = w_j . sum_{i >= j} (v_i x Gv_i + w_i x Gw_i)
    + v_j . sum_{i < j} (Gv_i x w_i)``. At a singularity (``mu = 0``) ``mu`` is
    not differentiable; the formula then gives a one-sided value.

    Args:
        minimum: threshold ``mu_min`` (units of ``mu``: m^r for ``r`` linear rows).
        band: activation band, same units.
        rows: ``"all"`` (6 rows), ``"linear"`` or ``"angular"`` (3 rows).
        frame: frame of the Jacobian (default: the robot's tool frame).
        kernel: ``"numba"`` (default) computes ``mu`` and its gradient in one
            compiled call (:func:`tpqp.tasks._kernels.manipulability_gradient`,
            compiled or loaded from numba's cache on the first evaluation),
            from a Householder QR of ``J`` where it is well conditioned
            (``G = mu (J^+)^T``, the same to round-off) and from its SVD
            near a singularity; ``"numpy"`` in numpy (the SVD), the reference
            the tests check it against.
        **kwargs: ``gain``, ``max_rate``, ``category``, ``name``.

    Raises:
        TaskError: ``band <= 0``, ``minimum < 0``, unknown ``rows`` or
            ``kernel``.
    """

    default_category = Category.PREREQUISITE
    default_name = "manipulability"
    _ROWS = {"all": slice(0, 6), "linear": slice(0, 3), "angular": slice(3, 6)}

    def __init__(
        self,
        minimum: float = 0.02,
        band: float = 0.02,
        *,
        rows: str = "all",
        frame: str | None = None,
        kernel: str = "numba",
        **kwargs: Any,
    ) -> None:
        super().__init__(minimum=minimum, band=band, **kwargs)
        if kernel not in _KERNELS:
            raise TaskError(
                f"{self._label()}: kernel must be one of {list(_KERNELS)}, got {kernel!r}"
            )
        self.kernel = kernel
        self._compiled: Any = None
        if not float(minimum) >= 0.0:
            raise TaskError(f"{self._label()}: minimum must be >= 0, got {minimum!r}")
        if rows not in self._ROWS:
            raise TaskError(
                f"{self._label()}: rows must be one of {list(self._ROWS)}, got {rows!r}"
            )
        self.rows = rows
        self.frame = frame

    def _bind(self, robot: Robot) -> None:
        self._fid = robot.frame_id(self.frame if self.frame is not None else robot.tool_frame)
        self._arm = robot.arm_columns
        self._check_rows(1)

    def manipulability(self, robot: Robot) -> float:
        """``mu`` at the robot's state."""
        return float(self.value(robot)[0])

    def _evaluate(self, robot: Robot) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        if self.kernel == "numba" and self._arm.start == 0:
            kernel = self._compiled
            if kernel is None:
                from ._kernels import manipulability_gradient  # numba: on first use only

                kernel = self._compiled = manipulability_gradient
            rows = self._ROWS[self.rows]
            J = np.zeros((1, robot.n))
            J6 = robot.frame_jacobian(self._fid)
            mu = kernel(J6, self._arm.stop, rows.start, rows.stop, J[0])
            return np.array((mu,)), J
        return self._evaluate_numpy(robot)

    def _evaluate_numpy(self, robot: Robot) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """:meth:`_evaluate` in numpy: the reference of the compiled kernel."""
        J6 = robot.frame_jacobian(self._fid)[:, self._arm]
        rows = self._ROWS[self.rows]
        Jr = J6[rows]
        U, s, Vt = np.linalg.svd(Jr, full_matrices=False)
        values = s.tolist()
        mu = math.prod(values)
        # coefficient of each singular value in d(prod s): the product of the others
        if values[-1] > 1e-9 * values[0]:
            others = mu / s
        else:  # (near-)singular: no division by a vanishing singular value
            prefix = np.concatenate(([1.0], np.cumprod(s[:-1])))
            others = prefix * np.concatenate((np.cumprod(s[::-1][:-1])[::-1], [1.0]))
        G = (U * others) @ Vt  # (r, l)

        # dmu/dq_j = sum_{r,i} G[r, i] dJ[r, i]/dq_j with the chain Hessian; the triple
        # products regroup it as w_j . sum_{i >= j} a_i + v_j . sum_{i < j} b_i, O(l)
        # (the ufuncs called directly: the ndarray methods cost a Python call each):
        Jv, Jw = J6[:3].T, J6[3:].T  # (l, 3): column i as row i
        l = Jv.shape[0]  # noqa: E741
        Gv = G[:3].T if rows.start == 0 else np.zeros((l, 3))
        Gw = G[-3:].T if rows.stop == 6 else np.zeros((l, 3))
        products = cross(np.concatenate((Jv, Jw, Gv)), np.concatenate((Gv, Gw, Jw)))
        a = products[:l] + products[l : 2 * l]  # from [w_j x v_i; w_j x w_i], j <= i
        b = products[2 * l :]  # from [w_i x v_j; 0], j > i
        a_from_j = _accumulate(a[::-1], axis=0)[::-1]  # sum over i >= j
        b_before_j = _accumulate(b, axis=0) - b  # sum over i < j
        gradient = _sum(Jw * a_from_j + Jv * b_before_j, axis=1)

        J = np.zeros((1, robot.n))
        J[0, self._arm] = gradient
        return np.array([mu]), J


class ArmShapeTask(EqualityTask):
    """Arm preferred shape: ``q_sel = q_preferred`` [E, optional].

    Args:
        preferred: preferred positions [rad], shape (len(joints),) (default
            joints: all).
        joints: names of the joints concerned (default: every arm joint).
        **kwargs: ``gain``, ``max_rate`` [rad/s], ``category``, ``name``.

    Raises:
        TaskError: ``preferred`` not finite or not the size of ``joints``.
    """

    default_category = Category.OPTIONAL
    default_name = "arm shape"

    def __init__(
        self, preferred: ArrayLike, *, joints: Sequence[str] | None = None, **kwargs: Any
    ) -> None:
        super().__init__(**kwargs)
        self.joints = None if joints is None else list(joints)
        self.set_goal(preferred)

    def set_goal(self, preferred: ArrayLike) -> None:
        """Set the preferred joint positions [rad]."""
        size = None if self.joints is None else len(self.joints)
        self.target = check_vector(preferred, "preferred", self._label(), size, error=TaskError)
        self._bound_model = None

    def _bind(self, robot: Robot) -> None:
        self._indices = _joint_indices(self, robot, self.joints)
        self._all_joints = _all_joints(self._indices, robot)
        if self.target.shape[0] != self._indices.size:
            raise TaskError(
                f"{self._label()}: preferred has {self.target.shape[0]} entries, robot "
                f"{robot.name!r} has {self._indices.size} arm joints"
            )
        self._J = _selection(self._indices, robot.n)

    def _evaluate(self, robot: Robot) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        q = robot.q  # a new array: no need to gather every joint into another one
        return (q if self._all_joints else q[self._indices]), self._J


class ArmFixedTask(VelocityTask):
    """Arm fixed: ``qdot = rate`` (default 0) [E, constraint].

    ``J = [I_l, 0]``. As an optimization objective rather than a constraint
    (categories: ``docs/maths/tasks.md``), pass ``category="optional"``.

    Args:
        rate: desired joint velocities [rad/s], scalar or shape (l,).
        **kwargs: ``max_rate``, ``category``, ``name``.
    """

    default_category = Category.CONSTRAINT
    default_name = "arm fixed"

    def _bind(self, robot: Robot) -> None:
        self._J = _selection(np.arange(robot.n_arm), robot.n)

    def _velocity_jacobian(self, robot: Robot) -> NDArray[np.float64]:
        return self._J
