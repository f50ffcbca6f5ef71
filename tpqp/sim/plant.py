r"""Plant models: what the robot does with the velocity a backend commands.

A control step ``k`` (period ``dt``) sends the command ``ydot_cmd = [qdot_cmd;
v_cmd]`` (``v = [v_b; w_b]``, the vehicle twist in vehicle axes) to the
plant, which returns the velocity the robot actually moves with during the
step (held constant over it, integrated on the configuration manifold by the
simulation). Two plants:

- :class:`IdealPlant` (``"ideal"``, the default): every commanded velocity is
  applied exactly, up to the actuator saturation of the simulation.
- :class:`VehicleLagPlant` (``"vehicle-lag"``): a sluggish vehicle in a
  current, and an arm that tracks its joint velocities quickly.

**Vehicle** (per axis ``i`` of ``[v_b; w_b]``): a first-order velocity loop
relative to the water with time constant ``tau_i`` and an acceleration
(thrust) limit ``a_i``,

.. math::

    \dot v_i = \mathrm{clip}\big((v_{cmd,i} - v_i) / \tau_i,\, -a_i,\, a_i\big),

discretized exactly for a command held over the step (zero-order hold),
then limited:

.. math::

    v_{i,k+1} = v_{i,k} + \mathrm{clip}\big((v_{cmd,i} - v_{i,k})(1 - e^{-dt/\tau_i}),
    \, -a_i dt,\, a_i dt\big)

(without the limit, ``v_k = v_cmd (1 - e^{-k dt / tau})`` from rest for a
constant command: the sampled step response). The vehicle moves during step
``k`` with the velocity it reached, ``v_{k+1}``, plus the current.

**Current**: a world-frame water velocity ``c_k = c_0 + w_k`` (linear only)
with ``w`` a seeded Ornstein-Uhlenbeck walk of correlation time ``T`` and
stationary standard deviation ``s`` per axis, exact in discrete time,

.. math::

    w_{k+1} = \phi w_k + s \sqrt{1 - \phi^2}\, n_k,\quad \phi = e^{-dt/T},
    \quad n_k \sim N(0, I_3), \quad w_0 = 0.

It adds ``wRb^T c_k`` to the vehicle's linear velocity over ground (vehicle
axes): what a Doppler velocity log measures, the *measured* vehicle velocity
``v_m = v_{k+1} + [wRb^T c_k; 0]``.

**Arm** (per joint ``j``): a first-order joint-velocity loop with time
constant ``tau_q`` (exact discretization as above, no acceleration limit),
``qdot_{k+1} = qdot_k + (qdot_cmd - qdot_k)(1 - e^{-dt/tau_q})``; the arm
moves with ``qdot_{k+1}`` during the step. ``tau_q = 0`` tracks exactly.

Every random number comes from ``numpy.random.default_rng(seed)``: a plant
is deterministic for a seed, and :meth:`Plant.reset` restarts it.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..exceptions import TpqpError

__all__ = ["PLANTS", "IdealPlant", "Plant", "VehicleLagPlant", "make_plant"]


class Plant:
    """Base class: turns commanded velocities into applied ones, one step at a time.

    The simulation calls :meth:`reset` once per run, then, every step,
    :meth:`vehicle` with the vehicle command (it returns the measured vehicle
    velocity, what the vehicle does during the step) and :meth:`arm` with
    the arm command (it returns the applied joint velocities).
    """

    #: the plant's name (``"ideal"``, ``"vehicle-lag"``)
    name = "plant"

    def reset(self, robot: Any, seed: int = 0) -> None:  # noqa: B027 - optional hook
        """Restart the plant at rest for ``robot``; random draws restart from ``seed``."""

    def vehicle(self, robot: Any, command: NDArray[np.float64], dt: float) -> NDArray[np.float64]:
        """Advance the vehicle one step under ``command`` (shape (6,), ``[v_b; w_b]``).

        Returns:
            The measured vehicle velocity over ground during the step, shape
            (6,), vehicle axes [m/s, rad/s].
        """
        return np.array(command, dtype=float)

    def arm(self, command: NDArray[np.float64], dt: float) -> NDArray[np.float64]:
        """Advance the arm one step under ``command`` (shape (l,)); return the applied qdot."""
        return np.array(command, dtype=float)

    def describe(self) -> dict[str, Any]:
        """The plant's parameters (for records and reports)."""
        return {"plant": self.name}


class IdealPlant(Plant):
    """Every commanded velocity is applied exactly (the simulation saturates it)."""

    name = "ideal"


def _per_axis(value: ArrayLike, size: int, what: str, allow_zero: bool) -> NDArray[np.float64]:
    try:
        arr = np.array(np.broadcast_to(np.asarray(value, dtype=float), (size,)))
    except (TypeError, ValueError):
        raise TpqpError(
            f"vehicle-lag plant: {what} must be a number or {size} numbers, got {value!r}"
        ) from None
    ok = (arr >= 0.0) if allow_zero else (arr > 0.0)
    bad = ~(ok & ~np.isnan(arr))
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        sign = ">= 0" if allow_zero else "> 0"
        raise TpqpError(f"vehicle-lag plant: {what}[{i}] is {float(arr[i])!r}, expected {sign}")
    return arr


class VehicleLagPlant(Plant):
    """A sluggish vehicle in a current, and a quick arm (equations in the module docstring).

    Args:
        tau: vehicle time constants per axis of ``[v_b; w_b]`` [s], scalar or
            shape (6,); > 0.
        acceleration: vehicle acceleration limits per axis [m/s^2, rad/s^2],
            scalar or shape (6,); > 0 (``inf``: none).
        current: constant world-frame current ``c_0`` [m/s], shape (3,).
        current_std: stationary standard deviation ``s`` of the random walk
            per axis [m/s], scalar or shape (3,); >= 0 (0: constant current).
        current_time: correlation time ``T`` of the walk [s]; > 0.
        arm_tau: joint-velocity time constant ``tau_q`` [s]; >= 0 (0: exact).

    Raises:
        TpqpError: a parameter of the wrong size or sign; the message names it.
    """

    name = "vehicle-lag"

    def __init__(
        self,
        tau: ArrayLike = (1.0, 1.2, 1.5, 0.5, 0.5, 2.0),
        acceleration: ArrayLike = (0.3, 0.3, 0.2, 0.5, 0.5, 0.3),
        current: ArrayLike = (0.03, -0.02, 0.0),
        current_std: ArrayLike = 0.01,
        current_time: float = 20.0,
        arm_tau: float = 0.02,
    ) -> None:
        self.tau = _per_axis(tau, 6, "tau", allow_zero=False)
        if not np.isfinite(self.tau).all():
            raise TpqpError(f"vehicle-lag plant: tau must be finite, got {tau!r}")
        self.acceleration = _per_axis(acceleration, 6, "acceleration", allow_zero=False)
        try:
            current_arr = np.array(current, dtype=float)
        except (TypeError, ValueError):
            raise TpqpError(
                f"vehicle-lag plant: current must be 3 numbers, got {current!r}"
            ) from None
        if current_arr.shape != (3,) or not np.isfinite(current_arr).all():
            raise TpqpError(
                f"vehicle-lag plant: current must be 3 finite numbers [m/s], got {current!r}"
            )
        self.current = current_arr
        self.current_std = _per_axis(current_std, 3, "current_std", allow_zero=True)
        self.current_time = float(_per_axis(current_time, 1, "current_time", False)[0])
        self.arm_tau = float(_per_axis(arm_tau, 1, "arm_tau", allow_zero=True)[0])
        if not (np.isfinite(self.current_std).all() and math.isfinite(self.arm_tau)):
            raise TpqpError("vehicle-lag plant: current_std and arm_tau must be finite")
        self.reset(None, 0)

    def reset(self, robot: Any, seed: int = 0) -> None:
        """Restart at rest: zero vehicle and joint velocities, the current's walk at 0.

        Random draws restart from ``seed``.
        """
        self.rng = np.random.default_rng(seed)
        self.velocity = np.zeros(6)  # water-relative vehicle velocity, vehicle axes
        self.walk = np.zeros(3)
        self.joint_velocity: NDArray[np.float64] | None = None
        self._robot = robot

    def water_current(self) -> NDArray[np.float64]:
        """The current ``c_k`` of the coming step, world frame [m/s], shape (3,)."""
        return self.current + self.walk

    def vehicle(self, robot: Any, command: NDArray[np.float64], dt: float) -> NDArray[np.float64]:
        """Advance the lagged vehicle one step under ``command`` (shape (6,), ``[v_b; w_b]``).

        The water-relative velocity follows the command through the first-order lag,
        its change clipped to the acceleration limits; the current's random walk
        then advances one step.

        Returns:
            The measured vehicle velocity over ground during the step (the
            water-relative velocity plus the current in vehicle axes), shape (6,).
        """
        step = (np.asarray(command, dtype=float) - self.velocity) * -np.expm1(-dt / self.tau)
        limit = self.acceleration * dt
        self.velocity = self.velocity + np.clip(step, -limit, limit)
        current = self.water_current()
        phi = math.exp(-dt / self.current_time)
        noise = self.rng.standard_normal(3)
        self.walk = phi * self.walk + self.current_std * math.sqrt(1.0 - phi * phi) * noise
        measured = self.velocity.copy()
        measured[:3] += robot.vehicle_rotation.T @ current
        return measured

    def arm(self, command: NDArray[np.float64], dt: float) -> NDArray[np.float64]:
        """Advance the joint-velocity lag one step under ``command`` (exact if ``arm_tau`` is 0).

        Returns:
            The applied joint velocities, shape (l,).
        """
        command = np.asarray(command, dtype=float)
        if self.joint_velocity is None:
            self.joint_velocity = np.zeros(command.shape[0])
        if self.arm_tau == 0.0:
            self.joint_velocity = command.copy()
        else:
            gain = -math.expm1(-dt / self.arm_tau)
            self.joint_velocity = self.joint_velocity + (command - self.joint_velocity) * gain
        return self.joint_velocity.copy()

    def describe(self) -> dict[str, Any]:
        """The plant's name and parameters (for records and reports)."""
        return {
            "plant": self.name,
            "tau": self.tau.tolist(),
            "acceleration": self.acceleration.tolist(),
            "current": self.current.tolist(),
            "current_std": self.current_std.tolist(),
            "current_time": self.current_time,
            "arm_tau": self.arm_tau,
        }


#: plant name -> class
PLANTS: dict[str, type[Plant]] = {"ideal": IdealPlant, "vehicle-lag": VehicleLagPlant}


def make_plant(plant: str | Plant | None, **parameters: Any) -> Plant:
    """A :class:`Plant` from a name of :data:`PLANTS` (with ``parameters``), or the plant itself.

    Raises:
        TpqpError: unknown name (the message lists the known ones), or
            parameters given with a Plant object.
    """
    if plant is None:
        plant = "ideal"
    if isinstance(plant, Plant):
        if parameters:
            raise TpqpError("give plant parameters to the Plant, not with a Plant object")
        return plant
    if not isinstance(plant, str) or plant not in PLANTS:
        raise TpqpError(f"unknown plant {plant!r}; known plants: {', '.join(PLANTS)}")
    try:
        return PLANTS[plant](**parameters)
    except TypeError as exc:
        raise TpqpError(f"plant {plant!r}: bad parameters {sorted(parameters)}: {exc}") from None
