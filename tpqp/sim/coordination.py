r"""The arm-vehicle coordination scheme: a second solve for the arm with the measured vehicle.

Simetti and Casalino's scheme for a vehicle that tracks velocity commands
slowly (TRIDENT; GRAAL-Lab/tpik's ``CoordinationArmVehicleSolver``): every
control step solves the hierarchy twice.

1. The full stack for ``ydot = [qdot; v]``; its vehicle part ``v`` is sent to
   the vehicle's velocity controller.
2. The vehicle's measured velocity ``v_m`` (what it actually does, current
   included) is a known input: every level ``k`` is transformed for the arm
   alone by removing the vehicle columns and moving their contribution to
   the right-hand side,

   .. math::

       J_k = [J_{k,q}\; J_{k,v}] \;\to\; J_{k,q},\qquad
       \bar{\dot x}_k \to \bar{\dot x}_k - J_{k,v} v_m,\qquad
       [l_k, u_k] \to [l_k - J_{k,v} v_m,\; u_k - J_{k,v} v_m],

   activations and hardness unchanged, except that a row whose arm part
   ``J_{k,q}`` is identically zero (a vehicle-only objective: altitude,
   attitude, vehicle position) gets activation 0: its residual is the
   constant ``xdot - J_v v_m`` whatever ``qdot`` is, so dropping it leaves
   every level's optimal set unchanged (and spares the solvers a zero row
   with a non-zero target). The arm-only hierarchy is solved by the same
   backend and its ``qdot`` is sent to the arm. The arm thus compensates
   what the vehicle did not do.

**Joint-velocity limits in the arm solve.** Alone, the arm can be near a
singularity that the vehicle's columns hid in the full problem (the
mission's arm is held at mid-range, two roll axes aligned, until it grasps);
a backend without damping (the QP family) then answers the arm-only level
with joint velocities of tens of rad/s. For backends that read bounds (every
backend but the analytic ``tp`` and ``icat``) the arm solve therefore starts
with a hard level ``-qdot_max <= qdot <= qdot_max`` (the plant's joint
velocity limits, :func:`joint_velocity_level`); the analytic cascades
have no hard bounds and rely on their regularization.

With an ideal plant (``v_m = v``), a backend that returns the lexicographic
minimum-norm solution (``tp`` on full activations, every ``hqp-*``) returns
the first solve's ``qdot`` again: ``(qdot, v)`` is optimal at every level of
the full problem, hence of its restriction to ``v = v_m``, and its ``qdot``
is the restriction's least-norm point. iCAT's regularization acts on the
singular values of each level's matrix, which differ between the full and
the arm-only problem, so it reproduces ``qdot`` only up to its bias.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from ..exceptions import TpqpError
from ..level import Level

__all__ = ["ANALYTIC_BACKENDS", "arm_levels", "joint_velocity_level"]

#: backends that read only ``J``, ``xdot`` and ``activation`` (no bounds, no hard levels)
ANALYTIC_BACKENDS = ("tp", "icat")


def joint_velocity_level(limits: NDArray[np.float64]) -> Level | None:
    """The hard level ``-limits <= qdot <= limits`` over the finite limits, or None.

    Args:
        limits: joint velocity limits [rad/s], shape (l,); ``inf``: none.
    """
    limits = np.asarray(limits, dtype=float)
    finite = np.flatnonzero(np.isfinite(limits))
    if finite.size == 0:
        return None
    J = np.eye(limits.shape[0])[finite]
    return Level(
        J, lower=-limits[finite], upper=limits[finite], hard=True, name="arm velocity limits"
    )


def arm_levels(
    levels: Sequence[Level],
    arm: slice,
    vehicle: slice,
    measured: NDArray[np.float64],
) -> list[Level]:
    """The arm-only hierarchy of step 2, given the measured vehicle velocity.

    Args:
        levels: the full hierarchy, every level of ``n = l + 6`` columns.
        arm: the columns of the arm joints in ``ydot`` (``robot.arm_columns``).
        vehicle: the columns of ``[v_b; w_b]`` (``robot.vehicle_columns``).
        measured: measured vehicle velocity ``v_m`` [m/s, rad/s], shape (6,).

    Returns:
        One level per given level, of ``l`` columns: ``J_q``, reference and
        bounds shifted by ``-J_v v_m``, rows with ``J_q = 0`` at activation 0.

    Raises:
        TpqpError: ``measured`` of the wrong shape or not finite.
    """
    v_m = np.asarray(measured, dtype=float)
    width = len(range(*vehicle.indices(levels[0].n)))
    if v_m.shape != (width,) or not np.isfinite(v_m).all():
        raise TpqpError(
            f"coordination: measured vehicle velocity must be {width} finite numbers, "
            f"got {measured!r}"
        )
    out = []
    for level in levels:
        shift = level.J[:, vehicle] @ v_m
        J_q = level.J[:, arm]
        activation = np.where(np.any(J_q != 0.0, axis=1), level.activation, 0.0)
        out.append(
            Level(
                J_q,
                level.xdot - shift,
                activation,
                level.lower - shift,
                level.upper - shift,
                hard=level.hard,
                name=level.name,
            )
        )
    return out
