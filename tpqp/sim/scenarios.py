"""Named, seeded vehicle-arm scenarios: a robot, a priority stack, a start, goals, a horizon.

A :class:`Scenario` is everything one closed-loop run needs except the
backend: the robot (its state set to the start), the task stack with its
priorities (and actions), the goals, the horizon and ``dt``, the action
switches, and the errors that say whether the run converged. Scenarios hold
state (the robot's configuration, the action manager's current action), so
each run builds its own with :func:`make_scenario`; two calls with the same
name and seed give identical scenarios.

The catalogue (:func:`scenario_names`), each on the 7-joint arm
(``uvms-*``) and the 4-joint arm (``uvms4-*``):

- ``reach``: grasp an object near the seafloor with the full stack of
  ``docs/maths/tasks.md``: safety (joint limits, minimum altitude), prerequisite (horizontal
  attitude, manipulability), action-defining (tool position and
  orientation), optional (vehicle alignment, arm preferred shape), minimum
  velocity.
- ``navigate``: the vehicle to a waypoint and heading, starting tilted
  beyond the horizontal-attitude threshold (that prerequisite switches on,
  then off), altitude kept, arm held.
- ``navigate-grasp``: navigate to a stand-off point, then switch to the
  grasp action when the vehicle is within 0.3 m of it (or at 12 s at the
  latest), with a 2 s raised-cosine transition.
- ``singular``: the vehicle is held (station keeping is the top equality
  objective) and the arm starts stretched: elbow nearly straight, slew and
  upper-arm roll aligned, wrist pitch at 0 (two aligned roll axes). The
  goal (a tool position: the shoulder swung forward, the elbow folded)
  makes the arm fold out of it, starting along the singular direction.
- ``joint-limits``: the shoulder starts inside its joint-limit band and the
  goal pushes it further: it is the tool pose of a configuration beyond the
  limit, so the vehicle has to make up what the joint may not do.
- ``random``: a random reachable goal (the tool pose of a random
  configuration inside every safety objective; the tool position only on
  the 4-joint arm, which cannot orient the tool without tilting the
  vehicle) from a random start, for Monte-Carlo runs over seeds.

- ``navigate-grasp-current`` and ``reach-current``: the same missions with
  the ``"vehicle-lag"`` plant (:class:`tpqp.sim.VehicleLagPlant`: a sluggish
  vehicle, time constants 0.5-2 s, thrust limits) in a current of 0.058 m/s
  (``(0.05, -0.03, 0)`` plus a seeded random walk of 0.015 m/s, correlation
  time 20 s). Not in the benchmark's default run.

and, when ``example-robot-data`` is installed (``tpqp[example-robots]``),
``arm-reach``: a fixed-base Panda reaching a pose of a random reference
configuration with joint limits, manipulability, tool pose and minimum
velocity. :func:`available_scenarios` lists only what can run here.

Goals are the tool poses of reference configurations that satisfy every
safety objective, so every scenario's goal is reachable by construction.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .. import tasks
from .._util import module_available
from ..exceptions import TpqpError

__all__ = [
    "ActionSwitch",
    "ErrorMeasure",
    "Scenario",
    "ScenarioNotFound",
    "available_scenarios",
    "make_scenario",
    "scenario_names",
    "describe_scenarios",
]

#: seafloor depth of every UVMS scenario [m] (world z up)
SEAFLOOR_Z = -25.0
#: minimum altitude of the vehicle frame above the seafloor [m], and its band
MIN_ALTITUDE, ALTITUDE_BAND = 1.5, 0.5
#: horizontal-attitude threshold [rad] and band
MAX_TILT, TILT_BAND = 0.1, 0.05
#: joint-limit band [rad]
JOINT_BAND = 0.1
#: convergence thresholds: tool position [m], tool orientation [rad], vehicle position [m]
TOOL_POSITION_TOL, TOOL_ORIENTATION_TOL, VEHICLE_POSITION_TOL = 0.01, 0.02, 0.05
#: how far a safety objective may be crossed before a test calls it violated
SAFETY_TOL = {"joint limits": 0.01, "altitude": 0.02, "horizontal attitude": 0.01}


class ScenarioNotFound(TpqpError):
    """Unknown scenario name, or a scenario whose robot is not installed."""


@dataclass(frozen=True)
class ErrorMeasure:
    """An error a scenario converges on (tool position error, vehicle error, ...).

    Attributes:
        name: e.g. ``"tool position"``.
        function: ``robot -> error`` (a norm, >= 0) at the robot's state.
        threshold: converged when the error stays below it.
        unit: ``"m"`` or ``"rad"``.
        after_action: the error counts only once this action is running
            (e.g. the tool error of a grasp that follows navigation); None
            for always.
    """

    name: str
    function: Callable[[Any], float]
    threshold: float
    unit: str = "m"
    after_action: str | None = None


@dataclass(frozen=True)
class ActionSwitch:
    """Switch to ``action`` when ``when(robot, t)`` first holds, or at ``latest`` [s].

    Attributes:
        action: name of the action of the scenario's :class:`tpqp.tasks.ActionManager`.
        when: trigger condition (None: only the time ``latest``).
        latest: time [s] by which the switch happens anyway (None: never).
        earliest: no switch before this time [s].
    """

    action: str
    when: Callable[[Any, float], bool] | None = None
    latest: float | None = None
    earliest: float = 0.0

    def due(self, robot: Any, t: float) -> bool:
        """Whether the switch happens at time ``t``."""
        if t < self.earliest:
            return False
        if self.latest is not None and t >= self.latest - 1e-12:
            return True
        return self.when is not None and bool(self.when(robot, t))


@dataclass
class Scenario:
    """One closed-loop run's robot, tasks, start, goals, horizon and ``dt``.

    Attributes:
        name: catalogue name (``"uvms-reach"``).
        description: one line.
        seed: the seed it was built with.
        robot: the robot, its state at the start.
        stack: the :class:`tpqp.tasks.PriorityStack` (with its actions, if any).
        initial: the start configuration (Pinocchio's ``q`` vector).
        dt: control period [s].
        horizon: run length [s].
        errors: what the run converges on.
        safety: names of the tasks whose objective must never be crossed.
        switches: action switches, in order.
        goals: named goal values, for plots and notes (tool position, ...).
        reference: the configuration whose tool pose is the goal, if any.
        plant: the plant :func:`tpqp.sim.simulate` uses unless told otherwise
            (a name of :data:`tpqp.sim.PLANTS`).
        plant_parameters: keyword arguments of that plant.
    """

    name: str
    description: str
    seed: int
    robot: Any
    stack: Any
    initial: NDArray[np.float64]
    dt: float
    horizon: float
    errors: list[ErrorMeasure]
    safety: tuple[str, ...]
    switches: list[ActionSwitch] = field(default_factory=list)
    goals: dict[str, NDArray[np.float64]] = field(default_factory=dict)
    reference: NDArray[np.float64] | None = None
    plant: str = "ideal"
    plant_parameters: dict[str, Any] = field(default_factory=dict)

    @property
    def steps(self) -> int:
        """Number of control steps of the horizon."""
        return int(round(self.horizon / self.dt))

    @property
    def actions(self) -> Any:
        """The stack's :class:`tpqp.tasks.ActionManager`, or None."""
        return self.stack.actions

    def reset(self) -> None:
        """Put the robot back at the start configuration."""
        self.robot.set_configuration(self.initial)

    def __repr__(self) -> str:
        return (
            f"Scenario({self.name!r}, seed={self.seed}, n={self.robot.n}, "
            f"{len(self.stack.groups)} levels, dt={self.dt:g} s, horizon={self.horizon:g} s)"
        )


# --- error measures ------------------------------------------------------------------


def _tool_position_error(goal: NDArray[np.float64]) -> Callable[[Any], float]:
    def error(robot: Any) -> float:
        return float(np.linalg.norm(robot.frame_pose(robot.tool_frame)[1] - goal))

    return error


def _tool_orientation_error(goal: NDArray[np.float64]) -> Callable[[Any], float]:
    import pinocchio as pin  # the robot extra: only a scenario's robot calls this

    def error(robot: Any) -> float:
        """The angle of the rotation from the goal to the tool orientation [rad]."""
        R = robot.frame_pose(robot.tool_frame)[0]
        return float(np.linalg.norm(pin.log3(goal.T @ R)))

    return error


def _vehicle_position_error(goal: NDArray[np.float64]) -> Callable[[Any], float]:
    def error(robot: Any) -> float:
        return float(np.linalg.norm(robot.vehicle_position - goal))

    return error


def _heading_error(goal: float) -> Callable[[Any], float]:
    def error(robot: Any) -> float:
        return abs(math.remainder(float(robot.eta[5]) - goal, 2.0 * math.pi))

    return error


def _tool_errors(
    robot: Any, reference: NDArray[np.float64], orientation: bool = True, after: str | None = None
) -> tuple[list[ErrorMeasure], dict[str, NDArray[np.float64]]]:
    """Tool pose errors to the tool pose of ``reference`` (the robot's state is restored)."""
    current = robot.configuration.copy()
    robot.set_configuration(reference)
    R, p = robot.frame_pose(robot.tool_frame)
    R, p = R.copy(), p.copy()
    robot.set_configuration(current)
    position = ErrorMeasure(
        "tool position", _tool_position_error(p), TOOL_POSITION_TOL, "m", after
    )
    errors = [position]
    if orientation:
        errors.append(
            ErrorMeasure(
                "tool orientation", _tool_orientation_error(R), TOOL_ORIENTATION_TOL, "rad", after
            )
        )
    return errors, {"tool position": p, "tool rotation": R}


# --- building blocks -----------------------------------------------------------------


def _uvms(variant: str) -> Any:
    from ..robots import load_uvms  # Pinocchio: the catalogue is listed without it

    return load_uvms(variant)


def _mid(robot: Any) -> NDArray[np.float64]:
    return 0.5 * (robot.joint_lower + robot.joint_upper)


def _safe_joints(robot: Any, rng: np.random.Generator, margin: float) -> NDArray[np.float64]:
    """Joint positions uniform within the limits shrunk by ``margin`` each side."""
    lower = robot.joint_lower + margin
    upper = robot.joint_upper - margin
    return rng.uniform(lower, upper)


def _safety_tasks() -> tuple[Any, Any]:
    joint_limits = tasks.JointLimitsTask(band=JOINT_BAND, gain=1.0, name="joint limits")
    altitude = tasks.AltitudeTask(
        [0.0, 0.0, SEAFLOOR_Z], minimum=MIN_ALTITUDE, band=ALTITUDE_BAND, gain=1.0,
        max_rate=0.3, name="altitude",
    )  # fmt: skip
    return joint_limits, altitude


def _attitude() -> Any:
    return tasks.HorizontalAttitudeTask(
        maximum=MAX_TILT, band=TILT_BAND, gain=1.0, max_rate=0.2, name="horizontal attitude"
    )


def _tool_tasks(
    goals: dict[str, NDArray[np.float64]], orientation: bool = True
) -> list[tasks.Task]:
    out: list[tasks.Task] = [
        tasks.ToolPositionTask(
            goals["tool position"], gain=1.0, max_rate=0.2, name="tool position"
        )
    ]
    if orientation:
        out.append(
            tasks.ToolOrientationTask(
                goals["tool rotation"], gain=1.0, max_rate=0.3, name="tool orientation"
            )
        )
    return out


def _manipulability(variant: str) -> Any:
    # mu is the product of the 6 (or 4) singular values of the arm's tool
    # Jacobian: small numbers; these thresholds sit well below the values of
    # comfortable configurations and above the stretched ones.
    minimum = 0.004 if variant == "uvms7" else 0.001
    return tasks.ManipulabilityTask(
        minimum=minimum, band=minimum, rows="all" if variant == "uvms7" else "linear",
        gain=1.0, max_rate=0.05, name="manipulability",
    )  # fmt: skip


# --- the catalogue ---------------------------------------------------------------------


def _reach(variant: str, seed: int) -> Scenario:
    robot = _uvms(variant)
    rng = np.random.default_rng(seed)
    n_arm = robot.n_arm
    q0 = _mid(robot) + rng.uniform(-0.05, 0.05, n_arm)
    eta0 = np.array([0.0, 0.0, -22.0, 0.04, -0.03, 0.2])
    eta0[:3] += rng.uniform(-0.1, 0.1, 3)
    # the object: the tool pose of a folded configuration with the vehicle
    # 1.5 m away and at 1.9 m altitude (inside the altitude band: that
    # objective partly active at the goal)
    q_ref = _mid(robot) + rng.uniform(-0.3, 0.3, n_arm)
    eta_ref = np.array([1.2, 0.8, SEAFLOOR_Z + 1.9, 0.0, 0.0, 0.6])
    reference = robot.to_configuration(eta_ref, q_ref)
    robot.set_state(eta0, q0)
    errors, goals = _tool_errors(robot, reference)
    joint_limits, altitude = _safety_tasks()
    attitude = _attitude()
    tool = _tool_tasks(goals)
    alignment = tasks.VehicleAlignmentTask(
        goals["tool position"], maximum=0.2, band=0.1, gain=0.5, max_rate=0.2,
        name="vehicle alignment",
    )  # fmt: skip
    shape = tasks.ArmShapeTask(_mid(robot), gain=0.2, max_rate=0.2, name="arm shape")
    stack = tasks.PriorityStack(
        [
            [joint_limits],
            [altitude],
            [attitude],
            [_manipulability(variant)],
            tool,
            [alignment],
            [shape],
            [tasks.MinimumVelocityTask(name="minimum velocity")],
        ],
        robot=robot,
    )
    return Scenario(
        name="", description="grasp an object near the seafloor with the full UVMS stack",
        seed=seed, robot=robot, stack=stack, initial=robot.configuration.copy(), dt=0.05,
        horizon=20.0, errors=errors, safety=("joint limits", "altitude", "horizontal attitude"),
        goals=goals, reference=reference,
    )  # fmt: skip


def _navigate(variant: str, seed: int) -> Scenario:
    robot = _uvms(variant)
    rng = np.random.default_rng(seed)
    q0 = _mid(robot)
    eta0 = np.array([0.0, 0.0, -21.5, 0.12, -0.08, 0.0])  # tilted 0.144 rad > 0.1
    waypoint = np.array([4.0, -2.5, -22.2]) + rng.uniform(-0.3, 0.3, 3)
    heading = 0.8 + float(rng.uniform(-0.2, 0.2))
    robot.set_state(eta0, q0)
    joint_limits, altitude = _safety_tasks()
    stack = tasks.PriorityStack(
        [
            [joint_limits],
            [altitude],
            [_attitude()],
            [tasks.ArmFixedTask(name="arm fixed")],
            [
                tasks.VehiclePositionTask(
                    waypoint, gain=0.5, max_rate=0.5, name="vehicle position"
                ),
                tasks.VehicleHeadingTask(heading, gain=0.5, max_rate=0.3, name="vehicle heading"),
            ],
            [tasks.MinimumVelocityTask(name="minimum velocity")],
        ],
        robot=robot,
    )
    errors = [
        ErrorMeasure("vehicle position", _vehicle_position_error(waypoint), VEHICLE_POSITION_TOL),
        ErrorMeasure("vehicle heading", _heading_error(heading), TOOL_ORIENTATION_TOL, "rad"),
    ]
    return Scenario(
        name="", description="vehicle to a waypoint, horizontal attitude and altitude kept",
        seed=seed, robot=robot, stack=stack, initial=robot.configuration.copy(), dt=0.05,
        # the start violates the attitude prerequisite on purpose: not a safety task here
        horizon=20.0, errors=errors, safety=("joint limits", "altitude"),
        goals={"vehicle position": waypoint, "vehicle heading": np.array([heading])},
    )  # fmt: skip


def _navigate_grasp(variant: str, seed: int) -> Scenario:
    robot = _uvms(variant)
    rng = np.random.default_rng(seed)
    n_arm = robot.n_arm
    q0 = _mid(robot)
    eta0 = np.array([-3.0, 2.0, -21.0, 0.03, -0.02, -0.4])
    # the object: tool pose of the vehicle parked at the stand-off point
    standoff = np.array([1.0, 0.5, SEAFLOOR_Z + 2.3])
    q_ref = _mid(robot) + rng.uniform(-0.25, 0.25, n_arm)
    eta_ref = np.r_[standoff + rng.uniform(-0.2, 0.2, 3) * [1, 1, 0], 0.0, 0.0, 0.3]
    reference = robot.to_configuration(eta_ref, q_ref)
    robot.set_state(eta0, q0)
    grasp_errors, goals = _tool_errors(robot, reference, after="grasp")
    goals["vehicle position"] = standoff
    joint_limits, altitude = _safety_tasks()
    attitude = _attitude()
    arm_fixed = tasks.ArmFixedTask(name="arm fixed")
    tool = _tool_tasks(goals)
    vehicle = tasks.VehiclePositionTask(standoff, gain=0.5, max_rate=0.5, name="vehicle position")
    heading = tasks.VehicleHeadingTask(0.3, gain=0.5, max_rate=0.3, name="vehicle heading")
    alignment = tasks.VehicleAlignmentTask(
        goals["tool position"], maximum=0.2, band=0.1, gain=0.5, max_rate=0.2,
        name="vehicle alignment",
    )  # fmt: skip
    navigate = tasks.Action("navigate", [attitude, arm_fixed, vehicle, heading])
    grasp = tasks.Action("grasp", [attitude, *tool, alignment])
    manager = tasks.ActionManager([navigate, grasp], initial="navigate", duration=2.0)
    stack = tasks.PriorityStack(
        [
            [joint_limits],
            [altitude],
            [attitude],
            [arm_fixed],
            tool,
            [vehicle, heading],
            [alignment],
            [tasks.MinimumVelocityTask(name="minimum velocity")],
        ],
        actions=manager,
        robot=robot,
    )
    near = _vehicle_position_error(standoff)
    switch = ActionSwitch("grasp", when=lambda r, t: near(r) < 0.3, latest=12.0)
    return Scenario(
        name="", description="navigate to a stand-off point, then grasp (action change, 2 s)",
        seed=seed, robot=robot, stack=stack, initial=robot.configuration.copy(), dt=0.05,
        horizon=25.0, errors=grasp_errors,
        safety=("joint limits", "altitude", "horizontal attitude"), switches=[switch],
        goals=goals, reference=reference,
    )  # fmt: skip


def _singular(variant: str, seed: int) -> Scenario:
    robot = _uvms(variant)
    rng = np.random.default_rng(seed)
    q0 = np.zeros(robot.n_arm)
    elbow = 3  # index of the elbow (uvms7: joint 4; uvms4: joint 3)
    if variant == "uvms4":
        elbow = 2
    q0[elbow] = robot.joint_lower[elbow] + 0.02  # nearly straight, inside the limit band
    eta0 = np.array([0.0, 0.0, -21.0, 0.0, 0.0, 0.0])
    # the goal: the tool position with the shoulder swung forward and the
    # elbow folded out of the stretch (the motion starts along the singular,
    # radial direction)
    q_ref = q0.copy()
    q_ref[1] += 0.6 + float(rng.uniform(-0.1, 0.1))
    q_ref[elbow] += 1.0 + float(rng.uniform(-0.1, 0.1))
    reference = robot.to_configuration(eta0, q_ref)
    robot.set_state(eta0, q0)
    orientation = False
    errors, goals = _tool_errors(robot, reference, orientation=orientation)
    joint_limits, altitude = _safety_tasks()
    stack = tasks.PriorityStack(
        [
            [tasks.VehicleMotionTask(category="constraint", name="vehicle held")],
            [joint_limits],
            [_manipulability(variant)],
            _tool_tasks(goals, orientation),
            [tasks.MinimumVelocityTask(name="minimum velocity")],
        ],
        robot=robot,
    )
    return Scenario(
        name="", description="vehicle held, arm starting stretched at a singularity",
        seed=seed, robot=robot, stack=stack, initial=robot.configuration.copy(), dt=0.05,
        horizon=30.0, errors=errors, safety=("joint limits",), goals=goals, reference=reference,
    )  # fmt: skip


def _joint_limits(variant: str, seed: int) -> Scenario:
    robot = _uvms(variant)
    rng = np.random.default_rng(seed)
    shoulder = 1
    q0 = _mid(robot) + rng.uniform(-0.05, 0.05, robot.n_arm)
    q0[shoulder] = robot.joint_upper[shoulder] - 0.04  # inside the band of 0.1
    eta0 = np.array([0.0, 0.0, -21.5, 0.0, 0.0, 0.0])
    q_ref = q0.copy()
    q_ref[shoulder] = robot.joint_upper[shoulder] + 0.4  # the goal lies beyond the limit
    eta_ref = eta0 + np.r_[0.3, -0.2, 0.0, 0.0, 0.0, 0.1]
    reference = robot.to_configuration(eta_ref, q_ref)
    robot.set_state(eta0, q0)
    errors, goals = _tool_errors(robot, reference)
    joint_limits, altitude = _safety_tasks()
    stack = tasks.PriorityStack(
        [
            [joint_limits],
            [altitude],
            [_attitude()],
            _tool_tasks(goals),
            [tasks.MinimumVelocityTask(name="minimum velocity")],
        ],
        robot=robot,
    )
    return Scenario(
        name="", description="shoulder inside its joint-limit band, goal pushing further",
        seed=seed, robot=robot, stack=stack, initial=robot.configuration.copy(), dt=0.05,
        horizon=20.0, errors=errors, safety=("joint limits", "altitude", "horizontal attitude"),
        goals=goals, reference=reference,
    )  # fmt: skip


def _random(variant: str, seed: int) -> Scenario:
    robot = _uvms(variant)
    rng = np.random.default_rng(seed)
    margin = JOINT_BAND + 0.15
    manipulability = _manipulability(variant)
    manipulability.bind(robot)
    eta0 = np.r_[rng.uniform(-1, 1, 2), rng.uniform(-22.0, -21.0), rng.uniform(-0.04, 0.04, 2),
                 rng.uniform(-math.pi, math.pi)]  # fmt: skip
    eta_ref = eta0 + np.r_[rng.uniform(-1.5, 1.5, 3), 0.0, 0.0, rng.uniform(-0.8, 0.8)]
    eta_ref[3:5] = rng.uniform(-0.04, 0.04, 2)
    # every configuration sampled clear of the manipulability band (whose
    # activation is 0 above minimum + band)
    clear = 1.5 * float(manipulability.minimum[0] + manipulability.band[0])
    configurations = []
    for eta in (eta0, eta_ref):
        for _ in range(1000):
            q = _safe_joints(robot, rng, margin)
            robot.set_state(eta, q)
            if manipulability.manipulability(robot) > clear:
                break
        configurations.append(q)
    q0, q_ref = configurations
    reference = robot.to_configuration(eta_ref, q_ref)
    robot.set_state(eta0, q0)
    # the 4-joint arm cannot orient the tool without tilting the vehicle,
    # which the attitude prerequisite forbids: its random goals are positions
    orientation = variant == "uvms7"
    errors, goals = _tool_errors(robot, reference, orientation=orientation)
    joint_limits, altitude = _safety_tasks()
    stack = tasks.PriorityStack(
        [
            [joint_limits],
            [altitude],
            [_attitude()],
            [manipulability],
            _tool_tasks(goals, orientation),
            [tasks.ArmShapeTask(_mid(robot), gain=0.2, max_rate=0.2, name="arm shape")],
            [tasks.MinimumVelocityTask(name="minimum velocity")],
        ],
        robot=robot,
    )
    return Scenario(
        name="", description="random reachable goal from a random start (Monte Carlo over seeds)",
        seed=seed, robot=robot, stack=stack, initial=robot.configuration.copy(), dt=0.05,
        horizon=25.0, errors=errors, safety=("joint limits", "altitude", "horizontal attitude"),
        goals=goals, reference=reference,
    )  # fmt: skip


def _arm_reach(variant: str, seed: int) -> Scenario:
    from ..robots import load_example_robot  # Pinocchio and example-robot-data

    robot = load_example_robot(variant)
    rng = np.random.default_rng(seed)
    q0 = _safe_joints(robot, rng, 0.4)
    q_ref = _safe_joints(robot, rng, 0.4)
    robot.set_state(q0)
    errors, goals = _tool_errors(robot, q_ref)
    stack = tasks.PriorityStack(
        [
            [tasks.JointLimitsTask(band=JOINT_BAND, name="joint limits")],
            _tool_tasks(goals),
            [tasks.MinimumVelocityTask(name="minimum velocity")],
        ],
        robot=robot,
    )
    return Scenario(
        name="", description=f"fixed-base {variant} reaching the pose of a random configuration",
        seed=seed, robot=robot, stack=stack, initial=robot.configuration.copy(), dt=0.05,
        horizon=15.0, errors=errors, safety=("joint limits",), goals=goals,
        reference=np.asarray(q_ref, dtype=float),
    )  # fmt: skip


#: the plant of the ``*-current`` scenarios (keyword arguments of VehicleLagPlant)
CURRENT_PLANT: dict[str, Any] = {
    "current": (0.05, -0.03, 0.0),
    "current_std": 0.015,
    "current_time": 20.0,
}


def _with_current(builder: Callable[[str, int], Scenario]) -> Callable[[str, int], Scenario]:
    """``builder``'s scenario on the lagging vehicle plant in a current."""

    def build(variant: str, seed: int) -> Scenario:
        scenario = builder(variant, seed)
        scenario.description += "; sluggish vehicle in a current"
        scenario.plant = "vehicle-lag"
        scenario.plant_parameters = dict(CURRENT_PLANT)
        return scenario

    return build


_KINDS: dict[str, Callable[[str, int], Scenario]] = {
    "reach": _reach,
    "navigate": _navigate,
    "navigate-grasp": _navigate_grasp,
    "singular": _singular,
    "joint-limits": _joint_limits,
    "random": _random,
    "navigate-grasp-current": _with_current(_navigate_grasp),
    "reach-current": _with_current(_reach),
}

#: name -> (builder, robot variant, needs)
_CATALOGUE: dict[str, tuple[Callable[[str, int], Scenario], str, str]] = {}
for _kind, _builder in _KINDS.items():
    _CATALOGUE[f"uvms-{_kind}"] = (_builder, "uvms7", "pinocchio")
    _CATALOGUE[f"uvms4-{_kind}"] = (_builder, "uvms4", "pinocchio")
_CATALOGUE["arm-reach"] = (_arm_reach, "panda", "example_robot_data")


def scenario_names() -> list[str]:
    """Every scenario of the catalogue, installed or not."""
    return list(_CATALOGUE)


def available_scenarios() -> list[str]:
    """The scenarios whose robot can be loaded here (Pinocchio; example-robot-data)."""
    return [name for name, (_, _, needs) in _CATALOGUE.items() if module_available(needs)]


def make_scenario(name: str, seed: int = 0) -> Scenario:
    """Build scenario ``name`` for ``seed`` (a fresh robot and stack each call).

    Raises:
        ScenarioNotFound: unknown name (the message lists the known ones) or a
            robot that is not installed (the message names the extra).
    """
    if name not in _CATALOGUE:
        known = ", ".join(_CATALOGUE)
        raise ScenarioNotFound(f"unknown scenario {name!r}; known scenarios: {known}")
    builder, variant, needs = _CATALOGUE[name]
    if not module_available(needs):
        extra = "example-robots" if needs == "example_robot_data" else "robot"
        raise ScenarioNotFound(
            f"scenario {name!r} needs {needs}, which is not installed: pip install 'tpqp[{extra}]'"
        )
    seed = int(seed)
    scenario = builder(variant, seed)
    scenario.name = name
    return scenario


def describe_scenarios() -> list[tuple[str, str, bool]]:
    """``(name, description, installed)`` of every scenario (for ``tpqp list``)."""
    docs = {
        "reach": "grasp an object near the seafloor: safety, prerequisite, tool pose, optional",
        "navigate": "vehicle to a waypoint, starting tilted; altitude kept, arm held",
        "navigate-grasp": "navigate, then switch to grasp mid-run (2 s transition)",
        "singular": "vehicle held, arm starting stretched at a singularity",
        "joint-limits": "shoulder inside its limit band, goal pushing further",
        "random": "random reachable goal and start (Monte Carlo over seeds)",
        "navigate-grasp-current": "navigate-grasp with a sluggish vehicle in a current",
        "reach-current": "reach with a sluggish vehicle in a current",
    }
    out = []
    for name, (_, variant, needs) in _CATALOGUE.items():
        kind = name.split("-", 1)[1]
        text = docs[kind] if needs == "pinocchio" else f"fixed-base {variant}, random pose goal"

        arm = {"uvms7": "7-joint arm", "uvms4": "4-joint arm"}.get(variant, variant)
        out.append((name, f"{text} ({arm})", module_available(needs)))
    return out
